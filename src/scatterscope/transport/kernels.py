"""The compiled kernels the Monte Carlo renderers share (CPU, Numba).

One place for what a photon does: its random stream (``uniform``), its
flight through the tank to the next collision (``fly``, with the walls
``exit_distance`` and the surface's ``fresnel``), its turn at a collision
(``turn``), and the slab's photon loop (``walk_slab``), which tallies
either images or the collisions kept for reweighting, from the same
streams. The HG kernels are in ``phase.py`` and the patterns' in
``patterns.py``, each beside the NumPy function it is tested against. A GPU
backend would sit beside this module with the same functions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..patterns import irradiance
from ..phase import hg, sample_hg

__all__ = ["GONE", "OUTSIDE", "uniform", "exit_distance", "fresnel", "turn", "fly", "walk_slab", "no_record",
           "no_images"]

GONE = -2  # walk_slab's record: the photon has left, no later collision
OUTSIDE = -1  # a collision outside every pixel: not tallied

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@njit(cache=True)
def uniform(state):
    """Next double in [0, 1) of a splitmix64 stream held in ``state[0]``."""
    state[0] += _GOLDEN
    z = state[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def exit_distance(px, py, pz, dx, dy, dz, nx, ny, h):
    """Distance along ``d`` from inside the box ``[0, nx] x [0, ny] x [0, h]`` to its boundary."""
    return max(min(_axis_exit(px, dx, float(nx)), _axis_exit(py, dy, float(ny)), _axis_exit(pz, dz, h)), 0.0)


@njit(cache=True)
def _axis_exit(p, d, n):
    if d > 0.0:
        return (n - p) / d
    if d < 0.0:
        return -p / d
    return math.inf


@njit(cache=True)
def turn(dx, dy, dz, mu, phi):
    """Direction at angle ``acos(mu)`` from ``d``, azimuth ``phi``."""
    sin_t = math.sqrt(max(0.0, 1.0 - mu * mu))
    if abs(dz) > 0.99999:
        sign = 1.0 if dz > 0.0 else -1.0
        return sin_t * math.cos(phi), sin_t * math.sin(phi), sign * mu
    a = math.sqrt(1.0 - dz * dz)
    cp, sp = math.cos(phi), math.sin(phi)
    nx = sin_t * (dx * dz * cp - dy * sp) / a + dx * mu
    ny = sin_t * (dy * dz * cp + dx * sp) / a + dy * mu
    nz = -sin_t * a * cp + dz * mu
    return nx, ny, nz


@njit(cache=True)
def fresnel(mu, index):
    """Unpolarised Fresnel reflectance leaving a medium of ``index`` into air at incidence cosine ``mu``; 1 past the critical angle."""
    sin_t = index * math.sqrt(max(0.0, 1.0 - mu * mu))
    if sin_t >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = (index * mu - cos_t) / (index * mu + cos_t)
    rp = (index * cos_t - mu) / (index * cos_t + mu)
    return 0.5 * (rs * rs + rp * rp)


@njit(cache=True)
def fly(px, py, pz, dx, dy, dz, w, nx, ny, h, sigma_t, index, state):
    """One flight to the next collision: position, ``dz``, weight (0 where the photon is gone) and the length flown.

    Index-matched (``index == 1``): a collision forced before the walls, the
    weight taking its probability. With a refractive surface a flight that
    would leave through it either collides (with that probability, the
    weight kept) or reaches the surface and is reflected, the weight taking
    the Fresnel reflectance (1 under total internal reflection), and flies on.
    """
    flown = 0.0
    while True:
        reach = exit_distance(px, py, pz, dx, dy, dz, nx, ny, h)
        hit = -math.expm1(-sigma_t * reach)
        if hit <= 0.0:
            return px, py, pz, dz, 0.0, flown
        if index == 1.0 or dz <= 0.0 or (h - pz) > dz * reach * (1.0 + 1e-12):
            w *= hit  # forced collision before the walls
            t = -math.log1p(-uniform(state) * hit) / sigma_t
            return px + t * dx, py + t * dy, pz + t * dz, dz, w, flown + t
        xi = uniform(state)
        if xi < hit:
            t = -math.log1p(-xi) / sigma_t
            return px + t * dx, py + t * dy, pz + t * dz, dz, w, flown + t
        w *= fresnel(dz, index)
        if w <= 0.0:
            return px, py, pz, dz, 0.0, flown
        px, py, pz, dz = px + reach * dx, py + reach * dy, h, -dz
        flown += reach


@njit(parallel=True, cache=True)
def walk_slab(seeds, per_batch, entry, wx, wy, w0, band, h, sigma_t, g, index, nx, ny, patterns, images, fields,
              record):
    """The slab's photons on the ``nx`` x ``ny`` px grid, batch ``b`` on the stream ``seeds[b]``.

    Tallies, each kept empty (first axis 0) when not wanted:

    - ``images[batch, pattern, order, y, x]``: the next event toward the
      camera, straight up, for every row ``(code, width, shift, blur)`` of
      ``patterns``; ``fields[batch, order - 1, azimuth, y, x]``: for the first
      pattern, the collision estimate of the fluence of order-k light by the
      azimuth it arrived from (the bin centred on the beam first);
    - ``record = (pix, contrib, dist, up, scat, u)``: every collision of
      photon ``p = b * per_batch + j``, for reweighting (``paths.py``): its
      pixel (``OUTSIDE``; ``GONE`` after the last), the same next-event
      contribution at full light, the length of the whole path from the
      entry to the surface through it, its incoming ``dz``, the cosine it
      scattered by, and the photon's entry ``u``.

    Weights are at albedo 1 (``sigma_s = sigma_t``). The draws of a photon
    are the same in both tallies, except that ``images`` skips a photon no
    pattern lights before drawing its depth.
    """
    pix, contrib, dist, up, scat, u_out = record
    recording = pix.shape[0] > 0
    bounces = pix.shape[1] if recording else images.shape[2]
    n_patterns = patterns.shape[0]
    n_fields, n_phi = fields.shape[1], fields.shape[2]
    phi0 = math.atan2(wy, wx)
    ex, ey, tx, ty, length = entry
    transmittance = (1.0 - fresnel(1.0, index)) / (index * index)  # out through the surface, straight up (n^2 law)
    for b in prange(seeds.shape[0]):
        state = np.array([seeds[b]], dtype=np.uint64)
        lit = np.empty(n_patterns)
        for j in range(per_batch):
            p = b * per_batch + j
            u = length * uniform(state)
            for q in range(n_patterns):
                lit[q] = irradiance(u, int(patterns[q, 0]), patterns[q, 1], patterns[q, 2], patterns[q, 3])
            if not recording and lit.max() == 0.0:
                continue
            if recording:
                u_out[p] = u
            w = w0
            px, py = ex + u * tx, ey + u * ty
            pz = band[0] + (band[1] - band[0]) * uniform(state)
            dx, dy, dz = wx, wy, 0.0
            path = 0.0
            for k in range(bounces):
                px, py, pz, dz, w, flown = fly(px, py, pz, dx, dy, dz, w, nx, ny, h, sigma_t, index, state)
                path += flown
                if w <= 0.0:
                    if recording:
                        pix[p, k:] = GONE
                    break
                ix, iy = int(px), int(py)
                inside = 0 <= ix < nx and 0 <= iy < ny and 0.0 <= pz <= h
                if recording or inside:
                    e = w * hg(dz, g) * math.exp(-sigma_t * (h - pz)) * transmittance
                if recording:
                    pix[p, k] = iy * nx + ix if inside else OUTSIDE
                    contrib[p, k] = e
                    dist[p, k] = path + (h - pz)
                    up[p, k] = dz
                elif inside:
                    for q in range(n_patterns):
                        images[b, q, k, iy, ix] += e * lit[q]
                    if 1 <= k <= n_fields:
                        spin = (math.atan2(dy, dx) - phi0) * n_phi / (2.0 * math.pi)
                        a = int(math.floor(spin + 0.5)) % n_phi
                        fields[b, k - 1, a, iy, ix] += w * lit[0] / sigma_t
                mu = sample_hg(g, uniform(state))
                if recording:
                    scat[p, k] = mu
                dx, dy, dz = turn(dx, dy, dz, mu, 2.0 * math.pi * uniform(state))


def no_record():
    """``walk_slab``'s ``record`` when it tallies images."""
    empty = np.empty((0, 0), np.float32)
    return np.empty((0, 0), np.int32), empty, empty, empty, empty, np.empty(0)


def no_images():
    """``walk_slab``'s ``patterns``, ``images`` and ``fields`` when it records the collisions."""
    return np.empty((0, 4)), np.empty((0, 0, 0, 0, 0)), np.empty((0, 0, 1, 0, 0))
