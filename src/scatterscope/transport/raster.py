"""Exact rasterisation of ray segments onto the pixel grid (compiled).

Shared by the beam (``L_0``) and the Monte Carlo track-length estimator. The
grid is region-local: pixel ``(i, j)`` covers ``[j, j+1) x [i, i+1)``.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["box_span", "deposit"]


@njit(cache=True)
def box_span(px, py, wx, wy, nx, ny):
    """Parameters ``(t_in, t_out)`` of the line ``p + t w`` inside ``[0, nx] x [0, ny]``.

    ``t_in > t_out`` when the line misses the box.
    """
    t0 = -math.inf
    t1 = math.inf
    for p, w, n in ((px, wx, nx), (py, wy, ny)):
        if w == 0.0:
            if p < 0.0 or p > n:
                return 1.0, 0.0
        else:
            a = (0.0 - p) / w
            b = (n - p) / w
            t0 = max(t0, min(a, b))
            t1 = min(t1, max(a, b))
    return t0, t1


@njit(cache=True)
def _first_cell(p, w, n):
    c = math.floor(p)
    if w < 0.0 and c == p:
        c -= 1
    return int(min(max(c, 0), n - 1))


@njit(cache=True)
def deposit(img, px, py, wx, wy, ta, tb, weight, sigma_t, t_ref):
    """Add ``weight[c] * integral_{ta}^{tb} exp(-sigma_t (t - t_ref)) dt`` to ``img[..., c]`` of the pixels crossed.

    The segment ``p + t w``, ``t in [ta, tb]``, is walked cell by cell
    (Amanatides & Woo); each pixel gets the exact integral over its chord.
    ``sigma_t = 0`` gives plain chord lengths. ``img`` is ``(ny, nx, C)``:
    one walk serves ``C`` weightings of the same segment (the patterns of a beam).
    """
    ny, nx = img.shape[:2]
    if tb <= ta:
        return
    x = px + wx * ta
    y = py + wy * ta
    ix = _first_cell(x, wx, nx)
    iy = _first_cell(y, wy, ny)
    sx = 1 if wx > 0.0 else -1
    sy = 1 if wy > 0.0 else -1
    tmx = (ix + (1 if wx > 0.0 else 0) - px) / wx if wx != 0.0 else math.inf
    tmy = (iy + (1 if wy > 0.0 else 0) - py) / wy if wy != 0.0 else math.inf
    dtx = 1.0 / abs(wx) if wx != 0.0 else math.inf
    dty = 1.0 / abs(wy) if wy != 0.0 else math.inf
    t = ta
    while True:
        tn = min(tmx, tmy, tb)
        if tn > t:
            if sigma_t > 0.0:
                seg = math.exp(-sigma_t * (t - t_ref)) * -math.expm1(-sigma_t * (tn - t)) / sigma_t
            else:
                seg = tn - t
            for c in range(weight.shape[0]):
                img[iy, ix, c] += weight[c] * seg
        if tn >= tb:
            return
        if tmx < tmy:
            ix += sx
            tmx += dtx
            if ix < 0 or ix >= nx:
                return
        else:
            iy += sy
            tmy += dty
            if iy < 0 or iy >= ny:
                return
        t = tn
