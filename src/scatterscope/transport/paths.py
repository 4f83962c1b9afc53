"""Slab Monte Carlo paths kept for reweighting: one trace serves every ``(sigma_t, g)`` near it.

``trace_paths`` runs the photons of ``render_slab`` once, at an anchor
``(sigma_t0, g0)``, and keeps each collision: its pixel, its next-event
contribution, the length ``D`` of the whole path from the entry to the
surface through it, the cosine ``mu_up`` of its incoming direction with
``+z`` and the cosine ``mu`` it scattered by. The bounce images at another
``(sigma_t, g)`` are the same sums with every contribution times its
likelihood ratio (importance sampling),

    exp(-(sigma_t - sigma_t0) D) * prod_{earlier collisions} p_g(mu) / p_g0(mu) * p_g(mu_up) / p_g0(mu_up),

``p`` the 3-D HG. The estimate is unbiased for any ``(sigma_t, g)``, since
the forced flights and the HG draws reach every path; it is exactly smooth
in them, because the paths never move; its noise grows with the distance
from the anchor (the ratios spread), so a fit re-anchors as it moves.
At the anchor it is ``render_slab`` with the same seed (``tests/test_paths.py``).
Memory: 21 bytes per collision (2e6 photons of 6 orders: 0.25 GB), whatever the image size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import get_num_threads, njit, prange

from ..medium import Medium
from .montecarlo import _irradiance, _uniform
from .slab import SlabBounces, _fly, _fresnel, _hg_cos, _turn, slab_single

__all__ = ["SlabPaths", "trace_paths"]

_GONE = -2  # the photon has left: no later collision
_OUTSIDE = -1  # a collision outside every pixel: not tallied


@njit(parallel=True, cache=True)
def _record(pix, contrib, dist, up, scat, u_out, seeds, per_batch, entry, wx, wy, w0, band, h, sigma_t, g, index,
            nx, ny):
    """``render_slab``'s photons (the same streams, the same order of draws), every collision recorded."""
    bounces = pix.shape[1]
    ex, ey, tx, ty, length = entry
    norm = (1.0 - g * g) / (4.0 * math.pi)
    camera = (1.0 - _fresnel(1.0, index)) / (index * index)
    for b in prange(seeds.shape[0]):
        state = np.array([seeds[b]], dtype=np.uint64)
        for j in range(per_batch):
            p = b * per_batch + j
            u = length * _uniform(state)
            u_out[p] = u
            w = w0
            px, py = ex + u * tx, ey + u * ty
            pz = band[0] + (band[1] - band[0]) * _uniform(state)
            dx, dy, dz = wx, wy, 0.0
            path = 0.0
            for k in range(bounces):
                px, py, pz, dz, w, flown = _fly(px, py, pz, dx, dy, dz, w, nx, ny, h, sigma_t, index, state)
                path += flown
                if w <= 0.0:
                    pix[p, k:] = _GONE
                    break
                ix, iy = int(px), int(py)
                inside = 0 <= ix < nx and 0 <= iy < ny and 0.0 <= pz <= h
                pix[p, k] = iy * nx + ix if inside else _OUTSIDE
                contrib[p, k] = w * norm / (1.0 + g * g - 2.0 * g * dz) ** 1.5 * math.exp(-sigma_t * (h - pz)) * camera
                dist[p, k] = path + (h - pz)
                up[p, k] = dz
                mu = _hg_cos(g, _uniform(state))
                scat[p, k] = mu
                dx, dy, dz = _turn(dx, dy, dz, mu, 2.0 * math.pi * _uniform(state))


@njit(parallel=True, cache=True)
def _reweight(out, starts, pix, contrib, dist, up, scat, lit, first, d_sigma, g, g0):
    """Add each collision of order ``>= first`` times its likelihood ratio at ``(sigma_t0 + d_sigma, g)`` to
    ``out[group, order, pixel, pattern]``; group ``i`` holds photons ``starts[i]:starts[i + 1]``."""
    bounces, n_patterns = pix.shape[1], out.shape[3]
    same_g = g == g0
    # p_g(mu) / p_g0(mu) = scale * (b0 / b)^1.5 with b = 1 + g^2 - 2 g mu
    scale = (1.0 - g * g) / (1.0 - g0 * g0)
    for i in prange(out.shape[0]):
        img = out[i]
        for p in range(starts[i], starts[i + 1]):
            ratio = 1.0
            for k in range(bounces):
                cell = pix[p, k]
                if cell == _GONE:
                    break
                if k >= first and cell >= 0:
                    e = contrib[p, k] * math.exp(-d_sigma * dist[p, k]) * ratio
                    if not same_g:
                        x = (1.0 + g0 * g0 - 2.0 * g0 * up[p, k]) / (1.0 + g * g - 2.0 * g * up[p, k])
                        e *= scale * x * math.sqrt(x)
                    for q in range(n_patterns):
                        img[k, cell, q] += e * lit[p, q]
                if not same_g:
                    x = (1.0 + g0 * g0 - 2.0 * g0 * scat[p, k]) / (1.0 + g * g - 2.0 * g * scat[p, k])
                    ratio *= scale * x * math.sqrt(x)


@njit(parallel=True, cache=True)
def _lit(out, u, table):
    """``out[photon, pattern]``: the irradiance each pattern puts on each photon's entry ray."""
    for p in prange(u.shape[0]):
        for q in range(table.shape[0]):
            out[p, q] = _irradiance(u[p], int(table[q, 0]), table[q, 1], table[q, 2], table[q, 3])


@dataclass(frozen=True, eq=False)
class _Run:
    """One run's collisions, ``(photons, orders)``; orders below ``first`` are kept only for their ratios."""

    pix: np.ndarray
    contrib: np.ndarray
    dist: np.ndarray
    up: np.ndarray
    scat: np.ndarray
    u: np.ndarray
    per_batch: int
    first: int


@dataclass(frozen=True, eq=False)
class SlabPaths:
    """The photons of one ``render_slab`` run at ``(sigma_t, g)`` (the anchor; 1/px), kept for reweighting."""

    sigma_t: float
    g: float
    geometry: object
    slab: object
    bounces: int
    batches: int
    runs: tuple

    @property
    def photons(self):
        return self.runs[0].per_batch * self.batches

    def lit(self, patterns):
        """What each of ``patterns`` (``None``: all lit) puts on each photon, per run: ``unit_images``'s ``lit``."""
        table = np.array([(0.0, 1.0, 0.0, 0.0) if p is None else (float(p.code), p.width, p.shift, p.blur)
                          for p in patterns])
        lit = [np.empty((run.u.size, len(table)), dtype=np.float32) for run in self.runs]
        for run, out in zip(self.runs, lit):
            _lit(out, run.u, table)
        return lit

    def unit_images(self, sigma_t, g, patterns, per_batch=False, lit=None, single=None):
        """Bounce images at ``sigma_s = 1`` for ``(sigma_t, g)``, region-local: ``(N, K, ny, nx)`` for the
        ``N`` patterns (``None``: all lit), or ``(B, N, K, ny, nx)``, each Monte Carlo batch's, with ``per_batch``.

        ``I_1`` is the closed form (``slab_single``), as in ``render_slab``. ``lit``
        (``self.lit(patterns)``) and ``single`` (``I_1`` at ``sigma_s = 1``, ``(N, ny, nx)``)
        may be passed to spare their computation.
        """
        lit = self.lit(patterns) if lit is None else lit
        geometry = self.geometry
        groups = self.batches if per_batch else min(self.batches, get_num_threads())
        out = np.zeros((groups, self.bounces, geometry.ny * geometry.nx, len(patterns)))
        for run, weights in zip(self.runs, lit):
            starts = np.linspace(0, self.batches, groups + 1).astype(np.int64) * run.per_batch
            _reweight(out, starts, run.pix, run.contrib, run.dist, run.up, run.scat, weights, run.first,
                      float(sigma_t) - self.sigma_t, float(g), self.g)
        # the contributions are at albedo 1 of the anchor: order k at sigma_s = sigma_t0, hence sigma_t0^-k
        out *= (self.sigma_t ** -np.arange(1.0, self.bounces + 1))[:, None, None]
        out = np.moveaxis(out, 3, 1).reshape(groups, len(patterns), self.bounces, geometry.ny, geometry.nx)
        if not per_batch:
            out = out.sum(axis=0) / self.batches
        if single is None:
            single = [slab_single(Medium(sigma_t, 1.0, g), geometry, self.slab, pattern=p) / sigma_t for p in patterns]
        out[..., 0, :, :] = single
        return out


    def full_illumination(self, sigma_t, g):
        """``SlabBounces`` under full illumination at ``(sigma_t, g)``, their noise from the batches' spread."""
        batch = self.unit_images(sigma_t, g, [None], per_batch=True)[:, 0]
        stderr = batch.std(axis=0, ddof=1) / math.sqrt(self.batches)
        stderr[0] = 0.0  # the closed form
        return SlabBounces(float(sigma_t), float(g), self.geometry, self.slab, batch.mean(axis=0), stderr, self.photons)


def _run(sigma_t, geometry, slab, g, bounces, photons, seeds, batches, first):
    """One recorded run of ``batches`` streams from ``seeds`` (``render_slab``'s ``_tally`` without the tally)."""
    per_batch = max(1, int(photons) // batches)
    (ex, ey), (tx, ty) = geometry.local_entry()
    z0, z1 = slab.band
    n = per_batch * batches
    run = _Run(np.empty((n, bounces), np.int32), np.empty((n, bounces), np.float32), np.empty((n, bounces), np.float32),
               np.empty((n, bounces), np.float32), np.empty((n, bounces), np.float32), np.empty(n), per_batch, first)
    wx, wy = geometry.direction
    _record(run.pix, run.contrib, run.dist, run.up, run.scat, run.u, seeds.generate_state(batches, dtype=np.uint64),
            per_batch, (ex, ey, tx, ty, geometry.entry_length), wx, wy, geometry.beam_width * (z1 - z0) / per_batch,
            (z0, z1), float(slab.height), float(sigma_t), float(g), float(slab.index), geometry.nx, geometry.ny)
    return run


def trace_paths(sigma_t, geometry, slab, *, g=0.0, bounces=6, photons=1_000_000, seed=0, batches=16, tail=None):
    """Trace ``render_slab``'s photons at ``(sigma_t, g)`` (1/px) and keep them: ``SlabPaths``.

    The arguments are ``render_slab``'s; with the same ones,
    ``trace_paths(...).unit_images(sigma_t, g, patterns)`` is its
    ``unit_images`` for those patterns (to float32 rounding).
    """
    if not (math.isfinite(sigma_t) and sigma_t > 0):
        raise ValueError(f"sigma_t must be > 0, got {sigma_t!r}")
    batches, bounces = int(batches), int(bounces)
    head = bounces if tail is None else max(1, min(bounces, int(tail[0])))
    runs = [_run(sigma_t, geometry, slab, g, head, photons, np.random.SeedSequence(int(seed)), batches, 1)]
    if head < bounces:
        runs.append(_run(sigma_t, geometry, slab, g, bounces, max(batches, int(photons * tail[1])),
                         np.random.SeedSequence([int(seed), 1]), batches, head))
    return SlabPaths(float(sigma_t), float(g), geometry, slab, bounces, batches, tuple(runs))
