#!/usr/bin/env python3
"""Measures `frontnet-compile replay` on a recording of about 2,000 frames, against onnxruntime.

1. Writes /tmp/frontnet-bench/frames.mcap: N foxglove.RawImage mono8 frames (protobuf, Foxglove
   SDK, zstd chunks), 160x96, made from the shipped sample frames shifted and brightened.
2. Times onnxruntime, one thread, on each shipped model's NEMO integer ONNX
   (../shared/reference/pulp-frontnet/*.nemo-id.onnx) over the same frames.
3. Times the whole `replay` command per model (80x32 reads the frames with --scale 2): the fast
   runtime on 1 and 2 threads, and the golden interpreter (--engine reference).
Each timing of the fast runtime and onnxruntime is the best of REPEATS runs (a shared machine's
neighbours slow single runs by up to 2x; the best is what each side can do).
Needs `pip install foxglove-sdk onnxruntime numpy` and a release build
(`cargo build --release`):  python3 scripts/bench_replay.py [N]
"""
import json
import os
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort
import foxglove
from foxglove import messages as fm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pgm import read_pgm  # noqa: E402 (scripts/pgm.py, the fixtures' PGM reader)

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
REF = os.path.join(ROOT, "..", "shared", "reference", "pulp-frontnet")
BIN = os.path.join(ROOT, "target", "release", "frontnet-compile")
OUT = "/tmp/frontnet-bench"
N = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
REPEATS = 3
W, H = 160, 96


def frames():
    w, h, pixels = read_pgm(os.path.join(ROOT, "examples", "frontnet-160x32", "sample-87.pgm"))
    base = [np.frombuffer(pixels, np.uint8).reshape(h, w)]
    out = []
    for k in range(N):
        img = np.roll(base[0], (k * 7) % W, axis=1).astype(np.int32) + (k % 40) - 20
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def write_recording(grey):
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "frames.mcap")
    with foxglove.open_mcap(path, allow_overwrite=True):
        for k, g in enumerate(grey):
            t = 1_700_000_000_000_000_000 + k * 33_333_333
            ts = fm.Timestamp(sec=t // 10**9, nsec=t % 10**9)
            msg = fm.RawImage(timestamp=ts, frame_id="camera", width=W, height=H, encoding="mono8", step=W,
                              data=g.tobytes())
            foxglove.log("/camera/image", msg, log_time=t)
    return path


def ort_ms(model, grey, scale):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    name = s.get_inputs()[0].name
    xs = []
    for g in grey:
        if scale == 2:
            g = g.reshape(H // 2, 2, W // 2, 2).astype(np.float32).mean(axis=(1, 3)).astype(np.uint8)
        xs.append(g.astype(np.float32)[None, None])
    s.run(None, {name: xs[0]})
    best = float("inf")
    for _ in range(REPEATS):
        t = time.perf_counter()
        for x in xs:
            s.run(None, {name: x})
        best = min(best, (time.perf_counter() - t) * 1e3 / len(xs))
    return best


def replay(model, rec, extra, repeats=REPEATS):
    """The best whole-command frame rate of `repeats` runs, and that run's own frames/s."""
    out = os.path.join(OUT, "out.mcap")
    best = (0.0, 0.0)
    for _ in range(repeats):
        t = time.perf_counter()
        r = subprocess.run([BIN, "replay", model, rec, "-o", out, "--format", "json"] + extra,
                           check=True, capture_output=True, text=True)
        wall = time.perf_counter() - t
        s = json.loads(r.stdout)
        best = max(best, (s["frames"] / wall, s["fps"]))
    return best


def main():
    grey = frames()
    rec = write_recording(grey)
    print(f"{N} frames in {rec}")
    print("frames/s over the whole command (the frames alone, after start-up, in brackets)")
    print(f"{'model':<16} {'ORT ms':>8} {'ORT fps':>8} {'1 thread':>16} {'2 threads':>16} {'golden':>8}")
    for v, scale in [("160x32", 1), ("160x16", 1), ("80x32", 2)]:
        model = os.path.join(ROOT, "examples", f"frontnet-{v}", "model.json")
        ms = ort_ms(os.path.join(REF, f"frontnet-{v}.nemo-id.onnx"), grey, scale)
        fit = ["--scale", "2"] if scale == 2 else []
        one, one_frames = replay(model, rec, fit)
        two, two_frames = replay(model, rec, fit + ["--threads", "2"])
        golden, _ = replay(model, rec, fit + ["--engine", "reference"], repeats=1)
        print(f"frontnet-{v:<7} {ms:>8.3f} {1e3 / ms:>8.0f} {one:>8.0f} ({one_frames:>5.0f}) {two:>8.0f} ({two_frames:>5.0f}) {golden:>8.0f}")


if __name__ == "__main__":
    main()
