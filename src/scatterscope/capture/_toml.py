"""``capture.toml``: parsing and checking the description of a capture."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from ..geometry import Geometry
from ..limits import LIMITS
from ._base import CaptureError
from ._corrections import RESPONSES, Rectify
from ._images import probe

FORMAT = "scatterscope-capture/1"
_KEYS = {
    None: {"format", "camera", "medium", "light", "patterns", "sweep"},
    "camera": {"pixel_size_mm", "black_level", "saturation", "dark", "flat", "response", "rectify"},
    "medium": {"region", "height_mm"},
    "light": {"entry", "direction_deg", "black_level", "sheet_mm"},
    "patterns": {"kind", "width_px", "images", "full"},
    "sweep": {"positions_mm", "images", "full"},
}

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
    rectify = data.get("camera", {}).get("rectify") if isinstance(data.get("camera"), dict) else None
    if isinstance(rectify, dict):
        for key in rectify:
            if key not in ("matrix", "size", "camera_mm"):
                r.fail(f"camera.rectify.{key}", "unknown key")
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
        geometry = Geometry(tuple(region), tuple(tuple(p) for p in entry), direction, shape=shape)
    except ValueError as exc:
        key = "light.entry" if "entry" in str(exc) or "beam" in str(exc) else "medium.region"
        r.fail(key, str(exc))
    if not geometry.beam_mask().any():
        r.fail("light.direction_deg", f"rays entering along {entry} at {direction:g} deg cross no pixel of "
                                      f"medium.region {region}: the beam misses the tank")
    return geometry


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


def _names(r, value, key, least, kind):
    if not (isinstance(value, list) and all(isinstance(n, str) and n for n in value)):
        r.fail(key, f"must be a list of file names, got {value!r}")
    if len(value) < least:
        r.fail(key, f"{kind} need at least {least} images, got {len(value)}")
    if len(value) > LIMITS["images"]:
        r.fail(key, f"{len(value)} images are beyond the limit of {LIMITS['images']}")
    return value


def _pattern_files(r, folder, patterns, swept):
    """Kind, width, and the ``(images, full)`` of each stripe set (one unless swept)."""
    kind = r.string(patterns, "patterns", "kind", required=False) or "stripes"
    if kind not in ("stripes", "sine"):
        r.fail("patterns.kind", f"must be 'stripes' or 'sine', got {kind!r}")
    width = r.number(patterns, "patterns", "width_px", low=(0.0, False))
    least = 3 if kind == "sine" else 2
    if swept:
        for key in ("images", "full"):
            if key in patterns:
                r.fail(f"patterns.{key}", "a swept capture lists its images in [sweep]")
        return kind, width
    names = patterns.get("images")
    if names is None:
        r.fail("patterns.images", "missing required key")
    images = tuple(r.image_path(folder, n, "patterns.images") for n in _names(r, names, "patterns.images", least, kind))
    full = r.string(patterns, "patterns", "full", required=False)
    return kind, width, ((images, None if full is None else r.image_path(folder, full, "patterns.full")),)


def _sweep(r, folder, sweep, kind):
    """Positions and the ``(images, full)`` of each cross-section of a swept capture."""
    positions = sweep.get("positions_mm")
    if not (isinstance(positions, list) and positions and all(_number(v) for v in positions)):
        r.fail("sweep.positions_mm", f"must be a non-empty list of positions in mm, got {positions!r}")
    if any(b <= a for a, b in zip(positions, positions[1:])):
        r.fail("sweep.positions_mm", f"must increase, got {positions!r}")
    sets = sweep.get("images")
    if not (isinstance(sets, list) and len(sets) == len(positions)):
        r.fail("sweep.images", f"must hold one list of images per position ({len(positions)}), got {sets!r}")
    least = 3 if kind == "sine" else 2
    sets = [_names(r, names, "sweep.images", least, kind) for names in sets]
    if len({len(names) for names in sets}) != 1:
        r.fail("sweep.images", f"every position needs the same number of shifts, got {[len(n) for n in sets]}")
    full = sweep.get("full")
    if full is not None and not (isinstance(full, list) and len(full) == len(positions) and all(isinstance(n, str) and n for n in full)):
        r.fail("sweep.full", f"must be one file name per position ({len(positions)}), got {full!r}")
    return tuple(float(v) for v in positions), tuple(
        (tuple(r.image_path(folder, n, "sweep.images") for n in names),
         None if full is None else r.image_path(folder, full[i], "sweep.full"))
        for i, names in enumerate(sets))


def _camera(r, camera, clip):
    black = r.number(camera, "camera", "black_level", required=False, low=(0.0, True), default=0.0)
    saturation = r.number(camera, "camera", "saturation", required=False, default=clip)
    if saturation is not None and saturation <= black:
        r.fail("camera.saturation", f"must be above camera.black_level = {black:g}, got {saturation:g}")
    return black, saturation




def _response(r, camera, dtype):
    response = camera.get("response", "linear")
    if isinstance(response, str):
        if response not in RESPONSES:
            r.fail("camera.response", f"must be 'linear', 'srgb' or a positive number (a gamma), got {response!r}")
        if response == "srgb" and dtype != np.uint8:
            r.fail("camera.response", f"'srgb' is an 8-bit encoding; these images are {dtype.name}")
        return response
    if not (_number(response) and response > 0):
        r.fail("camera.response", f"must be 'linear', 'srgb' or a positive number (a gamma), got {response!r}")
    return float(response)


def _rectify(r, camera):
    table = camera.get("rectify")
    if table is None:
        return None
    if not isinstance(table, dict):
        r.fail("camera.rectify", "must be a table")
    matrix, size = table.get("matrix"), table.get("size")
    if not (isinstance(matrix, list) and len(matrix) == 3
            and all(isinstance(row, list) and len(row) == 3 and all(_number(v) for v in row) for row in matrix)):
        r.fail("camera.rectify.matrix", f"must be a 3 x 3 list of numbers, got {matrix!r}")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
        r.fail("camera.rectify.size", f"must be two positive integers [width, height], got {size!r}")
    if size[0] * size[1] > LIMITS["image_pixels"]:
        r.fail("camera.rectify.size", f"{size[0]} x {size[1]} px is beyond the limit of {LIMITS['image_pixels'] / 1e6:g} megapixels")
    m = np.array(matrix, float)
    if abs(np.linalg.det(m)) <= 1e-12 * np.abs(m).max() ** 3:
        r.fail("camera.rectify.matrix", "is singular: it maps the image onto a line or a point")
    camera = table.get("camera_mm")
    if camera is not None and not (isinstance(camera, list) and len(camera) == 3 and all(_number(v) for v in camera)
                                   and camera[2] > 0):
        r.fail("camera.rectify.camera_mm", "must be three numbers [x, y, height], mm, the height above the board > 0, "
                                           f"got {camera!r}")
    rectify = Rectify(tuple(map(tuple, matrix)), tuple(size), None if camera is None else tuple(map(float, camera)))
    if not (rectify.depth() > 0).all():
        r.fail("camera.rectify.matrix", f"maps part of the {size[0]} x {size[1]} grid behind the camera")
    return rectify


def _frames(r, folder, camera, black_given, shape):
    """``camera.dark`` (a list of frames) and ``camera.flat``, each of the images' shape (checked when it is known)."""
    dark, flat = camera.get("dark"), r.string(camera, "camera", "flat", required=False)
    if dark is not None:
        if black_given:
            r.fail("camera.dark", "give dark frames or camera.black_level, not both")
        dark = tuple(r.image_path(folder, n, "camera.dark") for n in _names(r, dark, "camera.dark", 1, "dark frames"))
    flat = None if flat is None else r.image_path(folder, flat, "camera.flat")
    for key, path in [("camera.dark", p) for p in dark or ()] + ([("camera.flat", flat)] if flat else []):
        frame = None if shape is None else probe(path, key)[0]
        if frame is not None and frame != shape:
            r.fail(key, f"{path.name} is {frame[1]} x {frame[0]} px with {frame[2]} channels; the images are "
                        f"{shape[1]} x {shape[0]} with {shape[2]}")
    return dark, flat


def read_description(path, image_format):
    """Check ``capture.toml`` at ``path``; return the keyword arguments of ``Capture``.

    ``image_format(sets, table)`` gives ``(shape, dtype, clip)`` of the images
    of every ``(images, full)`` set (or ``(None, float32, None)`` when they
    are not checked); the frame shape bounds the region, ``clip`` (where a
    sample clips: the type's largest value, a raw file's white level) is the
    default saturation.
    """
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
    swept = "sweep" in data
    kind, width, *sets = _pattern_files(r, folder, patterns, swept)
    positions = None
    if swept:
        positions, sets = _sweep(r, folder, r.table(data, "sweep"), kind)
    else:
        sets = sets[0]
    shape, dtype, clip = image_format(sets, "sweep" if swept else "patterns")
    black, saturation = _camera(r, camera, clip)
    response, rectify = _response(r, camera, dtype), _rectify(r, camera)
    dark, flat = _frames(r, folder, camera, "black_level" in camera, shape)
    grid = rectify.shape if rectify is not None else None if shape is None else shape[:2]
    geometry = _geometry(r, medium, light, grid)
    images, full = sets[0]
    return dict(folder=folder, geometry=geometry, pixel_size_mm=pixel, camera_black=black, saturation=saturation,
                dark=dark, flat=flat, response=response, rectify=rectify, raw_shape=None if shape is None else shape[:2],
                projector_black=projector_black, height_mm=height, sheet_mm=sheet, kind=kind, width_px=width,
                images=images, full=full, shape=geometry.shape, channels=1 if shape is None else shape[2], dtype=dtype,
                source="sweep" if swept else "patterns",
                sweep=None if positions is None else tuple((p, i, f) for p, (i, f) in zip(positions, sets)))
