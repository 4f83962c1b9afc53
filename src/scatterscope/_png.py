"""PNG for linear camera images: grey or RGB, 8 or 16 bit, its header read and checked before OpenCV decodes it.

Pillow (13.0) silently reads a 16-bit RGB PNG as 8 bits, which would lose
the low byte of a scientific capture; OpenCV keeps the samples as stored.
Interlaced, palette, alpha and sub-byte PNGs are refused from the header,
before anything is decoded (a palette image would otherwise come back as
RGB, which is no linear capture).
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["PNGError", "png_header", "read_png"]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3}


class PNGError(ValueError):
    """A PNG this reader cannot honour."""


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


def read_png(path):
    """Decode a grey or RGB, 8- or 16-bit PNG into an array of its stored samples (OpenCV), its header checked first."""
    import cv2

    shape, dtype = png_header(path)
    image = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise PNGError("corrupt image data")
    if image.shape != shape or image.dtype != dtype:
        raise PNGError(f"decoded as {image.shape} {image.dtype}, the header says {shape} {dtype}")
    return image[..., ::-1].copy() if image.ndim == 3 else image
