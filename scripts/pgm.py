"""Reading binary PGM images (P5, 8-bit), as the project's `run` reads them: comment lines allowed."""


def read_pgm(path):
    """Width, height and pixels of a binary PGM (P5, maxval 255), comments allowed."""
    data = open(path, "rb").read()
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
