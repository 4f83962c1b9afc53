"""Forward models of a capture: every pattern image, bounce by bounce, and their separation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..medium import Medium, bounce_weights
from ..separate import separate
from ..transport import render_bounces, render_patterns
from ..transport.paths import trace_paths
from ..transport.slab import render_slab


class CaptureModel:
    """The forward model of a capture: per-pattern bounce images at ``sigma_s = 1``, and their separation.

    Parameters
    ----------
    geometry : Geometry
    patterns : list of Pattern
        What each image lit, as the separation estimator assumes it.
    estimator : str
        The separation estimator the measured images went through.
    bounces : int
        Bounce images rendered per pattern.
    supersample, n_angles
        Solver resolution.
    """

    def __init__(self, geometry, patterns, estimator, bounces, supersample=2, n_angles=64):
        self.geometry, self.patterns, self.estimator = geometry, list(patterns), estimator
        self.bounces, self.supersample, self.n_angles = int(bounces), supersample, n_angles
        self._cache, self._separated = {}, {}  # pattern images; separated_components
        self.renders = 0

    def unit_images(self, sigma_t, g, pattern=None):
        """Bounce images ``I_k / sigma_s^k`` (K, rows, cols) under ``pattern`` (all rays lit by default)."""
        b = render_bounces(Medium(sigma_t, 1.0, g), self.geometry, bounces=self.bounces, pattern=pattern,
                           supersample=self.supersample, n_angles=self.n_angles)
        self.renders += 1
        return self.geometry.embed(b.unit_images)

    def unit_halves(self, sigma_t, g):
        """``(2, K, rows, cols)``: ``unit_images`` under full illumination from two independent halves of the model's
        noise (a misfit summed over products of the two has no noise of its own in it); the solver's twice."""
        images = self.unit_images(sigma_t, g)
        return np.stack([images, images])

    def pattern_images(self, sigma_t, g, blur):
        """``(N, K, rows, cols)``: every pattern's unit bounce images, projected with ``blur`` (cached)."""
        return _cached(self._cache, (float(sigma_t), float(g), float(blur)), lambda: self._render_patterns(sigma_t, g, blur))

    def _render_patterns(self, sigma_t, g, blur):
        self.renders += 1
        return self.geometry.embed(render_patterns(
            Medium(sigma_t, 1.0, g), self.geometry, patterns=[replace(p, blur=max(blur, 0.0)) for p in self.patterns],
            bounces=self.bounces, supersample=self.supersample, n_angles=self.n_angles))

    def separated(self, sigma_t, sigma_s, g, blur=0.0):
        """The modelled ``(I1, IM)`` of the separation, per unit scale ``c``."""
        return self.separate_bounces(self.pattern_images(sigma_t, g, blur), sigma_s)

    def separate_bounces(self, images, sigma_s):
        """``(I1, IM)`` of ``(N, K, rows, cols)`` unit bounce images, the bounces weighted by ``sigma_s^k``."""
        weights = bounce_weights(sigma_s, images.shape[1])
        sep = separate((im[..., None] for im in _weighted_sum(images, weights)), self.patterns, self.geometry,
                       estimator=self.estimator)
        return sep.single[..., 0].astype(float), sep.multiple[..., 0].astype(float)


class SlabCaptureModel(CaptureModel):
    """``CaptureModel`` for the finite-height slab (``transport.slab``), its images reweighted from kept paths.

    ``anchor(sigma_t, g)`` traces the photons once (``transport.paths``);
    every pattern image at any ``(sigma_t, g, blur)`` is then those paths
    reweighted, exactly smooth in all three, so the fit can take small
    difference steps and the optimiser sees no Monte Carlo jumps. Images
    asked before an anchor is set anchor there. ``unit_halves`` anchors
    anew wherever it is asked a step away, with the same seed (common
    random numbers), for searches too wide to reweight (the naive fit's ``g``).
    Orders beyond ``TAIL[0]`` are traced with ``TAIL[1]`` of the photons
    (``render_slab``'s ``tail``).
    """

    difference_step = 1e-3
    # the search fits the blur with the rest (its exact slope is cheap); the final steps refine it, since
    # on the search's few photons it came out 0.045-0.05 px for sharp stripes and biased the albedo by -0.014
    search_blur = True
    TAIL = (6, 0.125)

    def __init__(self, geometry, patterns, estimator, bounces, slab, photons=1_000_000, seed=0):
        super().__init__(geometry, patterns, estimator, bounces)
        self.slab, self.photons, self.seed = slab, int(photons), int(seed)
        self.paths = None

    def anchor(self, sigma_t, g):
        """Trace the photons at ``(sigma_t, g)`` (1/px); later images are reweighted from them. Where the
        paths are anchored already they are kept: the same seed would trace the same ones."""
        if self.paths is not None and (self.paths.sigma_t, self.paths.g) == (float(sigma_t), float(g)):
            return
        spent, self.paths = self.paths, None
        self._cache.clear()
        self._separated.clear()
        self.paths = trace_paths(Medium(sigma_t, 1.0, g), self.geometry, slab=self.slab, bounces=self.bounces,
                                 photons=self.photons, seed=self.seed, tail=self.TAIL, recycle=spent)
        self.renders += 1

    def near(self, sigma_t, g, tol=0.05):
        """Whether the paths are anchored within ``tol`` of ``(sigma_t, g)`` (relative in ``sigma_t``).

        At 0.05 in ``g`` the reweighted tallies keep 83-94 % of their effective photons (orders 2-6,
        milk-a; 0.05 in ``log sigma_t`` keeps 99 %): the noise grows by at most 10 %.
        """
        return (self.paths is not None and abs(math.log(sigma_t / self.paths.sigma_t)) < tol
                and abs(g - self.paths.g) < tol)

    def _images(self, sigma_t, g, blur, per_batch=False, slopes=False, halves=False):
        """Every pattern's unit bounce images, camera frame (``SlabPaths.unit_images``); with ``blur`` None, the full
        illumination's alone (each lighting adds to the reweighting's cost: 2e6 photons under 8 took 0.12-0.14 s,
        under those and the full one 0.17-0.22 s)."""
        if self.paths is None:
            self.anchor(sigma_t, g)
        lit = [None] if blur is None else [replace(p, blur=max(blur, 0.0)) for p in self.patterns]
        return self.geometry.embed(self.paths.unit_images(sigma_t, g, lit, per_batch, slopes, halves))

    def unit_images(self, sigma_t, g, pattern=None):
        if pattern is not None:
            raise ValueError("the slab model renders one pattern only through pattern_images")
        if self.paths is not None:
            return self._images(sigma_t, g, None)[0]
        self.renders += 1
        b = render_slab(Medium(sigma_t, 1.0, g), self.geometry, slab=self.slab, bounces=self.bounces,
                        photons=self.photons, seed=self.seed, tail=self.TAIL)
        return self.geometry.embed(b.unit_images)

    def unit_halves(self, sigma_t, g, reach=0.01):
        """Its batches in two halves, the model anchored anew at ``(sigma_t, g)`` (the same seed: common random
        numbers) unless its paths lie within ``reach`` of it (``near``): the reweighting's loss of effective photons
        grows as the square of the distance, 6-17 % at 0.05, so under 1 % there (the naive fit's last steps). A
        search starting near the last anchor keeps its paths."""
        if not self.near(sigma_t, g, tol=reach):
            self.anchor(sigma_t, g)
        return self._images(sigma_t, g, None, halves=True)[:, 0]

    def _render_patterns(self, sigma_t, g, blur):
        return self._images(sigma_t, g, blur)

    def pattern_slopes(self, sigma_t, g, blur, halves=False):
        """``(4, N, K, rows, cols)``: ``pattern_images`` and their derivatives in ``sigma_t``, ``g`` and ``blur``;
        ``(2, 4, N, K, rows, cols)`` with ``halves``: the same from each half of the photons, independent."""
        return self._images(sigma_t, g, blur, slopes=True, halves=halves)

    def batch_pattern_images(self, sigma_t, g, blur):
        """``(B, N, K, rows, cols)``: the pattern images of each Monte Carlo batch (the same paths as ``pattern_images``)."""
        return self._images(sigma_t, g, blur, per_batch=True)


def _weighted_sum(images, weights):
    """``sum_k weights[k] images[:, k]`` of ``(N, K, rows, cols)`` images (moving no axis, and no BLAS:
    its threads would spin against the compiled kernels)."""
    return np.einsum("k,nk...->n...", weights, images)


def separated_components(forward, sigma_t, g, blur=0.0):
    """Each bounce's share of the modelled separation, per unit scale ``c`` at ``sigma_s = 1``.

    Returns ``(S, M)``, each ``(K, rows, cols)``: bounce ``k`` alone
    separated. The ``fit`` and harmonic estimators are linear in the images,
    so ``forward.separated(sigma_t, sigma_s, g, blur)`` is ``sum_k sigma_s^k
    (S_k, M_k)`` (Sec. 5.3, through the separation); for ``minmax`` it is an
    approximation. ``S_k + M_k`` is bounce ``k`` under full illumination.
    Kept (read-only) for the model's last few points: the viewer's candidates are points of the landscape.
    """
    def make():
        images = forward.pattern_images(sigma_t, g, blur)
        # every estimator separates each channel alone: the bounces go through as channels of one separation
        sep = separate(iter(np.moveaxis(images, 1, -1)), forward.patterns, forward.geometry, estimator=forward.estimator)
        parts = np.moveaxis(sep.single, -1, 0).astype(float), np.moveaxis(sep.multiple, -1, 0).astype(float)
        for part in parts:
            part.setflags(write=False)
        return parts

    return _cached(forward._separated, (float(sigma_t), float(g), float(blur)), make)


def _cached(cache, key, make, most=12):
    """``cache[key]``, made by ``make()`` where missing; the cache emptied first when it holds over ``most``."""
    if key not in cache:
        if len(cache) > most:
            cache.clear()
        cache[key] = make()
    return cache[key]
