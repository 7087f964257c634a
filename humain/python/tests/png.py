"""A PNG reader and writer in pure Python (zlib and NumPy), for the 8-bit RGB files our
datasets and fixtures hold: the tests decode frames without the package under test, so a
frame that the package decoded wrongly cannot agree with itself."""

import struct
import zlib

import numpy as np


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def read_png(path):
    """H x W x 3 uint8 of an 8-bit RGB, non-interlaced PNG (anything else is refused)."""
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path}: not a PNG"
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, colour, _, _, interlace = header
    assert (depth, colour, interlace) == (8, 2, 0), f"{path}: not 8-bit RGB: {header}"
    raw = zlib.decompress(idat)
    stride, bpp = w * 3, 3
    out = np.zeros((h, stride), dtype=np.int64)
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int64)
        up = out[y - 1] if y > 0 else np.zeros(stride, np.int64)
        if f == 0:
            row = line
        elif f == 2:
            row = (line + up) % 256
        else:
            # Sub, Average and Paeth depend on the pixel to the left: byte by byte.
            row = np.zeros(stride, np.int64)
            for x in range(stride):
                left = row[x - bpp] if x >= bpp else 0
                upleft = up[x - bpp] if x >= bpp else 0
                pred = {1: left, 3: (left + up[x]) // 2, 4: _paeth(left, up[x], upleft)}[f]
                row[x] = (line[x] + pred) % 256
        out[y] = row
    return out.astype(np.uint8).reshape(h, w, 3)


def write_png(path, rgb):
    """An H x W x 3 uint8 array as an 8-bit RGB PNG (no filtering)."""
    h, w, _ = rgb.shape

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    rows = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))
    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))
