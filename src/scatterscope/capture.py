"""Reading and writing capture folders (``capture-format.md``, version 1).

``read_capture`` checks the whole description and every image header
before any pixel is decoded; ``Capture.frames`` then decodes one image at a
time, so per-pixel statistics stream in the memory of a few frames. Every
refusal is a ``CaptureError`` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._png import png_header, read_png
from .geometry import Geometry, Pattern
from .store import write_toml

__all__ = ["CaptureError", "Capture", "Extrema", "Survey", "read_capture", "survey", "write_capture"]

FORMAT = "scatterscope-capture/1"
_KEYS = {
    None: {"format", "camera", "medium", "light", "patterns"},
    "camera": {"pixel_size_mm", "black_level", "saturation"},
    "medium": {"region", "height_mm"},
    "light": {"entry", "direction_deg", "black_level", "sheet_mm"},
    "patterns": {"kind", "width_px", "images", "full"},
}
_SAMPLE_TYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))


class CaptureError(ValueError):
    """A capture that cannot be honoured; the message names the file and the key."""


@dataclass(frozen=True)
class Extrema:
    """Per-pixel statistics over the pattern images, streamed (arrays (rows, cols, channels)).

    ``max``, ``min`` and ``sum`` are NaN where a pixel saturated in any image;
    ``saturated`` says where.
    """

    max: np.ndarray
    min: np.ndarray
    sum: np.ndarray
    saturated: np.ndarray
    count: int


@dataclass(frozen=True)
class Survey:
    """What a capture's images hold, per channel (arrays of length ``channels``).

    Attributes
    ----------
    peak : ndarray
        Largest raw value in any pattern image.
    dark : ndarray of int
        Pixels at or below the camera's black level in every pattern image.
    saturated : ndarray of int
        Pixels saturated in at least one pattern image.
    beam_pixels : int
        Pixels whose centre lies on the beam (``Geometry.beam_mask``).
    contrast : ndarray
        Median of ``(max - min) / (max + min)`` over the shifts, over the
        bright part of the beam (pixels whose max is at least a tenth of
        the beam's): 1 for perfectly separated stripes, 0 when washed out.
    mean_over_full : ndarray or None
        Median over the same pixels of the pattern images' mean divided by
        the full image; ``(1 + b) / 2`` for a projector black level ``b``.
    """

    peak: np.ndarray
    dark: np.ndarray
    saturated: np.ndarray
    beam_pixels: int
    contrast: np.ndarray
    mean_over_full: np.ndarray | None


@dataclass(frozen=True)
class Capture:
    """A capture folder: its description and lazy access to its images.

    Attributes
    ----------
    folder : Path
    geometry : Geometry
        Region, entry and direction for the forward model (px).
    pixel_size_mm : float or None
        Side of one pixel on the medium plane; ``None``: coefficients are per pixel.
    camera_black : float
        Raw value of a black pixel, subtracted from every image.
    saturation : float or None
        Raw value at or above which a pixel is clipped (masked). Integer
        images default to their largest value; float images to none.
    projector_black : float
        Light in the projector's black stripes, as a fraction of white.
    height_mm, sheet_mm : float or None, (float, float) or None
        Depth of the liquid and the lit band of heights (slab model only).
    kind : {"stripes", "sine"}
    width_px : float
        Lit stripe width along the entry, px; the period is twice this.
    images : tuple of Path
        Pattern images in shift order.
    full : Path or None
        The all-lit image, if any.
    shape : (rows, cols)
    channels : int
        1 (grey) or 3 (RGB).
    dtype : numpy.dtype
        Sample type on disk (uint8, uint16 or float32).
    """

    folder: Path
    geometry: Geometry
    pixel_size_mm: float | None
    camera_black: float = 0.0
    saturation: float | None = None
    projector_black: float = 0.0
    height_mm: float | None = None
    sheet_mm: tuple | None = None
    kind: str = "stripes"
    width_px: float = 1.0
    images: tuple = ()
    full: Path | None = None
    shape: tuple | None = None
    channels: int = 1
    dtype: np.dtype = field(default=np.dtype(np.float32))

    @property
    def unit(self):
        """Unit of the coefficients the user gives and gets: ``1/mm`` or ``1/px``."""
        return "1/px" if self.pixel_size_mm is None else "1/mm"

    def to_px(self, coefficient):
        """Convert a coefficient from the capture's unit to 1/px (model.md)."""
        return coefficient if self.pixel_size_mm is None else coefficient * self.pixel_size_mm

    @property
    def shift_px(self):
        """Shift between consecutive pattern images along the entry, px (``2 w / N``)."""
        return 2.0 * self.width_px / len(self.images)

    def patterns(self):
        """The ``Pattern`` each image lit, in order (format: "Which rays each pattern image lights")."""
        return [Pattern(self.width_px, k * self.shift_px, self.kind) for k in range(len(self.images))]

    @property
    def bit_depth(self):
        return 8 * self.dtype.itemsize

    def read(self, path):
        """One image as float32 ``(rows, cols, channels)``: black level subtracted, saturated pixels NaN.

        Returns
        -------
        image : ndarray
        saturated : ndarray of bool
        """
        raw = _decode(Path(path), self._key(path))
        if raw.shape[:2] != self.shape or raw.dtype != self.dtype:
            raise CaptureError(f"{path}: {self._key(path)}: is {_describe(raw.shape, raw.dtype)}, "
                               f"the first image is {_describe(self.shape + (self.channels,), self.dtype)}")
        if raw.dtype.kind == "f" and not np.all(np.isfinite(raw)):
            raise CaptureError(f"{path}: {self._key(path)}: holds {np.count_nonzero(~np.isfinite(raw))} NaN or infinite values")
        raw = raw.reshape(self.shape + (self.channels,))
        saturated = raw >= self.saturation if self.saturation is not None else np.zeros(raw.shape, bool)
        image = raw.astype(np.float32)
        image -= np.float32(self.camera_black)
        image[saturated] = np.nan
        return image, saturated

    def frames(self):
        """Yield ``(path, image, saturated)`` for each pattern image, decoding one at a time."""
        for path in self.images:
            yield (path, *self.read(path))

    def stack(self):
        """All pattern images as one float32 array ``(N, rows, cols, channels)``, NaN where saturated."""
        out = np.empty((len(self.images),) + self.shape + (self.channels,), np.float32)
        for k, (_, image, _) in enumerate(self.frames()):
            out[k] = image
        return out

    def full_image(self):
        """The all-lit image like ``read``, or ``None`` without one."""
        return None if self.full is None else self.read(self.full)[0]

    def extrema(self):
        """Per-pixel max, min and sum over the pattern images, streaming.

        Peak memory: the decoded raw frame, its float32 copy, and the
        accumulators (max, min in float32, sum in float64, mask): about
        ``(raw + 4 + 4 + 4 + 8 + 1)`` bytes per sample (``docs/capture.md``).
        """
        hi = lo = total = sat = None
        for _, image, saturated in self.frames():
            if hi is None:
                hi, lo, total, sat = image.copy(), image.copy(), image.astype(np.float64), saturated.copy()
            else:
                np.maximum(hi, image, out=hi)
                np.minimum(lo, image, out=lo)
                total += image
                sat |= saturated
        return Extrema(hi, lo, total, sat, len(self.images))

    def description(self):
        """The tables of ``capture.toml`` for this capture: ``write_capture`` writes, ``read_capture`` reads them."""
        start, end = self.geometry.entry
        return {
            "camera": {"pixel_size_mm": self.pixel_size_mm, "black_level": self.camera_black,
                       "saturation": self.saturation},
            "medium": {"region": list(self.geometry.region), "height_mm": self.height_mm},
            "light": {"entry": [list(start), list(end)], "direction_deg": self.geometry.direction_deg,
                      "black_level": self.projector_black, "sheet_mm": None if self.sheet_mm is None else list(self.sheet_mm)},
            "patterns": {"kind": self.kind, "width_px": self.width_px, "images": [self._name(p) for p in self.images],
                         "full": None if self.full is None else self._name(self.full)},
        }

    def _name(self, path):
        return Path(path).relative_to(self.folder).as_posix()

    def _key(self, path):
        return "patterns.full" if path == self.full else "patterns.images"


def survey(capture):
    """Check every image of ``capture`` and summarise it (``Survey``); streams one image at a time."""
    ext = capture.extrema()
    beam = capture.geometry.beam_mask()
    hi, lo = ext.max[beam], ext.min[beam]
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN channels give NaN, reported as such
        bright = hi >= 0.1 * np.nanmax(hi, axis=0)
        contrast = np.nanmedian(np.where(bright & (hi > 0), (hi - lo) / (hi + lo), np.nan), axis=0)
        ratio = None
        full = capture.full_image()
        if full is not None:
            mean = ext.sum[beam] / ext.count
            ratio = np.nanmedian(np.where(bright & (full[beam] > 0), mean / full[beam], np.nan), axis=0)
        peak = np.nanmax(ext.max, axis=(0, 1)) + capture.camera_black
    return Survey(peak, np.sum(ext.max <= 0, axis=(0, 1)), ext.saturated.sum(axis=(0, 1)), int(beam.sum()),
                  contrast, ratio)


def _describe(shape, dtype):
    return f"{' x '.join(str(v) for v in shape)} {np.dtype(dtype).name}"


def _decode(path, key):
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


def _probe(path, key):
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
    if dtype not in _SAMPLE_TYPES:
        raise CaptureError(f"{path}: {key}: samples are {dtype.name}; uint8, uint16 or float32 are read")
    if len(shape) == 2:
        shape = shape + (1,)
    if len(shape) != 3 or shape[2] not in (1, 3):
        raise CaptureError(f"{path}: {key}: shape {shape}; grey (rows, cols) or RGB (rows, cols, 3) is read")
    return shape, dtype


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class _Reader:
    """Typed access to the tables of one ``capture.toml``; failures name the file and key."""

    def __init__(self, path):
        self.path = path

    def fail(self, key, what):
        raise CaptureError(f"{self.path}: {key}: {what}")

    def table(self, data, name, required=True):
        if name not in data:
            if required:
                self.fail(f"[{name}]", "missing table")
            return {}
        if not isinstance(data[name], dict):
            self.fail(name, "must be a table")
        return data[name]

    def number(self, table, section, key, *, required=True, low=None, high=None, default=None):
        """A finite number; ``low``/``high`` are ``(bound, inclusive)`` limits."""
        full = f"{section}.{key}"
        if key not in table:
            if required:
                self.fail(full, "missing required key")
            return default
        value = table[key]
        if not _number(value):
            self.fail(full, f"must be a finite number, got {value!r}")
        if low is not None and not (value >= low[0] if low[1] else value > low[0]):
            self.fail(full, f"must be {'>=' if low[1] else '>'} {low[0]:g}, got {value!r}")
        if high is not None and not (value <= high[0] if high[1] else value < high[0]):
            self.fail(full, f"must be {'<=' if high[1] else '<'} {high[0]:g}, got {value!r}")
        return float(value)

    def string(self, table, section, key, *, required=True):
        full = f"{section}.{key}"
        if key not in table:
            if required:
                self.fail(full, "missing required key")
            return None
        if not isinstance(table[key], str) or not table[key]:
            self.fail(full, f"must be a non-empty string, got {table[key]!r}")
        return table[key]

    def image_path(self, folder, name, key):
        path = folder / name
        if Path(name).is_absolute() or not path.resolve().is_relative_to(folder.resolve()):
            self.fail(key, f"image path {name!r} leaves the capture folder")
        return path


def _load(path):
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CaptureError(f"{path}: missing capture.toml") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureError(f"{path}: unreadable: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaptureError(f"{path}: not valid TOML: {exc}") from None


def _check_keys(r, data):
    for section, allowed in _KEYS.items():
        table = data if section is None else data.get(section, {})
        if isinstance(table, dict):
            for key in table:
                if key not in allowed:
                    r.fail(key if section is None else f"{section}.{key}", "unknown key")
    if data.get("format") != FORMAT:
        r.fail("format", f"must be {FORMAT!r}, got {data.get('format')!r}")


def _geometry(r, medium, light, shape):
    region = medium.get("region")
    if region is None:
        r.fail("medium.region", "missing required key")
    if not (isinstance(region, list) and len(region) == 4 and all(isinstance(v, int) and not isinstance(v, bool) for v in region)):
        r.fail("medium.region", f"must be four integers [x0, y0, x1, y1], got {region!r}")
    entry = light.get("entry")
    if entry is None:
        r.fail("light.entry", "missing required key")
    if not (isinstance(entry, list) and len(entry) == 2
            and all(isinstance(p, list) and len(p) == 2 and all(_number(c) for c in p) for p in entry)):
        r.fail("light.entry", f"must be two [x, y] number pairs, got {entry!r}")
    direction = r.number(light, "light", "direction_deg")
    try:
        return Geometry(tuple(region), tuple(tuple(p) for p in entry), direction, shape=shape)
    except ValueError as exc:
        key = "light.entry" if "entry" in str(exc) or "beam" in str(exc) else "medium.region"
        r.fail(key, str(exc))


def _slab(r, medium, light):
    height = r.number(medium, "medium", "height_mm", required=False, low=(0.0, False))
    sheet = light.get("sheet_mm")
    if sheet is None:
        return height, None
    if height is None:
        r.fail("light.sheet_mm", "needs medium.height_mm")
    if not (isinstance(sheet, list) and len(sheet) == 2 and all(_number(v) for v in sheet)):
        r.fail("light.sheet_mm", f"must be two heights [low, high] in mm, got {sheet!r}")
    if not 0.0 <= sheet[0] < sheet[1] <= height:
        r.fail("light.sheet_mm", f"must satisfy 0 <= low < high <= medium.height_mm = {height:g}, got {sheet!r}")
    return height, (float(sheet[0]), float(sheet[1]))


def _pattern_files(r, folder, patterns):
    kind = r.string(patterns, "patterns", "kind", required=False) or "stripes"
    if kind not in ("stripes", "sine"):
        r.fail("patterns.kind", f"must be 'stripes' or 'sine', got {kind!r}")
    width = r.number(patterns, "patterns", "width_px", low=(0.0, False))
    names = patterns.get("images")
    if names is None:
        r.fail("patterns.images", "missing required key")
    if not (isinstance(names, list) and all(isinstance(n, str) and n for n in names)):
        r.fail("patterns.images", f"must be a list of file names, got {names!r}")
    least = 3 if kind == "sine" else 2
    if len(names) < least:
        r.fail("patterns.images", f"{kind} need at least {least} images, got {len(names)}")
    images = tuple(r.image_path(folder, n, "patterns.images") for n in names)
    full = r.string(patterns, "patterns", "full", required=False)
    return kind, width, images, None if full is None else r.image_path(folder, full, "patterns.full")


def _image_format(images, full):
    """Shape and type of the first image; every other must match it."""
    first = None
    for path in images + (() if full is None else (full,)):
        key = "patterns.full" if path == full else "patterns.images"
        shape, dtype = _probe(path, key)
        if first is None:
            first = (shape, dtype)
        elif (shape, dtype) != first:
            raise CaptureError(f"{path}: {key}: is {_describe(shape, dtype)}, "
                               f"the first image {images[0].name} is {_describe(*first)}")
    return first


def _camera(r, camera, dtype):
    black = r.number(camera, "camera", "black_level", required=False, low=(0.0, True), default=0.0)
    default = None if dtype.kind == "f" else float(np.iinfo(dtype).max)
    saturation = r.number(camera, "camera", "saturation", required=False, default=default)
    if saturation is not None and saturation <= black:
        r.fail("camera.saturation", f"must be above camera.black_level = {black:g}, got {saturation:g}")
    return black, saturation


def read_capture(folder, *, images=True):
    """Read and check a capture folder.

    Parameters
    ----------
    folder : str or Path
        The capture folder (or its ``capture.toml``).
    images : bool
        Check every image file (existence, header, shape, type). With
        ``False`` only ``capture.toml`` is checked, as a plan for a capture
        not yet taken: the frame shape is the first image's if it exists
        (header only), else the region's.

    Returns
    -------
    Capture

    Raises
    ------
    CaptureError
        For anything ``capture-format.md`` says a reader must refuse. NaN or
        infinite samples are found when an image is decoded (``Capture.read``).
    """
    folder = Path(folder)
    path = folder if folder.suffix == ".toml" else folder / "capture.toml"
    folder = path.parent
    r = _Reader(path)
    data = _load(path)
    _check_keys(r, data)
    camera = r.table(data, "camera", required=False)
    medium, light = r.table(data, "medium"), r.table(data, "light")
    patterns = r.table(data, "patterns")
    pixel = r.number(camera, "camera", "pixel_size_mm", required=False, low=(0.0, False))
    projector_black = r.number(light, "light", "black_level", required=False, low=(0.0, True), high=(1.0, False), default=0.0)
    height, sheet = _slab(r, medium, light)
    kind, width, files, full = _pattern_files(r, folder, patterns)
    if images:
        shape, dtype = _image_format(files, full)
    else:
        shape, dtype = _probe(files[0], "patterns.images") if files[0].exists() else (None, np.dtype(np.float32))
    black, saturation = _camera(r, camera, dtype)
    geometry = _geometry(r, medium, light, None if shape is None else shape[:2])
    return Capture(folder, geometry, pixel, black, saturation, projector_black, height, sheet, kind, width,
                   files, full, geometry.shape, 1 if shape is None else shape[2], dtype)


def write_capture(folder, capture, frames, full=None):
    """Write ``capture`` into ``folder``: its ``capture.toml`` and its images as TIFF.

    Parameters
    ----------
    folder : Path
        An existing, empty folder (``store.output_folder`` makes it atomic);
        image names are taken relative to ``capture.folder``.
    capture : Capture
    frames : sequence of ndarray
        The pattern images (uint8, uint16 or float32), in order.
    full : ndarray, optional
        The all-lit image, written when ``capture.full`` names it.
    """
    import tifffile

    folder = Path(folder)
    named = list(zip(capture.images, frames)) + ([] if capture.full is None else [(capture.full, full)])
    for path, image in named:
        tifffile.imwrite(folder / capture._name(path), image, photometric="rgb" if image.ndim == 3 else "minisblack")
    write_toml(folder / "capture.toml", {"format": FORMAT, **capture.description()})
