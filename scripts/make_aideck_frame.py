#!/usr/bin/env python3
"""Writes examples/sample-87.162x162.pgm: a 162x162 frame as the AI-deck's HM01B0 camera gives
it in half mode, holding the shipped 160x96 sample (examples/frontnet-160x32/sample-87.pgm) at
(1, 1) — where the AI-deck application's field starts — with the edges replicated outwards.
The application's 160x96 crop of it is therefore the sample itself, so its pose equals
`frontnet-compile run` on sample-87.pgm. No dependencies beyond the standard library."""

import pathlib

from pgm import read_pgm  # scripts/pgm.py, beside this script

ROOT = pathlib.Path(__file__).resolve().parent.parent
SOURCE = ROOT / "examples/frontnet-160x32/sample-87.pgm"
TARGET = ROOT / "examples/sample-87.162x162.pgm"
SIDE = 162


def main():
    w, h, pixels = read_pgm(SOURCE)
    clamp = lambda v, n: min(max(v, 0), n - 1)
    frame = bytes(pixels[clamp(y - 1, h) * w + clamp(x - 1, w)] for y in range(SIDE) for x in range(SIDE))
    header = (f"P5\n# HM01B0 half-mode frame: {SOURCE.name} at (1, 1), edges replicated "
              f"(scripts/make_aideck_frame.py)\n{SIDE} {SIDE}\n255\n").encode()
    TARGET.write_bytes(header + frame)
    print(f"wrote {TARGET.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
