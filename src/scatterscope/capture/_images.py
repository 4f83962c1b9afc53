"""Image files of a capture: header probes and decoding (PNG and TIFF)."""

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
        elif path.suffix.lower() in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(path) as tif:
                page = tif.pages[0]
                shape, dtype = tuple(page.shape), np.dtype(page.dtype)
        else:
            raise CaptureError(f"{path}: {key}: not a PNG or TIFF file name")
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
