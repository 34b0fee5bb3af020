#!/usr/bin/env python3
"""Peak memory of `frontnet-compile replay` against the recording's length.

Writes recordings of N frames (foxglove.RawImage mono8 in JSON, zstd chunks, written by the
`mcap` library: the shipped 160x96 sample frame, its brightness changed per frame so no two
frames are alike), replays each with the release binary and prints the peak resident memory
(`getrusage` of the child) and the frame rate. Needs `pip install mcap zstandard`.

    cargo build --release -p frontnet-compiler
    python3 scripts/replay_memory.py 1000 100000
"""
import base64
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from mcap.writer import CompressionType, Writer

from pgm import read_pgm  # scripts/pgm.py, beside this script

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
BIN = os.path.join(ROOT, "target", "release", "frontnet-compile")
MODEL = os.path.join(ROOT, "examples", "frontnet-160x32", "model.json")


def write_recording(path, frames):
    width, height, pixels = read_pgm(os.path.join(ROOT, "examples", "frontnet-160x32", "sample-87.pgm"))
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("foxglove.RawImage", "jsonschema", b"{}")
        cid = w.register_channel("/camera/image", "json", sid)
        variants = [base64.b64encode(bytes(min(255, p + s) for p in pixels)).decode() for s in range(64)]
        for k in range(frames):
            t = 1_000_000_000 + k * 33_333_333
            msg = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "camera", "width": width,
                   "height": height, "encoding": "mono8", "step": width, "data": variants[k % 64]}
            w.add_message(cid, log_time=t, data=json.dumps(msg).encode(), publish_time=t, sequence=k)
        w.finish()


def main():
    counts = [int(a) for a in sys.argv[1:]] or [1000, 100000]
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            rec = os.path.join(tmp, f"frames-{n}.mcap")
            write_recording(rec, n)
            out = os.path.join(tmp, "out.mcap")
            started = time.time()
            before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            subprocess.run([BIN, "replay", MODEL, rec, "-o", out, "--no-progress"], check=True,
                           stdout=subprocess.DEVNULL)
            peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
            seconds = time.time() - started
            # ru_maxrss of the children is the largest of any child so far: run the counts in
            # increasing order for each line to be its own.
            print(f"{n:>8} frames: recording {os.path.getsize(rec) / 1e6:8.1f} MB, output "
                  f"{os.path.getsize(out) / 1e6:8.1f} MB, peak RSS {max(peak, before) / 1024:7.1f} MiB, "
                  f"{n / seconds:7.0f} frames/s")


if __name__ == "__main__":
    main()
