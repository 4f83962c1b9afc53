"""The camera's corrections (``capture-format.md``, Images): response, dark, flat, and rectification onto the grid.

Order: decode, linearise (``camera.response``), subtract the dark frames'
mean (or ``camera.black_level``), divide by the flat, then resample by
``camera.rectify``. Saturation is judged on the decoded values first.

Integer images are linearised through a table of every value (the same
numbers as the formula, at a gather's cost), and the rectification's
bilinear resampling runs in one compiled pass (``_bilinear``) over each
grid pixel's raw neighbours and weights, found once per capture;
``Rectify.resample_reference`` (SciPy's ``map_coordinates``) is the
reference it is tested against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit, prange

RESPONSES = ("linear", "srgb")  # or a positive number: a pure gamma


def linearise(raw, response, full_scale):
    """Light from decoded values: ``linear`` as they are (float32), ``srgb`` by the inverse sRGB transfer function
    of ``value / full_scale``, a number ``g`` as ``(value / full_scale) ** g``."""
    if response == "linear":
        return raw.astype(np.float32)
    if raw.dtype.kind == "u":
        return _table(response, raw.dtype.str, float(full_scale))[raw]
    return _formula(raw, response, full_scale)


@lru_cache(maxsize=4)
def _table(response, dtype, full_scale):
    """``linearise`` of every value of an unsigned integer type, float32."""
    return _formula(np.arange(np.iinfo(np.dtype(dtype)).max + 1), response, full_scale)


def _formula(raw, response, full_scale):
    v = raw.astype(np.float64) / full_scale
    if response == "srgb":
        return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4).astype(np.float32)
    return (np.maximum(v, 0.0) ** float(response)).astype(np.float32)


@dataclass(frozen=True)
class Rectify:
    """``camera.rectify``: a homography from raw image coordinates to the medium grid, and the grid's size.

    Coordinates are continuous, pixel ``(x, y)`` covering ``[x, x + 1) x [y, y + 1)``
    on both sides (the geometry's convention).
    """

    matrix: tuple
    size: tuple  # (width, height), pixels

    @property
    def shape(self):
        return (self.size[1], self.size[0])

    def depth(self):
        """The homogeneous coordinate of the raw point behind each grid corner (all > 0: in front of the camera)."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        w, h = self.size
        corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float)
        return corners @ inverse[2]

    def _points(self, first=0, last=None):
        """Raw array coordinates (row, column) sampled by the centres of grid rows ``first:last``, float64
        ``(2, rows, cols)``."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        rows, cols = self.shape
        y, x = np.mgrid[first:rows if last is None else min(last, rows), 0:cols] + 0.5
        raw = np.tensordot(inverse, np.stack([x, y, np.ones_like(x)]), axes=1)
        return np.stack([raw[1] / raw[2] - 0.5, raw[0] / raw[2] - 0.5])

    @lru_cache(maxsize=1)  # noqa: B019 (frozen and hashable; one capture's rectification is read image after image)
    def _neighbours(self, raw_shape, chunk=256):
        """Per grid pixel: the raw pixel above and left of the point it samples (row -1 outside the frame), int16
        where the raw frame allows, and the point's offsets from it, float32; made ``chunk`` grid rows at a time (no
        frame-sized float64)."""
        rows, cols = self.shape
        index = np.int16 if max(raw_shape) <= np.iinfo(np.int16).max else np.int32
        r0, c0 = np.empty((rows, cols), index), np.empty((rows, cols), index)
        dy, dx = np.empty((rows, cols), np.float32), np.empty((rows, cols), np.float32)
        for start in range(0, rows, chunk):
            r, c = self._points(start, start + chunk)
            inside = (r >= 0) & (r <= raw_shape[0] - 1) & (c >= 0) & (c <= raw_shape[1] - 1)
            fr, fc = np.floor(r), np.floor(c)
            part = slice(start, start + len(r))
            r0[part], c0[part] = np.where(inside, fr, -1), np.where(inside, fc, 0)
            dy[part], dx[part] = r - fr, c - fc
        return r0, c0, dy, dx

    def resample(self, image, saturated):
        """``image`` (rows, cols, channels) on the grid, bilinear; NaN outside the raw frame, saturated where any
        raw pixel it draws on saturated."""
        out = np.empty(self.shape + image.shape[2:], np.float32)
        clipped = np.empty(out.shape, bool)
        _bilinear(np.ascontiguousarray(image, np.float32), saturated, *self._neighbours(image.shape[:2]), out, clipped)
        return out, clipped

    def resample_reference(self, image, saturated):
        """``resample`` by SciPy's ``map_coordinates`` (order 1, constant NaN outside)."""
        from scipy.ndimage import map_coordinates

        points = self._points()
        out = np.empty(self.shape + image.shape[2:], np.float32)
        clipped = np.empty(out.shape, bool)
        for c in range(image.shape[2]):
            out[..., c] = map_coordinates(image[..., c], points, order=1, mode="constant", cval=np.nan)
            clipped[..., c] = map_coordinates(saturated[..., c].astype(np.float32), points, order=1, mode="constant") > 0
        return out, clipped


@njit(parallel=True, cache=True)
def _bilinear(image, saturated, r0, c0, dy, dx, out, clipped):
    """``Rectify.resample``'s pass: each grid pixel from its four raw neighbours (``Rectify._neighbours``)."""
    rows, cols, channels = out.shape
    last_row, last_col = image.shape[0] - 1, image.shape[1] - 1
    for i in prange(rows):
        for j in range(cols):
            a = r0[i, j]
            if a < 0:
                for ch in range(channels):
                    out[i, j, ch] = math.nan
                    clipped[i, j, ch] = False
                continue
            b = c0[i, j]
            a1, b1 = min(a + 1, last_row), min(b + 1, last_col)
            wy, wx = dy[i, j], dx[i, j]
            for ch in range(channels):
                top = image[a, b, ch] + wx * (image[a, b1, ch] - image[a, b, ch])
                bottom = image[a1, b, ch] + wx * (image[a1, b1, ch] - image[a1, b, ch])
                out[i, j, ch] = top + wy * (bottom - top)
                clipped[i, j, ch] = (saturated[a, b, ch] or (wx > 0.0 and saturated[a, b1, ch])
                                     or (wy > 0.0 and (saturated[a1, b, ch] or (wx > 0.0 and saturated[a1, b1, ch]))))
