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


@njit(parallel=True, cache=True)
def _lit_stripes(out, u, origin, step, half, offsets, blur, slope):
    """``_lit`` of blurred stripes of one width (``half`` steps of ``step`` px) whose edges all lie on the lattice
    ``origin + j step`` (pattern ``q`` rises at ``j = offsets[q] + 2 half m``): each edge within ``irradiance``'s
    cut (6 / z) of a ray is computed once (its ``erf``, or the slope's term) and shared by the patterns."""
    z = math.sqrt(0.5) / blur
    reach = 6.0 / z / step  # steps
    chunk = 4096
    for c in prange((u.size + chunk - 1) // chunk):
        edge = np.empty(int(2.0 * reach) + 3)
        for p in range(c * chunk, min(u.size, (c + 1) * chunk)):
            x = (u[p] - origin) / step
            lo, hi = int(math.ceil(x - reach)), int(math.floor(x + reach))
            for j in range(lo, hi + 1):
                a = u[p] - origin - j * step
                edge[j - lo] = a * math.exp(-(z * a) ** 2) if slope else 0.5 * (1.0 + math.erf(z * a))
            for q in range(offsets.size):
                total = 0.0
                for m in range(-((offsets[q] + half - lo) // (2 * half)), (hi - offsets[q]) // (2 * half) + 1):
                    rise, fall = offsets[q] + 2 * half * m, offsets[q] + 2 * half * m + half
                    if slope:  # an edge past the window adds nothing
                        total += (edge[rise - lo] if lo <= rise <= hi else 0.0) - (edge[fall - lo] if lo <= fall <= hi else 0.0)
                    else:  # a step past the window is 1 behind the ray, 0 ahead
                        total += (edge[rise - lo] if lo <= rise <= hi else (1.0 if rise < lo else 0.0)) - \
                                 (edge[fall - lo] if lo <= fall <= hi else (1.0 if fall < lo else 0.0))
                out[p, q] = -total * z / (blur * math.sqrt(math.pi)) if slope else total


@njit(parallel=True, cache=True)
def _lit_sines(out, u, origin, width, cos_shift, sin_shift, blur, slope):
    """``_lit`` of sinusoids of one width and blur: one ``cos`` and ``sin`` a ray, each shift by the angle sum."""
    damp = math.exp(-0.5 * (math.pi * blur / width) ** 2)
    for p in prange(u.size):
        x = u[p] - origin
        theta = math.pi * (x - 2.0 * width * math.floor(x / (2.0 * width))) / width
        c, s = math.cos(theta), math.sin(theta)
        for q in range(cos_shift.size):
            wave = c * cos_shift[q] + s * sin_shift[q]
            out[p, q] = -0.5 * damp * (math.pi / width) ** 2 * blur * wave if slope else 0.5 * (1.0 + damp * wave)


def _shared(patterns, most=64):
    """The kernel for a set of shifts of one blurred pattern that shares the work between them, with its arguments:
    ``_lit_sines``, or ``_lit_stripes`` where every shift is a whole number of ``width / K`` (``K <= most``);
    ``None`` otherwise (``_lit``, pattern by pattern)."""
    if len(patterns) < 2 or any(p is None for p in patterns):
        return None
    first = patterns[0]
    if any((p.kind, p.width, p.blur) != (first.kind, first.width, first.blur) for p in patterns) or first.blur == 0.0:
        return None
    w = first.width
    rel = np.mod([p.shift - first.shift for p in patterns], 2.0 * w)
    if first.kind == "sine":
        return _lit_sines, (first.shift, w, np.cos(np.pi * rel / w), np.sin(np.pi * rel / w), first.blur)
    for k in range(1, most + 1):
        steps = rel / (w / k)
        if np.all(np.abs(steps - np.rint(steps)) <= 1e-12 * k):
            return _lit_stripes, (first.shift, w / k, k, np.rint(steps).astype(np.int64) % (2 * k), first.blur)
    return None


def irradiances(u, patterns, slope=False, dtype=np.float64):
    """``(rays, N)``: what each pattern (``None``: all lit) puts on the entry rays at ``u`` (px), or with
    ``slope`` its derivative in the blur. The shifts of one blurred pattern share their work (``_shared``; 2e6
    photons under 8 stripes of 4 px blurred by 0.14 px took 0.38 s pattern by pattern)."""
    out = np.empty((u.size, len(patterns)), dtype)
    if all(p is None for p in patterns):  # full light: 0.5 ms for 2e6 photons, not 6
        out.fill(0.0 if slope else 1.0)
        return out
    shared = _shared(patterns)
    if shared is not None:
        kernel, args = shared
        kernel(out, np.asarray(u, float), *args, slope)
        return out
    table = np.array([(0.0, 1.0, 0.0, 0.0) if p is None else (float(p.code), p.width, p.shift, p.blur)
                      for p in patterns])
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
