"""Slab Monte Carlo paths kept for reweighting: one trace serves every ``(sigma_t, g)`` near it.

``trace_paths`` runs the photons of ``render_slab`` once, at an anchor
``(sigma_t0, g0)``, and keeps each collision: its pixel, its next-event
contribution, the length ``D`` of the whole path from the entry to the
surface through it, the cosine ``mu_view`` of its incoming direction with
the one toward the camera (``+z`` overhead) and the cosine ``mu`` it
scattered by. The bounce images at another
``(sigma_t, g)`` are the same sums with every contribution times its
likelihood ratio (importance sampling),

    exp(-(sigma_t - sigma_t0) D) * prod_{earlier collisions} p_g(mu) / p_g0(mu) * p_g(mu_view) / p_g0(mu_view),

``p`` the 3-D HG. The estimate is unbiased for any ``(sigma_t, g)``, since
the forced flights and the HG draws reach every path; it is exactly smooth
in them, because the paths never move; its noise grows with the distance
from the anchor (the ratios spread), so a fit re-anchors as it moves.
At the anchor it is ``render_slab`` with the same seed (``tests/test_paths.py``).
Memory: 21 bytes per collision (2e6 photons of 6 orders: 0.25 GB), whatever the image size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import get_num_threads, njit, prange

from ..limits import check_memory
from ..phase import henyey_greenstein, hg_ratio, hg_score
from .beam import beam_fluences, entry_rays, irradiances
from .kernels import GONE, no_images, walk_slab
from .slab import SlabBounces, single_unit, view_cosine

__all__ = ["SlabPaths", "trace_paths"]

@njit(parallel=True, cache=True)
def _reweight(out, starts, pix, contrib, dist, view, scat, lit, dlit, first, d_sigma, g, g0):
    """Add each collision of order ``>= first`` times its likelihood ratio at ``(sigma_t0 + d_sigma, g)`` to
    ``out[group, order, pixel, pattern, 0]``; group ``i`` holds photons ``starts[i]:starts[i + 1]``.

    With ``out.shape[4] == 4`` also the slopes, exact for the sums: ``d/dsigma_t`` in ``[..., 1]``
    (``-D`` times the value), ``d/dg`` in ``[..., 2]`` (the value times the HG scores of the path) and
    ``d/dblur`` in ``[..., 3]`` (the patterns' slopes ``dlit``).
    """
    bounces, n_patterns, slopes = pix.shape[1], out.shape[3], out.shape[4] == 4
    same_g = g == g0
    for i in prange(out.shape[0]):
        img = out[i]
        for p in range(starts[i], starts[i + 1]):
            ratio, score = 1.0, 0.0
            for k in range(bounces):
                cell = pix[p, k]
                if cell == GONE:
                    break
                if k >= first and cell >= 0:
                    e = contrib[p, k] * math.exp(-d_sigma * dist[p, k]) * ratio
                    if not same_g:
                        e *= hg_ratio(view[p, k], g, g0)
                    if slopes:
                        e_sigma, e_g = -dist[p, k] * e, e * (score + hg_score(view[p, k], g))
                        for q in range(n_patterns):
                            img[k, cell, q, 0] += e * lit[p, q]
                            img[k, cell, q, 1] += e_sigma * lit[p, q]
                            img[k, cell, q, 2] += e_g * lit[p, q]
                            img[k, cell, q, 3] += e * dlit[p, q]
                    else:
                        for q in range(n_patterns):
                            img[k, cell, q, 0] += e * lit[p, q]
                if not same_g:
                    ratio *= hg_ratio(scat[p, k], g, g0)
                if slopes:
                    score += hg_score(scat[p, k], g)


@dataclass(frozen=True, eq=False)
class _Run:
    """One run's collisions, ``(photons, orders)``; orders below ``first`` are kept only for their ratios."""

    pix: np.ndarray
    contrib: np.ndarray
    dist: np.ndarray
    view: np.ndarray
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
    _kept: dict = field(default_factory=dict, repr=False)  # the last patterns' irradiances, I_1, scratch

    @property
    def photons(self):
        return self.runs[0].per_batch * self.batches

    def _lit(self, patterns, slopes):
        """What each pattern puts on each photon, per run, and its slope in the blur (empty without
        ``slopes``); each kept for the last two sets of patterns (the full illumination's beside the patterns'), so a
        search's values and slopes at one blur share it."""
        lit = self._kept.setdefault("lit", {})
        if tuple(patterns) not in lit and len(lit) > 1:
            lit.clear()
        kept = lit.setdefault(tuple(patterns), {})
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
                return single_unit(s, 0.0, self.geometry, self.slab, beam_fluences(self.geometry, s, irradiance))

            if False in missing:
                kept[False] = closed(sigma_t, lit)
            if True in missing:
                h = 1e-4 * sigma_t
                kept[True] = ((closed(sigma_t + h, lit) - closed(sigma_t - h, lit)) / (2.0 * h),
                              closed(sigma_t, irradiances(u, patterns, slope=True)))
        value = kept[False]
        if slopes:
            value = np.stack([value, kept[True][0], np.zeros_like(value), kept[True][1]])
        cos = view_cosine(self.slab, self.geometry)
        value = value * (henyey_greenstein(cos, g) / henyey_greenstein(cos, 0.0))
        if slopes:
            value[2] = value[0] * hg_score.py_func(cos, g)  # I_1 goes as p_g at the beam's angle to the line of sight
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
        out = self._scratch((groups, self.bounces, geometry.ny * geometry.nx, len(patterns), columns))
        bounds = np.linspace(0, self.batches, groups + 1).astype(np.int64)
        for run, (lit, slope) in zip(self.runs, self._lit(patterns, slopes)):
            _reweight(out, bounds * run.per_batch, run.pix, run.contrib, run.dist, run.view, run.scat, lit, slope,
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
        if np.shares_memory(out, self._kept["scratch"]):  # one pattern of one column reshapes to a view of it
            out = out.copy()
        out[..., 0, :, :] = self._single(sigma_t, g, patterns, slopes and not per_batch)
        if slopes or per_batch:
            return out
        return out[:, 0] if halves else out[0]

    def _scratch(self, shape):
        """Zeros of ``shape``, in memory kept for the next call (and the next paths, ``recycle``): the first touch
        of fresh pages, by the kernel's threads, took 0.027 s of a 0.065 s reweighting of 2e5 photons under 8
        patterns with their slopes, the search's every step."""
        size = math.prod(shape)
        kept = self._kept.get("scratch")
        if kept is None or kept.size < size:
            kept = self._kept["scratch"] = np.empty(size)
        out = kept[:size].reshape(shape)
        out.fill(0.0)
        return out

    def full_illumination(self, sigma_t, g):
        """``SlabBounces`` under full illumination at ``(sigma_t, g)``, their noise from the batches' spread."""
        batch = self.unit_images(sigma_t, g, [None], per_batch=True)[:, 0]
        stderr = batch.std(axis=0, ddof=1) / math.sqrt(self.batches)
        stderr[0] = 0.0  # the closed form
        return SlabBounces(float(sigma_t), float(g), self.geometry, self.slab, batch.mean(axis=0), stderr, self.photons)


def _run(sigma_t, geometry, slab, g, bounces, photons, seeds, batches, first, spare=None):
    """One recorded run of ``batches`` streams from ``seeds`` (``render_slab``'s ``_tally``, recording), into the
    arrays of the ``spare`` run where their shapes match (the walk writes every entry that is read)."""
    per_batch = max(1, int(photons) // batches)
    (ex, ey), (tx, ty) = geometry.local_entry()
    z0, z1 = slab.band
    n = per_batch * batches
    if spare is not None and spare.pix.shape == (n, bounces):
        run = replace(spare, per_batch=per_batch, first=first)
    else:
        check_memory(n * (20 * bounces + 8), "the kept paths")
        run = _Run(np.empty((n, bounces), np.int32), *(np.empty((n, bounces), np.float32) for _ in range(4)),
                   np.empty(n), per_batch, first)
    wx, wy = geometry.direction
    walk_slab(seeds.generate_state(batches, dtype=np.uint64), per_batch, (ex, ey, tx, ty, geometry.entry_length), wx, wy,
              geometry.beam_width * (z1 - z0) / per_batch, (z0, z1), float(slab.height), float(sigma_t), float(g),
              float(slab.index), slab.seen_from, geometry.nx, geometry.ny, *no_images(),
              (run.pix, run.contrib, run.dist, run.view, run.scat, run.u))
    return run


def trace_paths(medium, geometry, *, slab, bounces=6, photons=1_000_000, seed=0, batches=16, tail=None,
                recycle=None):
    """Trace ``render_slab``'s photons in ``medium`` (its ``sigma_t``, 1/px, and ``g``) and keep them: ``SlabPaths``.

    The arguments are ``render_slab``'s; with the same ones,
    ``trace_paths(...).unit_images(sigma_t, g, patterns)`` is its
    ``unit_images`` for those patterns (to float32 rounding). ``recycle``:
    ``SlabPaths`` that the caller gives up, whose arrays this trace
    overwrites where their shapes match (fresh pages cost the kernel's
    clearing, 0.1-0.15 s of a trace of 2e6 photons, and the old paths'
    memory beside the new), and whose reweightings' memory it keeps.
    """
    sigma_t, g = medium.sigma_t, medium.g
    batches, bounces = int(batches), int(bounces)
    head = bounces if tail is None else max(1, min(bounces, int(tail[0])))
    spares = (*recycle.runs, None, None) if recycle is not None else (None, None)
    runs = [_run(sigma_t, geometry, slab, g, head, photons, np.random.SeedSequence(int(seed)), batches, 1, spares[0])]
    if head < bounces:
        runs.append(_run(sigma_t, geometry, slab, g, bounces, max(batches, int(photons * tail[1])),
                         np.random.SeedSequence([int(seed), 1]), batches, head, spares[1]))
    kept = {} if recycle is None or "scratch" not in recycle._kept else {"scratch": recycle._kept["scratch"]}
    return SlabPaths(float(sigma_t), float(g), geometry, slab, bounces, batches, tuple(runs), kept)
