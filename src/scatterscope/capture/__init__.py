"""Reading and writing capture folders (``capture-format.md``, version 1).

``read_capture`` checks the whole description and every image header
before any pixel is decoded; ``Capture.frames`` then decodes one image at a
time, so per-pixel statistics stream in the memory of a few frames. Every
refusal is a ``CaptureError`` naming the file and the key.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from ..geometry import Geometry
from ..patterns import Pattern
from ..store import write_toml
from ._base import CaptureError, describe
from ._corrections import Rectify, correct, linearise
from ._images import clip_level, decode, image_format, probe
from ._toml import FORMAT, read_description

__all__ = ["CaptureError", "Capture", "Extrema", "Survey", "read_capture", "survey", "write_capture"]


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
    source : {"patterns", "sweep"}
        The table that lists the images (named in errors).
    sweep : tuple of (position_mm, images, full), or None
        A capture swept across a 3-D object: one stripe set per cross-section
        (``docs/capture.md``); ``images`` and ``full`` are then the first set's.
    dark : tuple of Path, or None
        Frames of the projector's black and the room's light; their mean is
        subtracted instead of ``camera_black``.
    flat : Path or None
        A white target's frame; every image is divided by it (dark removed, mean 1 per channel).
    response : "linear", "srgb" or float
        How the decoded values encode light (a float: a pure gamma).
    rectify : Rectify or None
        The homography onto the medium grid, whose shape is then ``shape``.
    raw_shape : (rows, cols) or None
        The images' own shape on disk (``shape`` unless rectified or binned).
    binning : (factor, x0, y0) or None
        Set by ``binned``: the blocks' side and their origin on the medium grid.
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
    source: str = "patterns"
    sweep: tuple | None = None
    dark: tuple | None = None
    flat: Path | None = None
    response: object = "linear"
    rectify: Rectify | None = None
    raw_shape: tuple | None = None
    binning: tuple | None = None

    def slices(self):
        """``(position_mm, Capture)`` per cross-section: one, at ``None``, unless swept."""
        if self.sweep is None:
            return [(None, self)]
        return [(pos, replace(self, images=images, full=full, sweep=None)) for pos, images, full in self.sweep]

    def named_images(self):
        """Every image path the capture names, in order (all sets of a sweep)."""
        sets = [(self.images, self.full)] if self.sweep is None else [(i, f) for _, i, f in self.sweep]
        return [p for images, full in sets for p in images + (() if full is None else (full,))]

    @property
    def unit(self):
        """Unit of the coefficients the user gives and gets: ``1/mm`` or ``1/px`` (the camera's pixels)."""
        return "1/px" if self.pixel_size_mm is None else "1/mm"

    @property
    def pixel_length(self):
        """Side of one pixel of ``shape`` in the unit's length: mm, or camera pixels (more than 1 when binned)."""
        if self.pixel_size_mm is not None:
            return self.pixel_size_mm
        return 1 if self.binning is None else self.binning[0]

    def to_px(self, coefficient):
        """Convert a coefficient from the capture's unit to 1/px of ``shape`` (model.md).

        Parameters
        ----------
        coefficient : float
            Per the capture's ``unit`` (1/mm with a pixel size).
        """
        return coefficient * self.pixel_length

    def binned(self, factor):
        """This capture read on a grid ``factor`` times coarser: each pixel the mean of a block of the region.

        The blocks start at the region's corner nearest the entry, so the
        entry keeps its wall; the rows and columns on the far sides that fill
        no block are left out (``window``). A block with a saturated pixel is
        saturated. Geometry, stripe width and pixel size follow.

        Parameters
        ----------
        factor : int
            Pixels per block side; 1 returns this capture.
        """
        if factor == 1:
            return self
        if self.binning is not None or self.sweep is not None:
            raise ValueError("only a capture of one cross-section, not yet binned, can be binned")
        x0, y0, x1, y1 = self.geometry.region
        nx, ny = (x1 - x0) // factor, (y1 - y0) // factor
        if nx < 2 or ny < 2:
            raise ValueError(f"binning by {factor} leaves the region {list(self.geometry.region)} under 2 x 2 px")
        (ax, ay), (bx, by) = self.geometry.entry
        left = x1 - x0 - nx * factor if (ax + bx) / 2 > (x0 + x1) / 2 else 0  # the far side's columns go
        top = y1 - y0 - ny * factor if (ay + by) / 2 > (y0 + y1) / 2 else 0
        ox, oy = x0 + left, y0 + top
        entry = tuple(((x - ox) / factor, (y - oy) / factor) for x, y in self.geometry.entry)
        geometry = Geometry((0, 0, nx, ny), entry, self.geometry.direction_deg, (ny, nx))
        return replace(self, geometry=geometry, shape=(ny, nx), width_px=self.width_px / factor,
                       pixel_size_mm=None if self.pixel_size_mm is None else self.pixel_size_mm * factor,
                       raw_shape=self.raw_shape or self.shape, binning=(factor, ox, oy))

    @property
    def window(self):
        """``(x0, y0, x1, y1)``: the part of the medium grid this capture reads (all of it unless binned)."""
        if self.binning is None:
            return (0, 0, self.shape[1], self.shape[0])
        factor, ox, oy = self.binning
        return (ox, oy, ox + factor * self.shape[1], oy + factor * self.shape[0])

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

        Parameters
        ----------
        path : path-like
            An image of the capture's folder.

        Returns
        -------
        image : ndarray
        saturated : ndarray of bool
        """
        raw = self._decoded(path, self._key(path))
        image, saturated = correct(raw, self.response, self._full_scale, self._black,
                                   None if self.flat is None else self._flat, self.saturation)
        if self.rectify is not None:
            image, saturated = self.rectify.resample(image, saturated)
        if self.binning is not None:  # a block with a saturated pixel is NaN, and saturated
            image, saturated = self._blocks(image), self._blocks(saturated).any(axis=(1, 3))
            image = image.mean(axis=(1, 3), dtype=np.float64).astype(np.float32)
        return image, saturated

    def _blocks(self, image):
        """``image``'s window as ``(rows, factor, cols, factor, channels)`` blocks."""
        factor, (x0, y0, x1, y1) = self.binning[0], self.window
        rows, cols = self.shape
        return image[y0:y1, x0:x1].reshape(rows, factor, cols, factor, image.shape[-1])

    def _decoded(self, path, key):
        """The samples of one image file, ``(rows, cols, channels)`` of the images' shape and type, all finite."""
        raw = decode(Path(path), key)
        shape = self.raw_shape or self.shape
        if raw.shape[:2] != shape or raw.dtype != self.dtype:
            raise CaptureError(f"{path}: {key}: is {describe(raw.shape, raw.dtype)}, "
                               f"the first image is {describe(shape + (self.channels,), self.dtype)}")
        if raw.dtype.kind == "f" and not np.all(np.isfinite(raw)):
            raise CaptureError(f"{path}: {key}: holds {np.count_nonzero(~np.isfinite(raw))} NaN or infinite values")
        return raw.reshape(shape + (self.channels,))

    @property
    def _full_scale(self):
        return 1.0 if self.dtype.kind == "f" else float(np.iinfo(self.dtype).max)

    @cached_property
    def _black(self):
        """What a black pixel reads, linearised: the dark frames' mean, or ``camera_black``."""
        if self.dark is None:
            return linearise(np.array(self.camera_black), self.response, self._full_scale)
        total = sum(linearise(self._decoded(p, "camera.dark"), self.response, self._full_scale).astype(np.float64)
                    for p in self.dark)
        return (total / len(self.dark)).astype(np.float32)

    @cached_property
    def _flat(self):
        """The flat frame, linearised, its black removed, normalised to mean 1 per channel."""
        flat = linearise(self._decoded(self.flat, "camera.flat"), self.response, self._full_scale) - self._black
        bad = np.count_nonzero(flat <= 0)
        if bad:
            raise CaptureError(f"{self.flat}: camera.flat: {bad} pixels are zero or negative once the black is removed; "
                               "a flat field divides every image")
        return (flat / flat.mean(axis=(0, 1))).astype(np.float32)

    def frames(self):
        """Yield ``(path, image, saturated)`` for each pattern image, decoding one at a time.

        The full image, when there is one, is decoded and checked first, so
        every command that reads the images refuses a bad one alike.
        """
        if self.full is not None:
            self.read(self.full)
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
        if self.binning is not None:
            raise ValueError("a binned capture has no capture.toml of its own: describe the capture it was binned from")
        start, end = self.geometry.entry
        return {
            "camera": {"pixel_size_mm": self.pixel_size_mm, "black_level": None if self.dark else self.camera_black,
                       "saturation": self.saturation, "dark": None if self.dark is None else [self._name(p) for p in self.dark],
                       "flat": None if self.flat is None else self._name(self.flat),
                       "response": None if self.response == "linear" else self.response,
                       "rectify": None if self.rectify is None else self.rectify.table()},
            "medium": {"region": list(self.geometry.region), "height_mm": self.height_mm},
            "light": {"entry": [list(start), list(end)], "direction_deg": self.geometry.direction_deg,
                      "black_level": self.projector_black, "sheet_mm": None if self.sheet_mm is None else list(self.sheet_mm)},
            **self._image_tables(),
        }

    def _image_tables(self):
        """``[patterns]`` with the images, or ``[patterns]`` and ``[sweep]`` for a swept capture."""
        patterns = {"kind": self.kind, "width_px": self.width_px}
        if self.sweep is None:
            return {"patterns": {**patterns, "images": [self._name(p) for p in self.images],
                                 "full": None if self.full is None else self._name(self.full)}}
        fulls = [f for _, _, f in self.sweep]
        return {"patterns": patterns,
                "sweep": {"positions_mm": [pos for pos, _, _ in self.sweep],
                          "images": [[self._name(p) for p in images] for _, images, _ in self.sweep],
                          "full": None if None in fulls else [self._name(f) for f in fulls]}}

    def _name(self, path):
        return Path(path).relative_to(self.folder).as_posix()

    def _key(self, path):
        return f"{self.source}.full" if path == self.full else f"{self.source}.images"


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
    return Capture(**read_description(path, image_format if images else _first_header))


def _first_header(sets, table):
    """The first image's header if it exists; the description alone otherwise."""
    first = sets[0][0][0]
    if not first.exists():
        return None, np.dtype(np.float32), None
    shape, dtype = probe(first, f"{table}.images")
    return shape, dtype, clip_level(first, f"{table}.images", dtype)


def write_capture(folder, capture, images):
    """Write ``capture`` into ``folder``: its ``capture.toml`` and its images as TIFF.

    Parameters
    ----------
    folder : Path
        An existing, empty folder (``store.output_folder`` makes it atomic);
        image names are taken relative to ``capture.folder``.
    capture : Capture
    images : dict of Path to ndarray
        An image (uint8, uint16 or float32) for every path the capture names
        (``Capture.named_images``).
    """
    import tifffile

    folder = Path(folder)
    for path in capture.named_images():
        image = images[path]
        tifffile.imwrite(folder / capture._name(path), image, photometric="rgb" if image.ndim == 3 else "minisblack")
    write_toml(folder / "capture.toml", {"format": FORMAT, **capture.description()})
