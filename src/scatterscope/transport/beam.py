"""The unscattered beam ``L_0`` and its fluence per pixel (model.md)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..patterns import irradiance, irradiance_slope
from .raster import box_span, deposit

__all__ = ["beam_fluence", "beam_fluences", "entry_rays", "irradiances"]


@njit(cache=True)
def _rasterize(img, u, power, ex, ey, tx, ty, wx, wy, sigma_t):
    ny, nx = img.shape[:2]
    for r in range(u.shape[0]):
        px = ex + u[r] * tx
        py = ey + u[r] * ty
        t0, t1 = box_span(px, py, wx, wy, nx, ny)
        ta = max(t0, 0.0)
        if t1 > ta:
            deposit(img, px, py, wx, wy, ta, t1, power[r], sigma_t, ta)


@njit(parallel=True, cache=True)
def _lit(out, u, table, slope):
    """``out[ray, pattern]``: the irradiance each pattern puts on each entry ray (a sub-ray of the beam,
    or a photon's), or with ``slope`` its derivative in the blur."""
    for p in prange(u.shape[0]):
        for q in range(table.shape[0]):
            code, width, shift, blur = int(table[q, 0]), table[q, 1], table[q, 2], table[q, 3]
            if slope:
                out[p, q] = irradiance_slope(u[p], code, width, shift, blur)
            else:
                out[p, q] = irradiance(u[p], code, width, shift, blur)


def irradiances(u, patterns, slope=False, dtype=np.float64):
    """``(rays, N)``: what each pattern (``None``: all lit) puts on the entry rays at ``u`` (px), or with
    ``slope`` its derivative in the blur."""
    table = np.array([(0.0, 1.0, 0.0, 0.0) if p is None else (float(p.code), p.width, p.shift, p.blur)
                      for p in patterns])
    out = np.empty((u.size, len(table)), dtype)
    _lit(out, u, table, slope)
    return out


def entry_rays(geometry, rays_per_px=64):
    """The sub-rays the beam is cut into: their entry positions ``u`` (px along the entry) and the width of beam each carries (px)."""
    length = geometry.entry_length
    n = max(1, math.ceil(length * rays_per_px))
    return (np.arange(n) + 0.5) * (length / n), geometry.beam_width / n


def beam_fluence(medium, geometry, *, pattern=None, rays_per_px=64):
    """Fluence of the unscattered beam integrated over each pixel, region-local.

    Each lit ray carries irradiance 1 per pixel of width across the rays and
    decays as ``exp(-sigma_t d)``, ``d`` the distance travelled inside the
    region. The beam is cut into ``rays_per_px`` sub-rays per pixel of entry
    (``entry_rays``); along each the integral over a pixel is exact, across
    them the midpoint rule holds (error ``O(rays_per_px^-2)`` in pixels the
    beam's edges or a pixel's corners cut).

    Parameters
    ----------
    medium : Medium
        Its ``sigma_t``, 1/px, is the beam's decay.
    geometry : Geometry
    pattern : Pattern, optional
        Which entry rays are lit; all of them by default.
    rays_per_px : int

    Returns
    -------
    ndarray of shape (ny, nx), float64
        ``integral over the pixel of exp(-sigma_t d) dA`` on lit rays, px^2.
    """
    u, _ = entry_rays(geometry, rays_per_px)
    return beam_fluences(geometry, medium.sigma_t, irradiances(u, [pattern]), rays_per_px)[0]


def beam_fluences(geometry, sigma_t, irradiance, rays_per_px=64):
    """``beam_fluence`` for ``C`` lightings at once, in one walk of the rays: ``(C, ny, nx)``.

    ``irradiance`` is ``(rays, C)``: what each lighting puts on each sub-ray
    of ``entry_rays(geometry, rays_per_px)`` (any real weights: a pattern's
    slope in its blur gives the fluence's).
    """
    u, share = entry_rays(geometry, rays_per_px)
    power = np.asarray(irradiance, float) * share
    lit = np.any(power != 0.0, axis=1)
    img = np.zeros((geometry.ny, geometry.nx, power.shape[1]))
    (ex, ey), (tx, ty) = geometry.local_entry()
    wx, wy = geometry.direction
    _rasterize(img, u[lit], np.ascontiguousarray(power[lit]), ex, ey, tx, ty, wx, wy, float(sigma_t))
    return np.moveaxis(img, 2, 0)
