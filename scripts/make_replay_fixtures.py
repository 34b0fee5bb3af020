#!/usr/bin/env python3
"""Builds the recordings of tests/fixtures/replay with independent tools' writers.

Each recording holds three camera frames made from the shipped 160x96 sample frame (shifted and
brightened so they differ), in the formats `frontnet-compile replay` reads:
- foxglove_raw_protobuf.mcap: foxglove.RawImage mono8, protobuf, written by the Foxglove SDK;
- foxglove_compressed_protobuf.mcap: foxglove.CompressedImage png, protobuf, Foxglove SDK;
- foxglove_raw_json.mcap: foxglove.RawImage rgb8 in JSON encoding (jsonschema), written by the
  `mcap` library, with the frame padded (step > 3·width);
- ros2_image.mcap: sensor_msgs/msg/Image mono8 (CDR), written by mcap-ros2-support, with a
  second, non-image topic;
- ground truth beside the frames: foxglove.PoseInFrame (protobuf) on /truth in the Foxglove SDK
  recording, PoseInFrame in JSON in the mcap library's, geometry_msgs/msg/PoseStamped (CDR) in the
  ROS 2 one, each 5 ms after its frame;
- frames.json: the frames as the network sees them (grey bytes), their log times and the true
  poses (x, y, z, yaw);
- fuzz/corpus/mcap/seed-*.mcap: tiny uncompressed recordings of each kind (16x12 frames), the
  seeds the MCAP fuzz check mutates (compressed chunks would hide the messages from it).
Run once by a developer (`pip install mcap mcap-ros2-support foxglove-sdk`); the outputs are
committed, so the tests need no Python:  python3 scripts/make_replay_fixtures.py
"""
import base64
import json
import os
import struct
import zlib

import foxglove
from foxglove import messages as fm
from mcap.writer import CompressionType, Writer
from mcap_ros2.writer import Writer as Ros2Writer

from pgm import read_pgm  # scripts/pgm.py, beside this script

ROOT = os.path.join(os.path.dirname(__file__), "..")
OUT = os.path.join(ROOT, "tests", "fixtures", "replay")
W, H = 160, 96
T0 = 1_700_000_000_000_000_000


def frames():
    w, h, px = read_pgm(os.path.join(ROOT, "examples", "frontnet-160x32", "sample-87.pgm"))
    assert (w, h) == (W, H), (w, h)
    out = []
    for k in range(3):
        rows = [px[r * W:(r + 1) * W] for r in range(H)]
        shifted = b"".join(row[k * 7:] + row[:k * 7] for row in rows)
        out.append(bytes(min(255, v + 20 * k) for v in shifted))
    return out


def png(grey):
    raw = b"".join(b"\x00" + grey[r * W:(r + 1) * W] for r in range(H))
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", W, H, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


import math

TRUTH = [(1.2, 0.1, -0.05, 0.3), (1.5, -0.2, 0.0, -0.4), (0.9, 0.3, 0.1, 2.9)]
TRUTH_DELAY = 5_000_000


def quat(yaw):
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def stamp(k):
    t = T0 + k * 33_333_333
    return t, fm.Timestamp(sec=t // 10**9, nsec=t % 10**9)


def foxglove_sdk(path, compressed, grey, options=None):
    with foxglove.open_mcap(path, allow_overwrite=True, writer_options=options):
        for k, g in enumerate(grey):
            t, ts = stamp(k)
            if compressed:
                msg = fm.CompressedImage(timestamp=ts, frame_id="camera", data=png(g), format="png")
                foxglove.log("/camera/compressed", msg, log_time=t)
            else:
                msg = fm.RawImage(timestamp=ts, frame_id="camera", width=W, height=H, encoding="mono8", step=W, data=g)
                foxglove.log("/camera/image", msg, log_time=t)
                if W == 160:
                    x, y, z, yaw = TRUTH[k]
                    qx, qy, qz, qw = quat(yaw)
                    pose = fm.PoseInFrame(timestamp=ts, frame_id="world", pose=fm.Pose(
                        position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw)))
                    foxglove.log("/truth", pose, log_time=t + TRUTH_DELAY)


def json_raw(path, grey, compression=CompressionType.ZSTD, crcs=True):
    schema = {"type": "object", "title": "foxglove.RawImage", "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"}, "width": {"type": "integer"}, "height": {"type": "integer"},
        "encoding": {"type": "string"}, "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"}}}
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, enable_crcs=crcs, use_chunking=crcs)
        w.start()
        sid = w.register_schema("foxglove.RawImage", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel("/camera/rgb", "json", sid)
        pose_schema = {"type": "object", "title": "foxglove.PoseInFrame"}
        psid = w.register_schema("foxglove.PoseInFrame", "jsonschema", json.dumps(pose_schema).encode())
        tid = w.register_channel("/truth", "json", psid)
        step = 3 * W + 8
        for k, g in enumerate(grey):
            t, _ = stamp(k)
            # Grey pixels as equal R, G and B: the weighted conversion gives them back.
            rows = [b"".join(bytes((v, v, v)) for v in g[r * W:(r + 1) * W]) + b"\x00" * 8 for r in range(H)]
            msg = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "camera", "width": W, "height": H,
                   "encoding": "rgb8", "step": step, "data": base64.b64encode(b"".join(rows)).decode()}
            w.add_message(cid, log_time=t, data=json.dumps(msg).encode(), publish_time=t, sequence=k)
            if W == 160:
                x, y, z, yaw = TRUTH[k]
                qx, qy, qz, qw = quat(yaw)
                pose = {"timestamp": msg["timestamp"], "frame_id": "world", "pose": {
                    "position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}}
                w.add_message(tid, log_time=t + TRUTH_DELAY, data=json.dumps(pose).encode(),
                              publish_time=t + TRUTH_DELAY, sequence=k)
        w.finish()


# std_msgs/Header and the types it uses, as the message definitions of both messages end.
HEADER_MSGDEFS = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec"""

IMAGE_MSGDEF = """std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""" + HEADER_MSGDEFS


POSE_MSGDEF = """std_msgs/Header header
geometry_msgs/Pose pose
""" + HEADER_MSGDEFS + """
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w"""


def ros2(path, grey, compression=CompressionType.ZSTD, crcs=True):
    with open(path, "wb") as f:
        w = Ros2Writer(f, compression=compression, enable_crcs=crcs)
        image = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSGDEF)
        text = w.register_msgdef("std_msgs/msg/String", "string data")
        posedef = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_MSGDEF)
        for k, g in enumerate(grey):
            t, _ = stamp(k)
            msg = {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "camera"},
                   "height": H, "width": W, "encoding": "mono8", "is_bigendian": 0, "step": W, "data": g}
            w.write_message("/camera/image_raw", image, msg, log_time=t, publish_time=t, sequence=k)
            w.write_message("/status", text, {"data": f"frame {k}"}, log_time=t + 1, publish_time=t + 1)
            if W == 160:
                x, y, z, yaw = TRUTH[k]
                qx, qy, qz, qw = quat(yaw)
                pose = {"header": msg["header"], "pose": {"position": {"x": x, "y": y, "z": z},
                                                          "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}}
                w.write_message("/truth", posedef, pose, log_time=t + TRUTH_DELAY, publish_time=t + TRUTH_DELAY)
        w.finish()


def seeds():
    """Tiny uncompressed recordings for the fuzz corpus."""
    global W, H
    full = (W, H)
    W, H = 16, 12
    tiny = [bytes((17 * k + 3 * i) % 256 for i in range(W * H)) for k in range(2)]
    corpus = os.path.join(ROOT, "fuzz", "corpus", "mcap")
    os.makedirs(corpus, exist_ok=True)
    # No compression and no CRCs, so that mutants reach the messages.
    none = foxglove.mcap.MCAPWriteOptions(compression=None, use_chunks=False, calculate_chunk_crcs=False,
                                          calculate_data_section_crc=False, calculate_summary_section_crc=False)
    foxglove_sdk(os.path.join(corpus, "seed-foxglove-raw-protobuf.mcap"), False, tiny, none)
    foxglove_sdk(os.path.join(corpus, "seed-foxglove-compressed-protobuf.mcap"), True, tiny, none)
    json_raw(os.path.join(corpus, "seed-foxglove-raw-json.mcap"), tiny, CompressionType.NONE, False)
    ros2(os.path.join(corpus, "seed-ros2-image.mcap"), tiny, CompressionType.NONE, False)
    W, H = full


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    grey = frames()
    foxglove_sdk(os.path.join(OUT, "foxglove_raw_protobuf.mcap"), False, grey)
    foxglove_sdk(os.path.join(OUT, "foxglove_compressed_protobuf.mcap"), True, grey)
    json_raw(os.path.join(OUT, "foxglove_raw_json.mcap"), grey)
    ros2(os.path.join(OUT, "ros2_image.mcap"), grey)
    with open(os.path.join(OUT, "frames.json"), "w") as f:
        json.dump({"width": W, "height": H, "log_times": [stamp(k)[0] for k in range(len(grey))],
                   "truth_delay_ns": TRUTH_DELAY, "truth": TRUTH,
                   "frames": [base64.b64encode(g).decode() for g in grey]}, f, indent=1)
    for name in sorted(os.listdir(OUT)):
        print(name, os.path.getsize(os.path.join(OUT, name)))
    seeds()
