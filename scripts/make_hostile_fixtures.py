#!/usr/bin/env python3
"""Builds tests/fixtures/hostile: small crafted inputs that once crashed, hung or fooled a reader.

Each is made from the published layout (the MCAP specification's records, JPEG's markers), with
nothing but the standard library, so the bytes are exactly what the comment says:
- mcap-chunk-2e40.mcap: a zstd chunk whose header declares 2^40 uncompressed bytes (224 B);
- mcap-chunk-16gib.mcap: the same declaring 16 GiB, with a CRC (so a checking reader would
  decompress it whole before reading it);
- mcap-jpeg-65500.mcap: a foxglove.CompressedImage (JSON) whose JPEG's frame header claims
  65500x65500 pixels (the file is under 1 kB);
- mcap-truth-empty.mcap: a 160x96 mono8 foxglove.RawImage frame and a /truth PoseInFrame
  message that is `{}` (no pose at all);
- uart-bare-headers.bin: 1000 v2 message headers and nothing else;
and the seeds of the image and UART fuzz targets (fuzz/corpus/image, fuzz/corpus/uart): an 8x8
grey baseline JPEG (the same two one-code Huffman tables: an all-zero scan is one flat block),
a 5x3 RGB PNG, and a UART stream of boot text, two v2 messages, a v1 one and a cut one.
Run: python3 scripts/make_hostile_fixtures.py (the outputs are committed; tests need no Python).
"""
import base64
import json
import os
import struct
import zlib

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "hostile")
MAGIC = b"\x89MCAP0\r\n"


def string(s):
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def record(op, body):
    return struct.pack("<BQ", op, len(body)) + body


def header():
    return record(0x01, string("") + string("frontnet-compile hostile fixtures"))


def schema(sid, name, data):
    return record(0x03, struct.pack("<H", sid) + string(name) + string("jsonschema") + struct.pack("<I", len(data)) + data)


def channel(cid, sid, topic):
    return record(0x04, struct.pack("<HH", cid, sid) + string(topic) + string("json") + struct.pack("<I", 0))


def message(cid, seq, t, data):
    return record(0x05, struct.pack("<HIQQ", cid, seq, t, t) + data)


def ending(data):
    """DataEnd with the data section's CRC, a footer without a summary, the closing magic."""
    crc = zlib.crc32(data) & 0xFFFFFFFF
    data += record(0x0F, struct.pack("<I", crc))
    return data + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC


def huge_chunk(declared, crc):
    """A chunk of 64 bytes that are not zstd, declaring `declared` bytes once decompressed (and
    a CRC: 0, none, has it streamed; another, checked first, has it decompressed whole)."""
    records = b"\x28\xb5\x2f\xfd" + bytes(60)
    body = struct.pack("<QQQI", 0, 0, declared, crc) + string("zstd") + struct.pack("<Q", len(records)) + records
    return ending(MAGIC + header() + record(0x06, body))


def jpeg_claiming(width, height):
    """SOI, a quantisation table, a baseline frame header of width x height (one component),
    two one-code Huffman tables, a scan header, a few bytes of scan and EOI."""
    dqt = b"\xff\xdb" + struct.pack(">H", 67) + b"\x00" + bytes([1] * 64)
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    table = bytes([1] + [0] * 15) + b"\x00"
    dht = b"\xff\xc4" + struct.pack(">H", 2 + 2 * (1 + 17)) + b"\x00" + table + b"\x10" + table
    sos = b"\xff\xda" + struct.pack(">HB", 8, 1) + b"\x01\x00" + b"\x00\x3f\x00"
    return b"\xff\xd8" + dqt + sof + dht + sos + bytes(16) + b"\xff\xd9"


def png(width, height, rgb_rows):
    """A PNG of 8-bit RGB rows (filter 0), its chunks' CRCs computed."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    raw = b"".join(b"\x00" + row for row in rgb_rows)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def uart_v2(t, pose):
    return bytes([0x90, 0x19, 0x08, 0x32]) + struct.pack("<I4f", t, *pose)


def one_topic(schema_name, topic, payloads):
    data = MAGIC + header() + schema(1, schema_name, b"{}") + channel(1, 1, topic)
    for k, p in enumerate(payloads):
        data += message(1, k, 1_000_000_000 + k * 33_333_333, p)
    return ending(data)


def main():
    os.makedirs(OUT, exist_ok=True)
    files = {
        "mcap-chunk-2e40.mcap": huge_chunk(1 << 40, 0),
        "mcap-chunk-16gib.mcap": huge_chunk(16 << 30, 0xDEADBEEF),
        "mcap-jpeg-65500.mcap": one_topic(
            "foxglove.CompressedImage",
            "/camera/jpeg",
            [json.dumps({"format": "jpeg", "data": base64.b64encode(jpeg_claiming(65500, 65500)).decode()}).encode()],
        ),
        "uart-bare-headers.bin": bytes([0x90, 0x19, 0x08, 0x32]) * 1000,
    }
    frame = {"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "camera", "width": 160, "height": 96,
             "encoding": "mono8", "step": 160, "data": base64.b64encode(bytes(range(256)) * 60).decode()}
    data = MAGIC + header() + schema(1, "foxglove.RawImage", b"{}") + channel(1, 1, "/camera/image")
    data += schema(2, "foxglove.PoseInFrame", b"{}") + channel(2, 2, "/truth")
    data += message(1, 0, 1_000_000_000, json.dumps(frame).encode()) + message(2, 0, 1_000_000_000, b"{}")
    files["mcap-truth-empty.mcap"] = ending(data)
    corpus = os.path.join(os.path.dirname(__file__), "..", "fuzz", "corpus")
    v1 = bytes([0x90, 0x19, 0x08, 0x31]) + struct.pack("<4f", 4.0, 5.0, 6.0, 7.0)
    stream = b"boot\n" + uart_v2(100, (1.0, -2.0, 0.5, 3.25)) + uart_v2(200, (0.0, 0.0, 0.0, -1.0)) + v1
    stream += uart_v2(300, (9.0,) * 4)[:13] + uart_v2(400, (0.5,) * 4)
    rows = [b"".join(bytes((17 * (x + y), 40 * y, 255 - 9 * x)) for x in range(5)) for y in range(3)]
    seeds = {
        os.path.join("image", "seed-8x8.jpg"): jpeg_claiming(8, 8),
        os.path.join("image", "seed-5x3.png"): png(5, 3, rows),
        os.path.join("uart", "seed-stream.bin"): stream,
        os.path.join("uart", "seed-bare-headers.bin"): files["uart-bare-headers.bin"][:400],
    }
    for folder, named in [(OUT, files), (corpus, seeds)]:
        for name, b in sorted(named.items()):
            path = os.path.join(folder, name)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as f:
                f.write(b)
            print(f"{os.path.relpath(path)}: {len(b)} B")


if __name__ == "__main__":
    main()
