"""The camera's corrections (``capture-format.md``, Images): response, dark, flat, and rectification onto the grid.

Order: decode, linearise (``camera.response``), subtract the dark frames'
mean (or ``camera.black_level``), divide by the flat, then resample by
``camera.rectify``. Saturation is judged on the decoded values first.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

RESPONSES = ("linear", "srgb")  # or a positive number: a pure gamma


def linearise(raw, response, full_scale):
    """Light from decoded values: ``linear`` as they are (float32), ``srgb`` by the inverse sRGB transfer function
    of ``value / full_scale``, a number ``g`` as ``(value / full_scale) ** g``."""
    if response == "linear":
        return raw.astype(np.float32)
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

    @cached_property
    def _points(self):
        """Raw array coordinates (row, column) sampled by every grid pixel centre, float64 ``(2, rows, cols)``."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        rows, cols = self.shape
        y, x = np.mgrid[0:rows, 0:cols] + 0.5
        raw = np.tensordot(inverse, np.stack([x, y, np.ones_like(x)]), axes=1)
        return np.stack([raw[1] / raw[2] - 0.5, raw[0] / raw[2] - 0.5])

    def resample(self, image, saturated):
        """``image`` (rows, cols, channels) on the grid, bilinear; NaN outside the raw frame, saturated where any
        raw pixel it draws on saturated."""
        from scipy.ndimage import map_coordinates

        points = self._points
        out = np.empty(self.shape + image.shape[2:], np.float32)
        clipped = np.empty(out.shape, bool)
        for c in range(image.shape[2]):
            out[..., c] = map_coordinates(image[..., c], points, order=1, mode="constant", cval=np.nan)
            clipped[..., c] = map_coordinates(saturated[..., c].astype(np.float32), points, order=1, mode="constant") > 0
        return out, clipped
