"""Where the medium is and how the projector's rays enter it.

Coordinates follow ``capture-format.md``: ``x`` is the column, ``y`` the row,
pixel ``(i, j)`` covers ``[j, j+1) x [i, i+1)``. Inside the solver, positions
are relative to the region's top-left corner ``(x0, y0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Geometry"]


def _box_hits_segment(box, p, q):
    """Whether segment ``p-q`` meets the closed box ``(x0, y0, x1, y1)`` (slab test)."""
    t0, t1 = 0.0, 1.0
    for axis in (0, 1):
        lo, hi = box[axis], box[axis + 2]
        d = q[axis] - p[axis]
        if d == 0.0:
            if not lo <= p[axis] <= hi:
                return False
            continue
        a, b = sorted(((lo - p[axis]) / d, (hi - p[axis]) / d))
        t0, t1 = max(t0, a), min(t1, b)
    return t0 <= t1


@dataclass(frozen=True)
class Geometry:
    """The region of the medium and the entering beam.

    Parameters
    ----------
    region : (x0, y0, x1, y1) ints
        Half-open pixel box of the tank's interior; everything outside is an
        absorbing wall.
    entry : ((x, y), (x, y))
        Segment where the rays enter, in image pixel coordinates.
    direction_deg : float
        Travel direction of the rays, 0 = +x, 90 = +y (down the image).
    shape : (rows, cols), optional
        Shape of the camera image; default ``(y1, x1)``.
    """

    region: tuple
    entry: tuple
    direction_deg: float = 0.0
    shape: tuple | None = None

    def __post_init__(self):
        region = tuple(int(v) for v in self.region)
        if len(region) != 4 or any(v < 0 for v in region):
            raise ValueError(f"region must be four non-negative ints [x0, y0, x1, y1], got {self.region!r}")
        x0, y0, x1, y1 = region
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"region {list(region)} is empty")
        entry = tuple(tuple(float(c) for c in pt) for pt in self.entry)
        if len(entry) != 2 or any(len(pt) != 2 for pt in entry) or not np.all(np.isfinite(entry)):
            raise ValueError(f"entry must be two finite (x, y) points, got {self.entry!r}")
        if not math.isfinite(self.direction_deg):
            raise ValueError(f"direction_deg must be finite, got {self.direction_deg!r}")
        shape = (y1, x1) if self.shape is None else tuple(int(v) for v in self.shape)
        if shape[0] < y1 or shape[1] < x1:
            raise ValueError(f"region {list(region)} lies outside the image of shape {shape}")
        object.__setattr__(self, "region", region)
        object.__setattr__(self, "entry", entry)
        object.__setattr__(self, "direction_deg", float(self.direction_deg))
        object.__setattr__(self, "shape", shape)
        if not _box_hits_segment(region, *entry):
            raise ValueError(f"entry segment {[list(p) for p in entry]} does not touch the region {list(region)}")
        if self.entry_length == 0.0:
            raise ValueError("entry segment has zero length")
        if self.beam_width < 1e-9 * self.entry_length:
            raise ValueError(f"rays at {self.direction_deg} deg run along the entry segment: the beam has no width")

    @property
    def nx(self):
        return self.region[2] - self.region[0]

    @property
    def ny(self):
        return self.region[3] - self.region[1]

    @property
    def direction(self):
        """Unit travel direction ``(wx, wy)``."""
        a = math.radians(self.direction_deg)
        return math.cos(a), math.sin(a)

    @property
    def entry_length(self):
        (ax, ay), (bx, by) = self.entry
        return math.hypot(bx - ax, by - ay)

    @property
    def beam_width(self):
        """Width of the beam measured across the rays, px (``|entry x direction|``)."""
        (ax, ay), (bx, by) = self.entry
        wx, wy = self.direction
        return abs((bx - ax) * wy - (by - ay) * wx)

    def local_entry(self):
        """Entry start point relative to the region, and the unit vector along the entry."""
        (ax, ay), (bx, by) = self.entry
        n = self.entry_length
        return (ax - self.region[0], ay - self.region[1]), ((bx - ax) / n, (by - ay) / n)

    def entry_gradient(self):
        """``(du/dx, du/dy)``: how the entry coordinate ``u`` of a ray changes across the image."""
        (_, _), (tx, ty) = self.local_entry()
        wx, wy = self.direction
        det = tx * wy - ty * wx
        return wy / det, -wx / det

    def entry_coordinates(self):
        """Entry coordinate ``u`` (px) and distance along the ray ``s`` (px) of every pixel centre, (rows, cols) each.

        The ray through a point enters at ``entry[0] + u * t`` (``t`` the unit
        vector along the entry) and has travelled ``s`` from there.
        """
        (ax, ay), _ = self.entry
        (_, _), (tx, ty) = self.local_entry()
        wx, wy = self.direction
        cy, cx = np.mgrid[0:self.shape[0], 0:self.shape[1]] + 0.5
        rx, ry = cx - ax, cy - ay
        det = tx * wy - ty * wx
        return (rx * wy - ry * wx) / det, (tx * ry - ty * rx) / det

    def beam_mask(self):
        """Pixels of the camera frame whose centre lies on the beam's rays inside the region, bool (rows, cols)."""
        u, s = self.entry_coordinates()
        cy, cx = np.mgrid[0:self.shape[0], 0:self.shape[1]] + 0.5
        x0, y0, x1, y1 = self.region
        inside = (cx > x0) & (cx < x1) & (cy > y0) & (cy < y1)
        return inside & (u >= 0) & (u <= self.entry_length) & (s >= 0)

    def embed(self, image):
        """Place region-local images into the camera frame, NaN outside the region (``image`` itself when the
        region is the whole frame).

        Parameters
        ----------
        image : ndarray
            Region-local, its last two axes ``(ny, nx)``.
        """
        image = np.asarray(image)
        x0, y0, x1, y1 = self.region
        if image.shape[-2:] == self.shape:
            return image  # the region is the frame
        out = np.zeros(image.shape[:-2] + self.shape, dtype=image.dtype)
        out[..., y0:y1, x0:x1] = image
        return out
