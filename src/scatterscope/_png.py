"""A small, exact PNG reader for linear camera images: grey or RGB, 8 or 16 bit.

Pillow (13.0) silently reads a 16-bit RGB PNG as 8 bits, which would lose
the low byte of a scientific capture; this reader decodes the samples as
stored. Interlaced, palette, alpha and sub-byte PNGs are refused.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
from numba import njit

__all__ = ["PNGError", "png_header", "read_png"]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3}


class PNGError(ValueError):
    """A PNG this reader cannot honour."""


def _chunks(data):
    pos = len(SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        yield kind, data[pos + 8:pos + 8 + length]
        pos += 12 + length


def _parse_header(ihdr):
    if len(ihdr) != 13:
        raise PNGError("broken IHDR chunk")
    width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", ihdr)
    if colour not in _CHANNELS:
        raise PNGError(f"colour type {colour} (palette or alpha); only grey or RGB is a linear capture")
    if depth not in (8, 16):
        raise PNGError(f"bit depth {depth}; only 8 or 16 bits are read")
    if interlace:
        raise PNGError("interlaced PNG; save it without interlacing")
    channels = _CHANNELS[colour]
    shape = (height, width) if channels == 1 else (height, width, channels)
    return shape, np.dtype(np.uint8 if depth == 8 else np.uint16)


def png_header(path):
    """Shape and sample type of a PNG from its header, without decoding it."""
    with open(path, "rb") as f:
        head = f.read(33)
    if not head.startswith(SIGNATURE) or head[12:16] != b"IHDR":
        raise PNGError("not a PNG file")
    return _parse_header(head[16:29])


@njit(cache=True)
def _unfilter(raw, rows, stride, bpp):
    """Undo the per-row PNG filters (RFC 2083, Sec. 6) in place of a fresh buffer."""
    out = np.zeros(rows * stride, np.uint8)
    for r in range(rows):
        kind = raw[r * (stride + 1)]
        src = r * (stride + 1) + 1
        dst = r * stride
        for i in range(stride):
            a = np.int32(out[dst + i - bpp]) if i >= bpp else 0
            b = np.int32(out[dst - stride + i]) if r > 0 else 0
            c = np.int32(out[dst - stride + i - bpp]) if (r > 0 and i >= bpp) else 0
            x = np.int32(raw[src + i])
            if kind == 1:
                x += a
            elif kind == 2:
                x += b
            elif kind == 3:
                x += (a + b) // 2
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                x += a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
            elif kind != 0:
                return out, r
            out[dst + i] = x & 0xFF
    return out, -1


def read_png(path):
    """Decode a grey or RGB, 8- or 16-bit PNG into an array of its stored samples."""
    with open(path, "rb") as f:
        data = f.read()
    if not data.startswith(SIGNATURE):
        raise PNGError("not a PNG file")
    chunks = list(_chunks(data))
    if not chunks or chunks[0][0] != b"IHDR":
        raise PNGError("missing IHDR chunk")
    shape, dtype = _parse_header(chunks[0][1])
    rows, bpp = shape[0], dtype.itemsize * (shape[2] if len(shape) == 3 else 1)
    stride = shape[1] * bpp
    try:  # inflate no further than the header needs: a stream that holds more is refused, not decoded
        raw = zlib.decompressobj().decompress(b"".join(body for kind, body in chunks if kind == b"IDAT"),
                                              rows * (stride + 1) + 1)
    except zlib.error as exc:
        raise PNGError(f"corrupt image data: {exc}") from None
    if len(raw) != rows * (stride + 1):
        raise PNGError(f"image data holds {len(raw)} bytes, the header needs {rows * (stride + 1)}")
    out, bad_row = _unfilter(np.frombuffer(raw, np.uint8), rows, stride, bpp)
    if bad_row >= 0:
        raise PNGError(f"unknown filter type in row {bad_row}")
    return out.view(dtype.newbyteorder(">")).astype(dtype).reshape(shape)
