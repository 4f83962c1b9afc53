"""Image files of a capture: header probes and decoding (PNG, TIFF, OpenEXR and camera raw)."""

from __future__ import annotations

import logging
from contextlib import contextmanager

import numpy as np

from .._png import png_header, read_png
from ..limits import LIMITS
from ._base import CaptureError, describe

logging.getLogger("tifffile").setLevel(logging.CRITICAL)  # its complaints come back as one CaptureError

SAMPLE_TYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))
# what LibRaw reads (its list of formats, the common suffixes); a raw file is decoded by rawpy
RAW_SUFFIXES = frozenset({".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2", ".raf", ".orf", ".rw2",
                          ".pef", ".srw", ".3fr", ".erf", ".kdc", ".dcr", ".mrw", ".mos", ".iiq", ".rwl", ".x3f", ".raw"})
# linear: no gamma, no automatic brightness, no white balance, camera colours, LibRaw's black left in and its scale
# 1 (user_black=0, user_sat=65535), so the values are the sensor's own and camera.black_level, dark and saturation
# are in its DN (docs/capture.md)
_RAW_DECODING = {"gamma": (1, 1), "no_auto_bright": True, "use_camera_wb": False, "use_auto_wb": False,
                 "user_wb": [1.0, 1.0, 1.0, 1.0], "output_color": "raw", "output_bps": 16, "user_black": 0, "user_sat": 65535}


def decode(path, key):
    """The samples of one image, its header checked first (``probe``)."""
    probe(path, key)
    try:
        if path.suffix.lower() == ".png":
            return read_png(path)
        if path.suffix.lower() == ".exr":
            return _read_exr(path)
        if path.suffix.lower() in RAW_SUFFIXES:
            return _read_raw(path, key)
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
        elif path.suffix.lower() in RAW_SUFFIXES:
            shape, dtype = _raw_header(path, key)
        elif path.suffix.lower() in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(path) as tif:
                page = tif.pages[0]
                shape, dtype = tuple(page.shape), np.dtype(page.dtype)
        else:
            raise CaptureError(f"{path}: {key}: not a PNG, TIFF, OpenEXR or camera raw file name")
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


def _extra(module, what, extra, path, key):
    """The optional ``module`` that reads ``what``, or a ``CaptureError`` naming the file and the extra to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise CaptureError(f"{path}: {key}: reading {what} needs the {module} package: pip install 'scatterscope[{extra}]'") from None


def _openexr(path, key):
    return _extra("OpenEXR", "OpenEXR", "exr", path, key)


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


def _rawpy(path, key):
    return _extra("rawpy", "camera raw", "raw", path, key)


@contextmanager
def _raw_metadata(path, key):
    """A raw file opened by LibRaw for its metadata, without unpacking the sensor data."""
    raw = _rawpy(path, key).RawPy()
    try:
        raw.open_file(str(path))
        yield raw
    finally:
        raw.close()


def _raw_header(path, key):
    """Shape of a raw file's decoded image from its metadata."""
    with _raw_metadata(path, key) as raw:
        sizes = raw.sizes
        rows, cols = (sizes.width, sizes.height) if sizes.flip in (5, 6) else (sizes.height, sizes.width)
        return (rows, cols, 1 if raw.num_colors == 1 else 3), np.dtype(np.uint16)


def _read_raw(path, key):
    """A raw file decoded linearly (``_RAW_DECODING``), demosaiced to RGB or, from a sensor without colours, grey."""
    rawpy = _rawpy(path, key)
    options = dict(_RAW_DECODING, output_color=rawpy.ColorSpace.raw)
    with rawpy.imread(str(path)) as raw:
        image = raw.postprocess(**options)
    return image[..., 0] if image.shape[-1] == 1 else image


def clip_level(path, key, dtype):
    """The value at which a sample of the image at ``path`` clips: a raw file's white level, an integer type's
    largest value; None for float samples."""
    if path.suffix.lower() in RAW_SUFFIXES:
        with _raw_metadata(path, key) as raw:
            return float(raw.white_level)
    return None if dtype.kind == "f" else float(np.iinfo(dtype).max)


def image_format(sets, table="patterns"):
    """Shape, type and ``clip_level`` of the first image of ``(images, full)`` sets; every other must match it."""
    first = None
    for images, full in sets:
        for path in images + (() if full is None else (full,)):
            key = f"{table}.full" if path == full else f"{table}.images"
            shape, dtype = probe(path, key)
            if first is None:
                first, name, clip = (shape, dtype), path.name, clip_level(path, key, dtype)
            elif (shape, dtype) != first:
                raise CaptureError(f"{path}: {key}: is {describe(shape, dtype)}, the first image {name} is {describe(*first)}")
    return first + (clip,)
