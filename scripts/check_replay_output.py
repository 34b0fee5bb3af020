#!/usr/bin/env python3
"""Checks a `frontnet-compile replay` output with independent readers: the `mcap` library's
reader, Google's protobuf runtime (through mcap-protobuf-support) and the compiled Foxglove
schemas Foxglove ships (foxglove-schemas-protobuf).

  python3 scripts/check_replay_output.py OUT.mcap [--source RECORDING.mcap] [--truth]

Checks, each failure printed, exit status 1 if any:
- the file is indexed (a summary with statistics) and no declared channel is empty;
- every protobuf schema is a FileDescriptorSet whose message declares the fields of Foxglove's
  own schema (name, number, type, message type), and every message decodes both with the file's
  descriptors and with Foxglove's compiled class, to the same message;
- every JSON message of a foxglove.* schema validates against the file's JSON Schema and uses
  only fields of Foxglove's schema ({sec, nsec} for a time);
- plan.json and report.json are attached and parse; the `frontnet` metadata names the model,
  policy, target and operating point;
- with --truth: prediction and truth as foxglove.PoseInFrame on /frontnet/pose and
  /frontnet/truth/pose at the same log times;
- with --source: each /frontnet/input timestamp and frame_id is the source image's header's
  (the log time and "camera" where the source message has none); Foxglove images in protobuf
  or JSON and ROS 2 images in CDR.

Needs `pip install mcap mcap-protobuf-support foxglove-schemas-protobuf jsonschema`; the tests
do not (tests/tests/e2e/replay.rs checks the same properties in Rust).
"""
import argparse
import base64
import json
import struct
import sys

import jsonschema
from google.protobuf import descriptor_pb2
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import foxglove_schemas_protobuf.FrameTransform_pb2 as frame_transform_pb2
import foxglove_schemas_protobuf.PoseInFrame_pb2 as pose_in_frame_pb2
import foxglove_schemas_protobuf.RawImage_pb2 as raw_image_pb2
import foxglove_schemas_protobuf.CompressedImage_pb2 as compressed_image_pb2

OFFICIAL = {
    "foxglove.RawImage": raw_image_pb2.RawImage,
    "foxglove.CompressedImage": compressed_image_pb2.CompressedImage,
    "foxglove.PoseInFrame": pose_in_frame_pb2.PoseInFrame,
    "foxglove.FrameTransform": frame_transform_pb2.FrameTransform,
}

failures = []


class JsonDecoderFactory(McapDecoderFactory):
    """JSON messages as Python values (the mcap library ships no JSON decoder)."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def fail(what):
    failures.append(what)
    print("FAIL", what)


def field_table(descriptor):
    """(name, number, type, message type) of each field of a message descriptor, recursively."""
    out = {}
    for f in descriptor.fields:
        sub = f.message_type.full_name if f.message_type else ""
        out[f.name] = (f.number, f.type, sub)
    return out


def check_descriptor_set(schema):
    official = OFFICIAL.get(schema.name)
    if official is None:
        fail(f"schema {schema.name}: protobuf, but not one of Foxglove's ({', '.join(OFFICIAL)})")
        return
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    package, _, name = schema.name.rpartition(".")
    declared = {}
    for file in fds.file:
        for m in file.message_type:
            full = f"{file.package}.{m.name}" if file.package else m.name
            declared[full] = {f.name: (f.number, f.type, f.type_name.lstrip(".")) for f in m.field}

    def compare(desc):
        want = field_table(desc)
        have = declared.get(desc.full_name)
        if have is None:
            fail(f"schema {schema.name}: no message {desc.full_name} in its FileDescriptorSet")
            return
        if have != want:
            fail(f"schema {schema.name}: {desc.full_name} declares {have}, Foxglove's {want}")
        for f in desc.fields:
            if f.message_type:
                compare(f.message_type)

    compare(official.DESCRIPTOR)


def time_ok(v):
    return isinstance(v, dict) and set(v) == {"sec", "nsec"} and all(isinstance(v[k], int) for k in v)


def json_fields_ok(value, desc, where):
    """Only fields of Foxglove's schema, a time as {sec, nsec}, bytes as base64."""
    if not isinstance(value, dict):
        fail(f"{where}: expected an object")
        return
    fields = {f.name: f for f in desc.fields}
    for k, v in value.items():
        f = fields.get(k)
        if f is None:
            fail(f"{where}: field '{k}' is not in {desc.full_name}")
        elif f.message_type and f.message_type.full_name == "google.protobuf.Timestamp":
            if not time_ok(v):
                fail(f"{where}.{k}: not a {{sec, nsec}} time: {v}")
        elif f.message_type:
            json_fields_ok(v, f.message_type, f"{where}.{k}")
        elif f.type == f.TYPE_BYTES:
            try:
                base64.b64decode(v, validate=True)
            except Exception as e:  # noqa: BLE001 - any decoding error is the finding
                fail(f"{where}.{k}: not base64: {e}")


def stamp_of(msg_time):
    return msg_time["sec"] * 10**9 + msg_time["nsec"]


def cdr_header(data):
    """A ROS 2 message's std_msgs/Header in CDR: int32 sec, uint32 nanosec, string frame_id."""
    order = "<" if data[1] in (1, 3) else ">"
    sec, nanosec, n = struct.unpack_from(order + "iII", data, 4)
    frame = data[16:16 + n].rstrip(b"\0").decode()
    return (sec * 10**9 + nanosec if sec >= 0 else None), frame


def source_headers(path):
    """log time -> (stamp ns or None, frame_id) of the source's Foxglove image messages."""
    out = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is None:
                continue
            if schema.name in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"):
                out[message.log_time] = cdr_header(message.data)
                continue
            if schema.name not in ("foxglove.RawImage", "foxglove.CompressedImage"):
                continue
            if channel.message_encoding == "json":
                d = json.loads(message.data)
                ts = d.get("timestamp")
                out[message.log_time] = (stamp_of(ts) if ts else None, d.get("frame_id", ""))
            else:
                m = OFFICIAL[schema.name].FromString(message.data)
                out[message.log_time] = (m.timestamp.ToNanoseconds() if m.HasField("timestamp") else None, m.frame_id)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("--source", help="the recording replayed (its image headers are compared)")
    ap.add_argument("--truth", action="store_true", help="the replay was run with --truth")
    args = ap.parse_args()

    with open(args.out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("no summary with statistics: the file is not indexed")
            return 1
        counts = summary.statistics.channel_message_counts
        for cid, ch in summary.channels.items():
            if counts.get(cid, 0) == 0:
                fail(f"channel {ch.topic} is declared and empty")
        for schema in summary.schemas.values():
            if schema.encoding == "protobuf":
                check_descriptor_set(schema)
        names = sorted(a.name for a in summary.attachment_indexes)
        if names != ["plan.json", "report.json"]:
            fail(f"attachments {names}, expected plan.json and report.json")
        for a in reader.iter_attachments():
            try:
                json.loads(a.data)
            except ValueError as e:
                fail(f"attachment {a.name}: not JSON: {e}")
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for key in ("model", "policy", "target", "fc_mhz", "cl_mhz", "vdd_mv"):
            if key not in meta.get("frontnet", {}):
                fail(f"metadata 'frontnet' has no '{key}'")

        by_topic = {}
        validators = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            where = f"{channel.topic} at {message.log_time}"
            if channel.message_encoding == "protobuf":
                official = OFFICIAL[schema.name].FromString(message.data)
                if decoded.SerializeToString(deterministic=True) != official.SerializeToString(deterministic=True):
                    fail(f"{where}: the file's descriptors and Foxglove's class decode it differently")
                item = {"encoding": "protobuf", "msg": official}
            else:
                d = decoded
                if schema.encoding == "jsonschema":
                    v = validators.get(schema.id)
                    if v is None:
                        v = validators[schema.id] = jsonschema.Draft7Validator(json.loads(schema.data))
                    for e in v.iter_errors(d):
                        fail(f"{where}: against its JSON Schema: {e.message}")
                if schema.name in OFFICIAL:
                    json_fields_ok(d, OFFICIAL[schema.name].DESCRIPTOR, where)
                item = {"encoding": "json", "msg": d}
            item["schema"] = schema.name
            by_topic.setdefault(channel.topic, []).append((message.log_time, item))

    def header(item):
        m = item["msg"]
        if item["encoding"] == "json":
            return stamp_of(m["timestamp"]), m["frame_id"]
        return m.timestamp.ToNanoseconds(), m.frame_id

    if args.truth:
        pred, truth = by_topic.get("/frontnet/pose", []), by_topic.get("/frontnet/truth/pose", [])
        if not truth:
            fail("no /frontnet/truth/pose messages")
        if {s for _, i in pred + truth for s in [i["schema"]]} != {"foxglove.PoseInFrame"}:
            fail("prediction and truth are not both foxglove.PoseInFrame")
        if [t for t, _ in pred] != [t for t, _ in truth]:
            fail("prediction and truth are not at the same log times")
    if args.source:
        src = source_headers(args.source)
        for log_time, item in by_topic.get("/frontnet/input", []):
            if log_time not in src:
                fail(f"/frontnet/input at {log_time}: no source image at that log time")
                continue
            stamp, frame = src[log_time]
            want = (stamp if stamp is not None else log_time, frame or "camera")
            if header(item) != want:
                fail(f"/frontnet/input at {log_time}: header {header(item)}, the source's {want}")

    topics = ", ".join(f"{t} {len(v)}" for t, v in sorted(by_topic.items()))
    print(f"{args.out}: {topics}; {len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
