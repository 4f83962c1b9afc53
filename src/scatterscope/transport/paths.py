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
from dataclasses import dataclass, field

import numpy as np
from numba import get_num_threads, njit, prange

from ..limits import check_memory
from ..medium import Medium
from ..phase import henyey_greenstein
from .beam import beam_fluences, entry_rays, irradiances
from .montecarlo import _uniform
from .slab import SlabBounces, _fly, _fresnel, _hg_cos, _turn, single_scale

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


@njit(cache=True)
def _hg_score(mu, g):
    """``d log p_g(mu) / dg`` of the HG."""
    return -2.0 * g / (1.0 - g * g) + 3.0 * (mu - g) / (1.0 + g * g - 2.0 * g * mu)


@njit(parallel=True, cache=True)
def _reweight(out, starts, pix, contrib, dist, up, scat, lit, dlit, first, d_sigma, g, g0):
    """Add each collision of order ``>= first`` times its likelihood ratio at ``(sigma_t0 + d_sigma, g)`` to
    ``out[group, order, pixel, pattern, 0]``; group ``i`` holds photons ``starts[i]:starts[i + 1]``.

    With ``out.shape[4] == 4`` also the slopes, exact for the sums: ``d/dsigma_t`` in ``[..., 1]``
    (``-D`` times the value), ``d/dg`` in ``[..., 2]`` (the value times the HG scores of the path) and
    ``d/dblur`` in ``[..., 3]`` (the patterns' slopes ``dlit``).
    """
    bounces, n_patterns, slopes = pix.shape[1], out.shape[3], out.shape[4] == 4
    same_g = g == g0
    # p_g(mu) / p_g0(mu) = scale * (b0 / b)^1.5 with b = 1 + g^2 - 2 g mu
    scale = (1.0 - g * g) / (1.0 - g0 * g0)
    for i in prange(out.shape[0]):
        img = out[i]
        for p in range(starts[i], starts[i + 1]):
            ratio, score = 1.0, 0.0
            for k in range(bounces):
                cell = pix[p, k]
                if cell == _GONE:
                    break
                if k >= first and cell >= 0:
                    e = contrib[p, k] * math.exp(-d_sigma * dist[p, k]) * ratio
                    if not same_g:
                        x = (1.0 + g0 * g0 - 2.0 * g0 * up[p, k]) / (1.0 + g * g - 2.0 * g * up[p, k])
                        e *= scale * x * math.sqrt(x)
                    if slopes:
                        e_sigma, e_g = -dist[p, k] * e, e * (score + _hg_score(up[p, k], g))
                        for q in range(n_patterns):
                            img[k, cell, q, 0] += e * lit[p, q]
                            img[k, cell, q, 1] += e_sigma * lit[p, q]
                            img[k, cell, q, 2] += e_g * lit[p, q]
                            img[k, cell, q, 3] += e * dlit[p, q]
                    else:
                        for q in range(n_patterns):
                            img[k, cell, q, 0] += e * lit[p, q]
                if not same_g:
                    x = (1.0 + g0 * g0 - 2.0 * g0 * scat[p, k]) / (1.0 + g * g - 2.0 * g * scat[p, k])
                    ratio *= scale * x * math.sqrt(x)
                if slopes:
                    score += _hg_score(scat[p, k], g)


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
    _kept: dict = field(default_factory=dict, repr=False)  # the last patterns' irradiances and I_1

    @property
    def photons(self):
        return self.runs[0].per_batch * self.batches

    def _lit(self, patterns, slopes):
        """What each pattern puts on each photon, per run, and its slope in the blur (empty without
        ``slopes``); each kept for the last patterns, so a search's values and slopes at one blur share it."""
        if self._kept.get("lit", (None,))[0] != tuple(patterns):
            self._kept["lit"] = (tuple(patterns), {})
        kept = self._kept["lit"][1]
        for slope in (False, True)[:1 + bool(slopes)]:
            if slope not in kept:
                kept[slope] = [irradiances(run.u, patterns, slope, np.float32) for run in self.runs]
        none = np.empty((0, len(patterns)), np.float32)
        return [(lit, kept[True][i] if slopes else none) for i, lit in enumerate(kept[False])]

    def _single(self, sigma_t, g, patterns, slopes):
        """The closed-form ``I_1`` at ``sigma_s = 1``, ``(N, ny, nx)``, or ``(4, N, ny, nx)`` with the slopes
        in ``(sigma_t, g, blur)`` (central differences in ``sigma_t``, exact in the blur); ``g`` only scales it.

        Each is kept for the last ``(sigma_t, patterns)``; all patterns share one walk of the beam (``beam_fluences``).
        """
        key = (float(sigma_t), tuple(patterns))
        if self._kept.get("single", (None,))[0] != key:
            self._kept["single"] = (key, {})
        kept = self._kept["single"][1]
        missing = [slope for slope in (False, True)[:1 + bool(slopes)] if slope not in kept]
        if missing:
            u, _ = entry_rays(self.geometry)
            lit = irradiances(u, patterns)

            def closed(s, irradiance):
                return single_scale(Medium(s, 1.0, 0.0), self.slab) / s * beam_fluences(self.geometry, s, irradiance)

            if False in missing:
                kept[False] = closed(sigma_t, lit)
            if True in missing:
                h = 1e-4 * sigma_t
                kept[True] = ((closed(sigma_t + h, lit) - closed(sigma_t - h, lit)) / (2.0 * h),
                              closed(sigma_t, irradiances(u, patterns, slope=True)))
        value = kept[False]
        if slopes:
            value = np.stack([value, kept[True][0], np.zeros_like(value), kept[True][1]])
        value = value * float(henyey_greenstein(0.0, g) / henyey_greenstein(0.0, 0.0))
        if slopes:
            value[2] = value[0] * _hg_score(0.0, g)  # I_1 goes as p_g(pi/2)
        return value

    def unit_images(self, sigma_t, g, patterns, per_batch=False, slopes=False, halves=False):
        """Bounce images at ``sigma_s = 1`` for ``(sigma_t, g)`` (1/px), region-local: ``(N, K, ny, nx)`` for
        the ``N`` patterns (``None``: all lit); ``(B, N, K, ny, nx)``, each Monte Carlo batch's, with
        ``per_batch``; ``(4, N, K, ny, nx)`` with ``slopes``: the images and their derivatives in
        ``sigma_t``, ``g`` and every pattern's blur (px), exact for these paths (not per batch); with
        ``halves`` a leading axis of 2: the same from each half of the batches, independent of each other.

        ``I_1`` is the closed form (``slab_single``), as in ``render_slab``.
        """
        geometry, columns = self.geometry, 4 if slopes else 1
        groups = self.batches if per_batch else min(self.batches, get_num_threads())
        if halves:  # an even number of groups, the first half of them holding the first half of the batches
            groups = 2 * max(1, min(self.batches // 2, -(-groups // 2)))
        check_memory(8 * groups * self.bounces * geometry.ny * geometry.nx * len(patterns) * columns,
                     "the reweighted images")
        out = np.zeros((groups, self.bounces, geometry.ny * geometry.nx, len(patterns), columns))
        bounds = np.linspace(0, self.batches, groups + 1).astype(np.int64)
        for run, (lit, slope) in zip(self.runs, self._lit(patterns, slopes)):
            _reweight(out, bounds * run.per_batch, run.pix, run.contrib, run.dist, run.up, run.scat, lit, slope,
                      run.first, float(sigma_t) - self.sigma_t, float(g), self.g)
        # the contributions are at albedo 1 of the anchor: order k at sigma_s = sigma_t0, hence sigma_t0^-k
        out *= (self.sigma_t ** -np.arange(1.0, self.bounces + 1))[:, None, None, None]
        out = np.moveaxis(out, (4, 3), (1, 2)).reshape(groups, columns, len(patterns), self.bounces, geometry.ny,
                                                       geometry.nx)
        if per_batch:
            out = out[:, 0]
        elif halves:
            middle = groups // 2
            out = np.stack([out[:middle].sum(axis=0) / bounds[middle],
                            out[middle:].sum(axis=0) / (self.batches - bounds[middle])])
        else:
            out = out.sum(axis=0) / self.batches
        out[..., 0, :, :] = self._single(sigma_t, g, patterns, slopes and not per_batch)
        if slopes or per_batch:
            return out
        return out[:, 0] if halves else out[0]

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
    check_memory(n * (20 * bounces + 8), "the kept paths")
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
