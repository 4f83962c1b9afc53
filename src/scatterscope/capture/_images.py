"""Image files of a capture: header probes and decoding (PNG, TIFF and OpenEXR)."""

from __future__ import annotations

import logging

import numpy as np

from .._png import png_header, read_png
from ..limits import LIMITS
from ._base import CaptureError, describe

logging.getLogger("tifffile").setLevel(logging.CRITICAL)  # its complaints come back as one CaptureError

SAMPLE_TYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))


def decode(path, key):
    """The samples of one image, its header checked first (``probe``)."""
    probe(path, key)
    try:
        if path.suffix.lower() == ".png":
            return read_png(path)
        if path.suffix.lower() == ".exr":
            return _read_exr(path)
        import tifffile

        with tifffile.TiffFile(path) as tif:
            if len(tif.pages) != 1:
                raise CaptureError(f"{path}: {key}: holds {len(tif.pages)} pages, one image per file is expected")
            return tif.pages[0].asarray()
    except FileNotFoundError:
        raise CaptureError(f"{path}: {key}: missing image") from None
    except CaptureError:
        raise
    except Exception as exc:  # any decoder failure is an unreadable image, named
        raise CaptureError(f"{path}: {key}: unreadable image: {exc}") from None


def probe(path, key):
    """Shape and sample type of an image from its header only."""
    if not path.is_file():
        raise CaptureError(f"{path}: {key}: missing image")
    try:
        if path.suffix.lower() == ".png":
            shape, dtype = png_header(path)
        elif path.suffix.lower() == ".exr":
            shape, dtype = _exr_header(path, key)
        elif path.suffix.lower() in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(path) as tif:
                page = tif.pages[0]
                shape, dtype = tuple(page.shape), np.dtype(page.dtype)
        else:
            raise CaptureError(f"{path}: {key}: not a PNG, TIFF or OpenEXR file name")
    except CaptureError:
        raise
    except Exception as exc:  # any header failure is an unreadable image, named
        raise CaptureError(f"{path}: {key}: unreadable image: {exc}") from None
    if dtype not in SAMPLE_TYPES:
        raise CaptureError(f"{path}: {key}: samples are {dtype.name}; uint8, uint16 or float32 are read")
    if len(shape) == 2:
        shape = shape + (1,)
    if len(shape) != 3 or shape[2] not in (1, 3):
        raise CaptureError(f"{path}: {key}: shape {shape}; grey (rows, cols) or RGB (rows, cols, 3) is read")
    if shape[0] * shape[1] > LIMITS["image_pixels"]:
        raise CaptureError(f"{path}: {key}: {shape[1]} x {shape[0]} px is beyond the limit of "
                           f"{LIMITS['image_pixels'] / 1e6:g} megapixels per image (docs/capture.md, Limits)")
    return shape, dtype


def _openexr(path, key):
    try:
        import OpenEXR
    except ImportError:
        raise CaptureError(f"{path}: {key}: reading OpenEXR needs the OpenEXR package: pip install 'scatterscope[exr]'") from None
    return OpenEXR


def _exr_header(path, key):
    """Shape and sample type (half and float are read as float32) from an OpenEXR header; grey or R, G, B."""
    with _openexr(path, key).File(str(path), header_only=True) as f:  # the header lives as long as the file is open
        (x0, y0), (x1, y1) = f.header()["dataWindow"]
        names = sorted(c.name for c in f.header()["channels"])
    if names not in (["B", "G", "R"],) and len(names) != 1:
        raise CaptureError(f"{path}: {key}: OpenEXR channels {names}; one (grey) or R, G, B are read")
    return (int(y1 - y0 + 1), int(x1 - x0 + 1), 1 if len(names) == 1 else 3), np.dtype(np.float32)


def _read_exr(path):
    with _openexr(path, "image").File(str(path)) as f:
        channels = {name: c.pixels for name, c in f.channels().items()}
    if "RGB" in channels:
        image = channels["RGB"]
    elif len(channels) == 1:
        image = next(iter(channels.values()))
    else:
        image = np.stack([channels[c] for c in "RGB"], axis=-1)
    return np.ascontiguousarray(image, dtype=np.float32)


def image_format(sets, table="patterns"):
    """Shape and type of the first image of ``(images, full)`` sets; every other must match it."""
    first = None
    for images, full in sets:
        for path in images + (() if full is None else (full,)):
            key = f"{table}.full" if path == full else f"{table}.images"
            shape, dtype = probe(path, key)
            if first is None:
                first, name = (shape, dtype), path.name
            elif (shape, dtype) != first:
                raise CaptureError(f"{path}: {key}: is {describe(shape, dtype)}, the first image {name} is {describe(*first)}")
    return first
