"""The camera's corrections (``capture-format.md``, Images): response, dark, flat, and rectification onto the grid.

Order: decode, linearise (``camera.response``), subtract the dark frames'
mean (or ``camera.black_level``), divide by the flat, then resample by
``camera.rectify``. Saturation is judged on the decoded values first.

Integer images go through one compiled pass (``correct``): each value
linearised through a table of every value (the same numbers as the
formula, at a gather's cost), its black subtracted and its flat divided;
``correct_reference`` is the same in NumPy. The rectification's bilinear
resampling is OpenCV's ``warpPerspective`` (``Rectify.resample``; from
OpenCV 5 its weights are exact, where 4.x rounded them to 1/32 px), with the
frame's edge and the saturated pixels kept as the format says;
``Rectify.resample_reference`` (SciPy's ``map_coordinates``) is the
reference it is tested against.
"""

from __future__ import annotations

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


def correct(raw, response, full_scale, black, flat, saturation):
    """Light from decoded ``raw`` ``(rows, cols, channels)``: ``linearise``d, less ``black``, over ``flat`` (``None``:
    none); ``black`` and ``flat`` a frame's shape or ``(1, 1, channels)``. Returns the light, float32, NaN where
    ``raw`` reaches ``saturation`` (``None``: nowhere), and that mask."""
    if raw.dtype.kind != "u" or (response == "linear" and flat is None and np.ndim(black) < 3):
        return correct_reference(raw, response, full_scale, black, flat, saturation)  # NumPy's cast beats a gather
    table = (np.arange(np.iinfo(raw.dtype).max + 1, dtype=np.float32) if response == "linear"
             else _table(response, raw.dtype.str, float(full_scale)))
    rows, cols, channels = raw.shape

    def rows_of(frame, default):  # a frame, or one value per channel repeated along a row
        frame = np.asarray(default if frame is None else frame, np.float32)
        if frame.shape[:2] == (rows, cols):
            return np.ascontiguousarray(frame).reshape(rows, cols * channels)
        return np.tile(np.broadcast_to(frame, (1, 1, channels)), (1, cols, 1)).reshape(1, cols * channels)

    out, saturated = np.empty((rows, cols * channels), np.float32), np.empty((rows, cols * channels), bool)
    _correct(np.ascontiguousarray(raw).reshape(rows, cols * channels), table, rows_of(black, 0.0), rows_of(flat, 1.0),
             np.inf if saturation is None else float(saturation), out, saturated)
    return out.reshape(raw.shape), saturated.reshape(raw.shape)


def correct_reference(raw, response, full_scale, black, flat, saturation):
    """``correct`` in NumPy, one step after another."""
    saturated = raw >= saturation if saturation is not None else np.zeros(raw.shape, bool)
    image = linearise(raw, response, full_scale)
    image -= np.asarray(black, np.float32)
    if flat is not None:
        image /= flat
    image[saturated] = np.nan
    return image, saturated


@njit(parallel=True, cache=True)
def _correct(raw, table, black, flat, saturation, out, saturated):
    """``correct``'s pass over ``(rows, cols * channels)``; ``black`` and ``flat`` frames of that shape, or one row
    (the channels' values repeated). A loop over the channels inside each pixel took 2.6 times as long."""
    rows, n = raw.shape
    black_step, flat_step = min(black.shape[0] - 1, 1), min(flat.shape[0] - 1, 1)  # 0: one row for every row
    for i in prange(rows):
        b, f = i * black_step, i * flat_step
        for j in range(n):
            v = raw[i, j]
            saturated[i, j] = v >= saturation
            out[i, j] = np.nan if v >= saturation else (table[v] - black[b, j]) / flat[f, j]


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
    camera_mm: tuple | None = None  # the camera's centre: mm from the grid's origin on its axes, and above the board

    @property
    def shape(self):
        return (self.size[1], self.size[0])

    def table(self):
        """``capture.toml``'s ``[camera.rectify]``."""
        table = {"matrix": [list(r) for r in self.matrix], "size": list(self.size)}
        return table if self.camera_mm is None else {**table, "camera_mm": list(self.camera_mm)}

    def depth(self):
        """The homogeneous coordinate of the raw point behind each grid corner (all > 0: in front of the camera)."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        w, h = self.size
        corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float)
        return corners @ inverse[2]

    @property
    def samples(self):
        """Points per side at which a grid pixel samples the raw image: about a raw pixel apart (the raw pixels along
        the longest side of a grid pixel, from the inverse homography's derivative at the grid's corners and centre,
        rounded; 1 where raw pixels are as large as the grid's or larger)."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        w, h = self.size
        widest = 0.0
        for x, y in ((0, 0), (w, 0), (0, h), (w, h), (w / 2, h / 2)):
            p = inverse @ (x, y, 1.0)
            jac = (inverse[:2, :2] * p[2] - np.outer(p[:2], inverse[2, :2])) / p[2] ** 2  # d(raw x, y) / d(grid x, y)
            widest = max(widest, float(np.linalg.norm(jac, axis=0).max()))
        return max(1, round(widest))

    def _points(self, rows=None):
        """Raw array coordinates (row, column) of the ``samples`` x ``samples`` points of each grid pixel of ``rows``
        (a range of grid rows; all by default), float64 ``(2, rows, samples, cols, samples)``."""
        inverse = np.linalg.inv(np.array(self.matrix, float))
        n = self.samples
        rows = np.arange(self.shape[0]) if rows is None else np.asarray(rows)
        sub = (np.arange(n) + 0.5) / n
        y = (rows[:, None] + sub)[:, :, None, None] + np.zeros((1, 1, self.shape[1], n))
        x = (np.arange(self.shape[1])[:, None] + sub)[None, None] + np.zeros((rows.size, n, 1, 1))
        raw = np.tensordot(inverse, np.stack([x, y, np.ones_like(x)]), axes=1)
        return np.stack([raw[1] / raw[2] - 0.5, raw[0] / raw[2] - 0.5])

    def resample(self, image, nan=None):
        """``image`` (rows, cols, channels, NaN where saturated) on the grid: each grid pixel the mean of the raw
        image, bilinear, at its ``samples`` x ``samples`` points (its area, where raw pixels are finer than the grid's:
        the models predict a grid pixel's mean, and a point sample of a finer image is sharper than that); NaN where a
        point falls outside the raw frame and where one draws on a NaN raw pixel, and a mask of the latter. ``nan``:
        the mask of ``image``'s NaN pixels where the caller has it (``correct``'s), else found here.

        OpenCV spreads a NaN to its neighbours of weight 0 too (a point on a raw pixel, a whole-pixel shift), so the
        NaN pixels are warped as a mask of their own, and the frame's edge is ``_outside``'s.
        """
        import cv2

        image = np.ascontiguousarray(image, np.float32)
        n, (rows, cols), channels = self.samples, self.shape, image.shape[2]
        matrix = self._warp_matrix()

        def warp(planes):
            def one(part):
                return cv2.warpPerspective(np.ascontiguousarray(part), matrix, (cols * n, rows * n), flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)

            if channels in (1, 3, 4):  # OpenCV 5.1 rounds the weights of 2 channels to 1/32 px: they go one by one
                return one(planes).reshape(rows * n, cols * n, channels)
            return np.stack([one(planes[..., c]) for c in range(channels)], axis=-1)

        nan = np.isnan(image) if nan is None else nan
        saturated = bool(nan.any())
        values = warp(np.where(nan, np.float32(0.0), image) if saturated else image)
        if n > 1:
            values = values.reshape(rows, n, cols, n, channels).mean(axis=(1, 3))
        outside = _outside(self, image.shape[:2])[..., None]
        np.copyto(values, np.float32(np.nan), where=outside)
        if not saturated:
            return values, np.zeros(values.shape, bool)
        hit = warp(nan.astype(np.float32)) > 0
        if n > 1:
            hit = hit.reshape(rows, n, cols, n, channels).any(axis=(1, 3))
        clipped = hit & ~outside
        values[clipped] = np.nan
        return values, clipped

    def _warp_matrix(self):
        """The homography as OpenCV takes it: raw array coordinates (pixel centres at whole numbers) to those of the
        grid's ``samples``-times finer points."""
        n = self.samples
        fine = np.array([[n, 0.0, -0.5], [0.0, n, -0.5], [0.0, 0.0, 1.0]])
        centres = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
        return fine @ np.array(self.matrix, float) @ centres

    def resample_reference(self, image):
        """``resample`` by SciPy's ``map_coordinates`` (order 1, constant NaN outside)."""
        from scipy.ndimage import map_coordinates

        points = self._points()
        out = np.empty(self.shape + image.shape[2:], np.float32)
        clipped = np.empty(out.shape, bool)
        for c in range(image.shape[2]):
            values = map_coordinates(np.nan_to_num(image[..., c]), points, order=1, mode="constant", cval=np.nan)
            out[..., c] = values.mean(axis=(1, 3))
            hit = map_coordinates(np.isnan(image[..., c]).astype(np.float32), points, order=1, mode="constant") > 0
            clipped[..., c] = hit.any(axis=(1, 3)) & ~np.isnan(out[..., c])
        out[clipped] = np.nan
        return out, clipped


@lru_cache(maxsize=2)
def _outside(rectify, raw_shape, chunk=64):
    """Grid pixels ``(rows, cols)`` of ``rectify`` with a point (``Rectify._points``) outside the raw frame of
    ``raw_shape``: its raw array coordinates past ``[0, rows - 1] x [0, cols - 1]``. Once per capture, ``chunk`` grid
    rows at a time."""
    out = np.empty(rectify.shape, bool)
    for first in range(0, rectify.shape[0], chunk):
        r, q = rectify._points(range(first, min(first + chunk, rectify.shape[0])))
        inside = (r >= 0.0) & (r <= raw_shape[0] - 1) & (q >= 0.0) & (q <= raw_shape[1] - 1)
        out[first:first + chunk] = ~inside.all(axis=(1, 3))
    return out
