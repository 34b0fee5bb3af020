#!/usr/bin/env python3
"""Writes examples/sample-87.162x162.pgm: a 162x162 frame as the AI-deck's HM01B0 camera gives
it in half mode, holding the shipped 160x96 sample (examples/frontnet-160x32/sample-87.pgm) at
(1, 1) — where the AI-deck application's field starts — with the edges replicated outwards.
The application's 160x96 crop of it is therefore the sample itself, so its pose equals
`frontnet-compile run` on sample-87.pgm. No dependencies beyond the standard library."""

import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
SOURCE = ROOT / "examples/frontnet-160x32/sample-87.pgm"
TARGET = ROOT / "examples/sample-87.162x162.pgm"
SIDE = 162


def read_pgm(path):
    """Width, height and pixels of a binary PGM (P5, maxval 255), comments allowed."""
    data = path.read_bytes()
    tokens, at = [], 0
    while len(tokens) < 4:
        while data[at:at + 1].isspace():
            at += 1
        if data[at:at + 1] == b"#":
            at = data.index(b"\n", at) + 1
            continue
        start = at
        while not data[at:at + 1].isspace():
            at += 1
        tokens.append(data[start:at])
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    assert magic == b"P5" and maxval == 255, f"{path}: not an 8-bit binary PGM"
    pixels = data[at + 1:at + 1 + w * h]
    assert len(pixels) == w * h, f"{path}: short"
    return w, h, pixels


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
