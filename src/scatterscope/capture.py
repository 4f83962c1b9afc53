"""Reading a capture folder (``capture-format.md``, version 1).

This module reads ``capture.toml`` into the geometry the forward model
needs; every refusal names the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .geometry import Geometry

__all__ = ["CaptureError", "CaptureInfo", "read_capture_toml"]

FORMAT = "scatterscope-capture/1"
_KEYS = {
    None: {"format", "camera", "medium", "light", "patterns"},
    "camera": {"pixel_size_mm", "black_level", "saturation"},
    "medium": {"region", "height_mm"},
    "light": {"entry", "direction_deg", "black_level", "sheet_mm"},
    "patterns": {"kind", "width_px", "images", "full"},
}


class CaptureError(ValueError):
    """A capture that cannot be honoured; the message names the file and the key."""


@dataclass(frozen=True)
class CaptureInfo:
    """What ``capture.toml`` says about the geometry and units.

    Attributes
    ----------
    folder : Path
    geometry : Geometry
    pixel_size_mm : float or None
        Side of one pixel on the medium plane; ``None`` means coefficients are per pixel.
    """

    folder: Path
    geometry: Geometry
    pixel_size_mm: float | None

    @property
    def unit(self):
        """Unit of the coefficients the user gives and gets: ``1/mm`` or ``1/px``."""
        return "1/px" if self.pixel_size_mm is None else "1/mm"

    def to_px(self, coefficient):
        """Convert a coefficient from the capture's unit to 1/px (model.md)."""
        return coefficient if self.pixel_size_mm is None else coefficient * self.pixel_size_mm


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class _Reader:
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

    def number(self, table, section, key, *, required=True, positive=False):
        full = f"{section}.{key}"
        if key not in table:
            if required:
                self.fail(full, "missing required key")
            return None
        value = table[key]
        if not _number(value):
            self.fail(full, f"must be a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(full, f"must be > 0, got {value!r}")
        return float(value)


def read_capture_toml(folder):
    """Read ``capture.toml`` of a capture folder.

    Parameters
    ----------
    folder : str or Path
        The capture folder (or its ``capture.toml``).

    Returns
    -------
    CaptureInfo

    Raises
    ------
    CaptureError
        For anything the format says a reader must refuse in ``capture.toml``.
    """
    folder = Path(folder)
    path = folder if folder.suffix == ".toml" else folder / "capture.toml"
    folder = path.parent
    r = _Reader(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CaptureError(f"{path}: missing capture.toml") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureError(f"{path}: unreadable: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CaptureError(f"{path}: not valid TOML: {exc}") from None
    for section, allowed in _KEYS.items():
        table = data if section is None else data.get(section, {})
        if isinstance(table, dict):
            for key in table:
                if key not in allowed:
                    r.fail(key if section is None else f"{section}.{key}", "unknown key")
    if data.get("format") != FORMAT:
        r.fail("format", f"must be {FORMAT!r}, got {data.get('format')!r}")
    camera = r.table(data, "camera", required=False)
    medium = r.table(data, "medium")
    light = r.table(data, "light")
    pixel = r.number(camera, "camera", "pixel_size_mm", required=False, positive=True)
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
        geometry = Geometry(tuple(region), tuple(tuple(p) for p in entry), direction, shape=_image_shape(folder, data))
    except ValueError as exc:
        key = "light.entry" if "entry" in str(exc) or "beam" in str(exc) else "medium.region"
        r.fail(key, str(exc))
    return CaptureInfo(folder, geometry, pixel)


def _image_shape(folder, data):
    """Shape of the first TIFF pattern image, read from its header only; None if unknown."""
    images = data.get("patterns", {}).get("images") if isinstance(data.get("patterns"), dict) else None
    if not images or not isinstance(images[0], str) or not images[0].lower().endswith((".tif", ".tiff")):
        return None
    path = folder / images[0]
    if not path.is_file():
        return None
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            return tuple(tif.pages[0].shape[:2])
    except (OSError, ValueError, IndexError, tifffile.TiffFileError) as exc:
        raise CaptureError(f"{path}: patterns.images: unreadable TIFF: {exc}") from None
