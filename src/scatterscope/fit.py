"""Estimating the medium from separated images (paper Sec. 5, Fig. 13; Eqs. 9-10).

Two estimates are made of each channel:

- ``naive``: the paper's pipeline. ``sigma_t`` from the decay of ``I1``
  (Eq. 9), then ``g`` and ``sigma_s`` so that ``sum_k sigma_s^(k-1) I_k^(g)``
  matches ``IM`` (Eq. 10), the scale fixed by ``I1``. It takes the separated
  images for the pure components, which they are not: the multiple
  scattering of a pixel's own stripe leaks into ``Imax - Imin``.
- ``corrected`` (the main one): the forward model renders the capture
  itself, every pattern image, bounce by bounce at ``sigma_s = 1``; the
  same separation estimator is applied to the modelled images
  (``separate.separate``), and ``sigma_t``, ``g``, ``sigma_s`` and the scale
  ``c`` are fitted so that the modelled separation matches the measured one.
  ``sigma_s`` still only weights the bounces (Sec. 5.3), so the search
  renders only over ``(sigma_t, g)``.

Lengths are pixels and coefficients 1/px throughout; images are camera frames.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize

from .separate import footprint_response, separate
from .transport import render_bounces, render_patterns
from .transport.paths import trace_paths
from .transport.slab import render_slab

__all__ = ["AnalysisError", "Attenuation", "Estimate", "CaptureModel", "SlabCaptureModel", "attenuation", "fit_naive", "fit_corrected",
           "fit_weights", "estimate_blur", "entry_pixels", "landscape", "separated_components"]

Z95 = 1.959963984540054


class AnalysisError(ValueError):
    """The capture cannot be analysed as asked; the message gives the number that failed."""


@dataclass(frozen=True)
class Attenuation:
    """The fit of Eq. (9), ``s(d) = c exp(-sigma_t d)``, to ``I1`` along the rays.

    Attributes
    ----------
    sigma_t, sigma_t_ci : float, (float, float)
        Extinction coefficient (1/px) and its 95 % interval.
    c : float
        Scale of the exponential.
    residual : float
        Weighted relative misfit over the pixels used, ``sqrt(sum w (model - I1)^2 / sum w I1^2)``.
    distance, profile, count : ndarray
        The profile ``s(d)``: mean ``I1`` in 1-px bins of distance ``d`` from
        the entry (px), and the pixels in each bin.
    pixels : ndarray of shape (n, 2)
        ``(row, col)`` of every pixel used; ``weights`` their weights.
    """

    sigma_t: float
    sigma_t_ci: tuple
    c: float
    residual: float
    distance: np.ndarray
    profile: np.ndarray
    count: np.ndarray
    pixels: np.ndarray
    weights: np.ndarray


def _noise_floor(image, geometry):
    """What ``I1`` holds where no direct light falls: the larger of its robust spread and its RMS there.

    The RMS also catches quantised images, whose spread is zero when most
    values are one level.
    """
    away = ~geometry.beam_mask() & np.isfinite(image)
    values = image[away] if away.sum() >= 20 else image[np.isfinite(image)]
    if not values.size:
        return 0.0
    spread = 1.4826 * float(np.median(np.abs(values - np.median(values))))
    return max(spread, float(np.sqrt(np.mean(values**2))))


def _profile_pixels(single, geometry, margin):
    """Pixels on the beam, ``margin`` px clear of its edges and of the walls, with their distance from the entry."""
    u, d = geometry.entry_coordinates()
    rows, cols = np.indices(single.shape)
    x0, y0, x1, y1 = geometry.region
    clear = ((cols + 0.5 > x0 + margin) & (cols + 0.5 < x1 - margin)
             & (rows + 0.5 > y0 + margin) & (rows + 0.5 < y1 - margin))
    keep = geometry.beam_mask() & clear & (u >= margin) & (u <= geometry.entry_length - margin) & np.isfinite(single)
    return keep, d


def attenuation(single, geometry, *, margin=1.0, snr=3.0, quantum=0.0, strict=True, diagnostics=None):
    """Fit Eq. (9) to ``I1`` (a camera frame) robustly.

    Pixels used: on the beam, at least ``margin`` px from its edges and the
    walls, not masked, and above ``snr`` times the noise floor (the spread of
    ``I1`` off the beam, and at least ``quantum``, the camera's step: 1 for
    integer images). The fit is weighted least squares of the pixel
    values with a soft-L1 loss (outliers count linearly), weights
    ``1 / (I1 + floor)`` (shot-noise-like); the interval comes from the
    Jacobian and the residual scatter.

    Raises
    ------
    AnalysisError
        When the beam crosses too little of the medium, ``I1`` has too
        little signal, or it is too weak to fit beyond the entry (a medium
        too dense, paper Sec. 7). With ``strict=False`` these are appended
        to ``diagnostics`` instead, and only a fit that cannot be made raises.
    """
    def check(ok, message):
        if ok:
            return
        if strict or diagnostics is None:
            raise AnalysisError(message)
        diagnostics.append(message)

    keep, d = _profile_pixels(single, geometry, margin)
    span = float(d[keep].max()) if keep.any() else 0.0
    check(span >= 4.0, f"the beam crosses only {span:.1f} px of the medium clear of the walls; at least 4 px are needed")
    floor = max(_noise_floor(single, geometry), quantum, 1e-12 * float(np.nanmax(np.abs(single))))
    peak = float(np.nanmax(single[keep])) if keep.any() else 0.0
    check(peak >= 10.0 * floor, f"too little signal: I1 peaks at {peak / floor:.1f} times its noise floor; at least 10 is needed")
    bright = keep & (single > snr * floor)
    depth = float(d[bright].max() - d[bright].min()) if bright.any() else 0.0
    check(depth >= 3.0, f"I1 falls to {snr:g} times its noise floor within {depth:.1f} px of the entry: "
                        "the medium is too dense to fit sigma_t (at least 3 px of decay are needed)")
    keep = bright if np.count_nonzero(bright) >= 3 else keep
    if np.count_nonzero(keep) < 3:
        raise AnalysisError(f"only {np.count_nonzero(keep)} pixels of I1 to fit Eq. (9); at least 3 are needed")
    dist, value = d[keep], single[keep].astype(float)
    weight = 1.0 / (np.abs(value) + floor)
    positive = value > 0
    start = [max(float(value.max()), 1e-300), 0.1]
    if np.count_nonzero(positive) >= 2 and np.ptp(dist[positive]) > 0:
        slope, intercept = np.polyfit(dist[positive], np.log(value[positive]), 1, w=np.sqrt(value[positive]))
        start = [math.exp(intercept), max(-slope, 1e-6)]

    def residual(p):
        return np.sqrt(weight) * (p[0] * np.exp(-p[1] * dist) - value) / math.sqrt(max(abs(value.mean()), 1e-300))

    fit = optimize.least_squares(residual, start, loss="soft_l1",
                                 f_scale=3.0, bounds=([0, 0], [np.inf, np.inf]))
    cov = _covariance(fit.jac, fit.fun, 2)
    err = Z95 * math.sqrt(max(cov[1, 1], 0.0))
    bins = np.floor(dist).astype(int)
    count = np.bincount(bins)
    used = count > 0
    profile = np.bincount(bins, value)[used] / count[used]
    misfit = fit.x[0] * np.exp(-fit.x[1] * dist) - value
    return Attenuation(float(fit.x[1]), (float(fit.x[1] - err), float(fit.x[1] + err)), float(fit.x[0]),
                       float(np.sqrt(np.sum(weight * misfit**2) / np.sum(weight * value**2))),
                       np.nonzero(used)[0] + 0.5, profile, count[used], np.argwhere(keep), weight)


def _inverse_normal(jac):
    """``(J^T J)^-1`` (a pseudo-inverse), its columns equilibrated first.

    The scale ``c`` of an integer capture is millions of DN while the
    other columns are of order one: ``J^T J`` then spans twelve or more
    decades, and a pseudo-inverse of it as it stands cuts the directions
    that matter (it took the albedo's interval of a 16-bit capture to a
    fifth of the estimates' scatter). Scaled to unit columns it does not.
    """
    jac = np.asarray(jac)
    norms = np.linalg.norm(jac, axis=0)
    scale = np.divide(1.0, norms, out=np.zeros_like(norms), where=norms > 0)
    scaled = jac * scale
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return scale[:, None] * np.linalg.pinv(scaled.T @ scaled) * scale[None, :]


def _covariance(jac, res, n_params):
    """``s^2 (J^T J)^-1`` with ``s^2`` the residual variance per degree of freedom."""
    dof = max(res.size - n_params, 1)
    return _inverse_normal(jac) * float(res @ res) / dof


def newey_west_lag(n):
    """Newey & West's (1994) bandwidth for ``n`` correlated samples along one axis: ``floor(4 (n/100)^(2/9))``."""
    return int(4.0 * (n / 100.0) ** (2.0 / 9.0))


def spatial_covariance(jac, res, shapes):
    """The sandwich covariance ``B M B`` of a least-squares fit whose residuals are correlated in space.

    ``B = (J^T J)^-1``; ``M`` sums the scores ``J_i r_i`` of every pair of
    cells within ``L`` cells of each other on the same image, weighted by
    the product of Bartlett kernels ``(1 - |dy|/(L+1)) (1 - |dx|/(L+1))``
    (positive semi-definite; a spatial HAC estimator, Conley 1999), with
    ``L = newey_west_lag`` of the grid's side. ``jac`` and ``res`` hold the
    images one after another, each raveled on its grid of ``shapes``; images
    on one grid (``I1`` and ``IM``, separated from the same samples, their
    errors correlated at each pixel) have their scores summed cell by cell,
    so the pairs between them count as well. With
    independent residuals it is ``s^2 (J^T J)^-1`` in expectation; with
    residuals correlated over a few cells (model error has structure) it
    widens the intervals by what that correlation costs, where
    ``_covariance`` would count every cell as independent.
    """
    jac = np.asarray(jac)
    p = jac.shape[1]
    grids, start = {}, 0
    for shape in shapes:
        n = int(np.prod(shape))
        scores = (jac[start:start + n] * res[start:start + n, None]).reshape(tuple(shape) + (p,))
        grids[tuple(shape)] = grids.get(tuple(shape), 0.0) + scores
        start += n
    meat = np.zeros((p, p))
    for shape, scores in grids.items():
        lag_y, lag_x = (newey_west_lag(side) for side in shape)
        for dy in range(-lag_y, lag_y + 1):
            for dx in range(-lag_x, lag_x + 1):
                weight = (1.0 - abs(dy) / (lag_y + 1)) * (1.0 - abs(dx) / (lag_x + 1))
                a = scores[max(dy, 0):shape[0] + min(dy, 0), max(dx, 0):shape[1] + min(dx, 0)]
                b = scores[max(-dy, 0):shape[0] + min(-dy, 0), max(-dx, 0):shape[1] + min(-dx, 0)]
                meat += weight * np.einsum("yxp,yxq->pq", a, b)
    used = np.count_nonzero(np.any(jac != 0.0, axis=1))
    bread = _inverse_normal(jac)
    return bread @ meat @ bread * used / max(used - p, 1)


MODEL_ERROR = 0.02  # the forward model's relative error budget (docs/model.md measures 0.4-2.4 % for the slab)


def fit_weights(image, variance=None, relative_floor=0.02):
    """Weights of a relative least-squares fit: ``1 / ((|I| + floor)^2 + var / MODEL_ERROR^2)``, zero where masked.

    Without the noise ``variance`` of ``image`` (``Separation.single_var``)
    every pixel counts by its relative misfit; with it, a pixel whose noise
    exceeds the model's error budget counts as much as its noise allows.
    """
    finite = np.isfinite(image)
    floor = relative_floor * float(np.nanmax(np.abs(image))) if finite.any() else 1.0
    scale = (np.abs(np.nan_to_num(image)) + floor) ** 2
    if variance is not None:
        finite &= np.isfinite(variance)
        scale = scale + np.nan_to_num(variance) / MODEL_ERROR**2
    return np.where(finite, 1.0 / scale, 0.0)


PARAMS = ("sigma_t", "sigma_s", "g", "c", "blur")
G_BOUND = 0.95  # |g| of every fit: beyond it the HG lobe is narrower than the models' angular resolution


@dataclass(frozen=True)
class Estimate:
    """Medium parameters fitted to one channel (coefficients 1/px).

    ``cov`` is the covariance of ``(sigma_t, sigma_s, g, c, blur)`` (NaN
    where not estimated; ``blur`` is the projector's, px along the entry).
    ``fit_corrected`` makes it the sandwich covariance of the spatially
    correlated residuals (``spatial_covariance``) plus, for a Monte Carlo
    model, its own noise (``_model_noise``).
    """

    sigma_t: float
    sigma_s: float
    g: float
    c: float
    residual: float
    bounces: int
    blur: float = 0.0
    cov: np.ndarray = field(default_factory=lambda: np.full((5, 5), np.nan))

    @property
    def albedo(self):
        return self.sigma_s / self.sigma_t

    @property
    def sigma_a(self):
        return self.sigma_t - self.sigma_s

    def bounds(self, name):
        """The physical range of a parameter (``sigma_s`` and ``sigma_a`` within ``[0, sigma_t]``)."""
        if name == "g":
            return (-G_BOUND, G_BOUND)
        if name == "albedo":
            return (0.0, 1.0)
        return (0.0, self.sigma_t if name in ("sigma_s", "sigma_a") else math.inf)

    def at_bound(self, name, tol=1e-3):
        """Whether the estimate of ``name`` lies on (within ``tol``, relative to its range or value) a bound."""
        lo, hi = self.bounds(name)
        value = getattr(self, name)
        span = hi - lo if math.isfinite(hi) else max(abs(value), 1e-300)
        return bool(value - lo <= tol * span or hi - value <= tol * span)

    def interval(self, name):
        """95 % interval of a parameter of ``PARAMS``, ``sigma_a`` or ``albedo`` (delta method), within its ``bounds``.

        An estimate on a bound (``at_bound``) gets the one-sided part inside the range: the delta method's
        symmetric interval would cross the bound.
        """
        lo, hi = self._symmetric(name)
        bottom, top = self.bounds(name)
        return (max(lo, bottom), min(hi, top))

    def _symmetric(self, name):
        grad = np.zeros(5)
        if name in PARAMS:
            grad[PARAMS.index(name)] = 1.0
        elif name == "sigma_a":
            grad[:2] = 1.0, -1.0
        else:
            grad[:2] = -self.sigma_s / self.sigma_t**2, 1.0 / self.sigma_t
        used = grad != 0.0  # a parameter not estimated (NaN in cov) must not spoil the others
        half = Z95 * math.sqrt(max(float(grad[used] @ self.cov[np.ix_(used, used)] @ grad[used]), 0.0))
        value = getattr(self, name)
        return (value - half, value + half)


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
        self._cache = {}
        self.renders = 0

    def unit_images(self, sigma_t, g, pattern=None):
        """Bounce images ``I_k / sigma_s^k`` (K, rows, cols) under ``pattern`` (all rays lit by default)."""
        b = render_bounces(sigma_t, self.geometry, g=g, bounces=self.bounces, pattern=pattern,
                           supersample=self.supersample, n_angles=self.n_angles)
        self.renders += 1
        return self.geometry.embed(b.unit_images)

    def pattern_images(self, sigma_t, g, blur):
        """``(N, K, rows, cols)``: every pattern's unit bounce images, projected with ``blur`` (cached)."""
        key = (float(sigma_t), float(g), float(blur))
        if key not in self._cache:
            if len(self._cache) > 12:
                self._cache.clear()
            self._cache[key] = self.geometry.embed(render_patterns(
                sigma_t, self.geometry, [replace(p, blur=max(blur, 0.0)) for p in self.patterns], g=g,
                bounces=self.bounces, supersample=self.supersample, n_angles=self.n_angles))
            self.renders += 1
        return self._cache[key]

    def separated(self, sigma_t, g, sigma_s, blur=0.0):
        """The modelled ``(I1, IM)`` of the separation, per unit scale ``c``."""
        weights = float(sigma_s) ** np.arange(1, self.bounces + 1)
        images = _weighted(self.pattern_images(sigma_t, g, blur), weights)
        sep = separate((im[..., None] for im in images), self.patterns, self.geometry, estimator=self.estimator)
        return sep.single[..., 0].astype(float), sep.multiple[..., 0].astype(float)


class SlabCaptureModel(CaptureModel):
    """``CaptureModel`` for the finite-height slab (``transport.slab``), its images reweighted from kept paths.

    ``anchor(sigma_t, g)`` traces the photons once (``transport.paths``);
    every pattern image at any ``(sigma_t, g, blur)`` is then those paths
    reweighted, exactly smooth in all three, so the fit can take small
    difference steps and the optimiser sees no Monte Carlo jumps. Images
    asked before an anchor is set anchor there. ``unit_images`` without an
    anchor traces afresh each time, with the same seed (common random
    numbers), for searches too wide to reweight (the naive fit's ``g``).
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
        """Trace the photons at ``(sigma_t, g)`` (1/px); later images are reweighted from them."""
        self.paths = trace_paths(sigma_t, self.geometry, self.slab, g=g, bounces=self.bounces, photons=self.photons,
                                 seed=self.seed, tail=self.TAIL)
        self.renders += 1
        self._cache.clear()

    def near(self, sigma_t, g, tol=0.05):
        """Whether the paths are anchored within ``tol`` of ``(sigma_t, g)`` (relative in ``sigma_t``).

        At 0.05 in ``g`` the reweighted tallies keep 83-94 % of their effective photons (orders 2-6,
        milk-a; 0.05 in ``log sigma_t`` keeps 99 %): the noise grows by at most 10 %.
        """
        return (self.paths is not None and abs(math.log(sigma_t / self.paths.sigma_t)) < tol
                and abs(g - self.paths.g) < tol)

    def _lit_patterns(self, blur):
        return [replace(p, blur=max(blur, 0.0)) for p in self.patterns] + [None]

    def _images(self, sigma_t, g, blur, per_batch=False, slopes=False, halves=False):
        """Every pattern's and, last, the full illumination's unit bounce images, camera frame (``SlabPaths.unit_images``)."""
        if self.paths is None:
            self.anchor(sigma_t, g)
        return self.geometry.embed(self.paths.unit_images(sigma_t, g, self._lit_patterns(blur), per_batch, slopes,
                                                          halves))

    def unit_images(self, sigma_t, g, pattern=None):
        if pattern is not None:
            raise ValueError("the slab model renders one pattern only through pattern_images")
        if self.paths is not None:
            return self._images(sigma_t, g, 0.0)[-1]
        self.renders += 1
        b = render_slab(sigma_t, self.geometry, self.slab, g=g, bounces=self.bounces, photons=self.photons,
                        seed=self.seed, tail=self.TAIL)
        return self.geometry.embed(b.unit_images)

    def pattern_images(self, sigma_t, g, blur):
        key = (float(sigma_t), float(g), float(blur))
        if key not in self._cache:
            if len(self._cache) > 12:
                self._cache.clear()
            self._cache[key] = self._images(sigma_t, g, blur)[:-1]
        return self._cache[key]

    def pattern_slopes(self, sigma_t, g, blur, halves=False):
        """``(4, N, K, rows, cols)``: ``pattern_images`` and their derivatives in ``sigma_t``, ``g`` and ``blur``;
        ``(2, 4, N, K, rows, cols)`` with ``halves``: the same from each half of the photons, independent."""
        return self._images(sigma_t, g, blur, slopes=True, halves=halves)[..., :-1, :, :, :]

    def batch_pattern_images(self, sigma_t, g, blur):
        """``(B, N, K, rows, cols)``: the pattern images of each Monte Carlo batch (the same paths as ``pattern_images``)."""
        return self._images(sigma_t, g, blur, per_batch=True)[:, :-1]


def _weighted(images, weights):
    """``sum_k weights[k] images[:, k]`` of ``(N, K, rows, cols)`` images (moving no axis, and no BLAS:
    its threads would spin against the compiled kernels)."""
    return np.einsum("k,nk...->n...", weights, images)


def _residual_covariance(jac, res, shapes):
    """``spatial_covariance``, never below ``_covariance`` (independent residuals) in any direction.

    ``iid + E`` with ``E`` the positive part of ``spatial - iid`` bounds both
    from above: a HAC estimate from a few hundred cells can come out below
    the independent one by chance (or by residuals anticorrelated between
    neighbours), and an interval narrower than independent noise allows
    would claim more than the data hold.
    """
    iid = _covariance(jac, res, jac.shape[1])
    values, vectors = np.linalg.eigh(spatial_covariance(jac, res, shapes) - iid)
    return iid + (vectors * np.maximum(values, 0.0)) @ vectors.T


def _model_noise(objective, theta, jac):
    """Covariance of the parameters from the model's own Monte Carlo noise, or ``None`` for a deterministic model.

    A jackknife over the model's independent batches: each batch left out
    in turn gives another model, whose Gauss-Newton step from ``theta``
    (the Jacobian held) says where that model would have put the estimate;
    the spread of those steps, times ``(B - 1) / B``, is the variance. It
    keeps the noise's correlations between pixels and orders, which the
    residual's scatter misses.
    """
    model = objective.model
    if not hasattr(model, "batch_pattern_images"):
        return None
    sigma_t, sigma_s, g, c, blur = theta
    batches = model.batch_pattern_images(sigma_t, g, blur)
    total, n = batches.sum(axis=0, dtype=np.float64), len(batches)
    weights = float(sigma_s) ** np.arange(1, batches.shape[2] + 1)
    steps = []
    for b in range(n):
        images = _weighted((total - batches[b]) / (n - 1), weights)
        sep = separate((im[..., None] for im in images), model.patterns, model.geometry, estimator=model.estimator)
        res = _residual(objective.reduce((sep.single[..., 0], sep.multiple[..., 0])), objective.data, objective.weights, c)
        steps.append(np.linalg.lstsq(jac, -res, rcond=None)[0])
    steps = np.array(steps)
    spread = steps - steps.mean(axis=0)
    return (n - 1) / n * spread.T @ spread


def _scaled_residual(models, data, weights):
    """Best common scale ``c`` of the models for the data (linear least squares) and the weighted residual."""
    num = sum(float(np.sum(w * d * m)) for m, d, w in zip(models, data, weights))
    den = sum(float(np.sum(w * m * m)) for m, w in zip(models, weights))
    c = num / den if den > 0 else 0.0
    return c, _residual(models, data, weights, c)


def _residual(models, data, weights, c):
    return np.concatenate([(np.sqrt(w) * (c * m - np.nan_to_num(d))).ravel() for m, d, w in zip(models, data, weights)])


class _Blocks:
    """Means over ``size`` x ``size`` blocks of the pixels where ``weight > 0``, a block per label (partial at the edges)."""

    def __init__(self, weight, size):
        rows, cols = np.indices(weight.shape)
        self.shape = (-(-weight.shape[0] // size), -(-weight.shape[1] // size))
        labels = (rows // size) * self.shape[1] + cols // size
        self.labels = np.where(weight > 0, labels, -1).ravel()
        self.used = self.labels >= 0
        self.count = np.bincount(self.labels[self.used], minlength=self.shape[0] * self.shape[1])

    def mean(self, image, power=1):
        """Block means of ``image`` (``power=2``: the variance of a block mean of independent pixels)."""
        total = np.bincount(self.labels[self.used], np.nan_to_num(np.ravel(image)[self.used]),
                            minlength=self.count.size)
        return total / np.maximum(self.count, 1) ** power


class _Objective:
    """The weighted misfit of the modelled separation, ``c`` always at its best.

    With ``block > 1`` model and data are compared as means over blocks of
    ``block`` x ``block`` px, weighted by ``fit_weights`` of the block means
    and their variances (``variances``, the separation's per pixel): a
    render's per-pixel noise can be heavy-tailed (zeros and fireflies where
    few samples land), and weights estimated from single pixels then favour
    the low ones; a block mean has ``1 / block`` of the relative noise.
    """

    def __init__(self, model, single, multiple, blur, weights=None, variances=(None, None), block=1):
        self.model, self.blur = model, blur
        self.weights = weights or (fit_weights(single, variances[0]), fit_weights(multiple, variances[1]))
        self.blocks, self.spread = None, variances
        if block > 1:
            self.blocks = [_Blocks(w, int(block)) for w in self.weights]
            binned = [b.mean(d) for b, d in zip(self.blocks, (single, multiple))]
            self.spread = [None if v is None else b.mean(v, power=2) for b, v in zip(self.blocks, variances)]
            self.weights = tuple(np.where(b.count > 0, fit_weights(d, v), 0.0)
                                 for b, d, v in zip(self.blocks, binned, self.spread))
            single, multiple = binned
        self.data = (single, multiple)

    def weigh_by_model(self, sigma_t, g, sigma_s, blur):
        """Make the weights from the model at these parameters (its best ``c``) instead of from the data.

        Weights ``1 / (|I| + floor)^2`` made from noisy data are largest
        where the noise came out low, and the fit leans toward those values
        (a bias that grows where the relative noise does, far from the
        beam); the model's values carry no noise. A Monte Carlo model's
        own noise is added to the data's (``fit_weights``): where it
        dominates (the separated ``I1`` far along a beam under 1-px
        stripes, made of the multiple orders' noise) a block counts as
        little as it says. Returns that ``c``.
        """
        c = self.at(sigma_t, g, sigma_s, blur)[0]
        modelled = self.modelled(sigma_t, g, sigma_s, blur)
        spread = [None if v is None else np.array(v, float) for v in self.spread]
        batches = self.batch_modelled(sigma_t, g, sigma_s, blur)
        if batches is not None:  # the model's own noise: the variance of the mean of its batches
            noise = [c * c * np.var(b, axis=0, ddof=1) / len(b) for b in batches]
            spread = [n if v is None else v + n for v, n in zip(spread, noise)]
        self.weights = tuple(np.where(w > 0, fit_weights(c * np.asarray(m), v), 0.0)
                             for w, m, v in zip(self.weights, modelled, spread))
        return c

    def batch_modelled(self, sigma_t, g, sigma_s, blur):
        """``modelled`` of each of a Monte Carlo model's batches, ``(B, ...)`` per part; ``None`` for a
        deterministic model or a separation that is not linear (their mean is then not ``modelled``)."""
        if not hasattr(self.model, "batch_pattern_images") or self.model.estimator != "fit":
            return None
        weights = float(sigma_s) ** np.arange(1, self.model.bounces + 1)
        parts = []
        for batch in self.model.batch_pattern_images(sigma_t, g, blur):
            sep = separate((im[..., None] for im in _weighted(batch, weights)), self.model.patterns,
                           self.model.geometry, estimator=self.model.estimator)
            parts.append(self.reduce((sep.single[..., 0].astype(float), sep.multiple[..., 0].astype(float))))
        return [np.stack(part) for part in zip(*parts)]

    @property
    def shapes(self):
        """The grid each part of the residual is raveled on: block grids, or the images'."""
        return [b.shape for b in self.blocks] if self.blocks is not None else [d.shape for d in self.data]

    def reduce(self, images):
        """The modelled ``(I1, IM)`` (or slopes of them, a trailing axis) as the data are compared."""
        if self.blocks is None:
            return images
        return [np.stack([b.mean(im[..., j]) for j in range(im.shape[-1])], axis=-1) if im.ndim == 3 else b.mean(im)
                for b, im in zip(self.blocks, images)]

    def modelled(self, sigma_t, g, sigma_s, blur):
        return self.reduce(self.model.separated(sigma_t, g, sigma_s, blur))

    def at(self, sigma_t, g, sigma_s, blur):
        return _scaled_residual(self.modelled(sigma_t, g, sigma_s, blur), self.data, self.weights)

    def theta_residual(self, theta):
        sigma_t, sigma_s, g, c, blur = theta
        return _residual(self.modelled(sigma_t, g, sigma_s, blur), self.data, self.weights, c)


def fit_corrected(single, multiple, model, start, *, blur=0.0, fit_blur=True, search_blur=False, search=None,
                  progress=None, weights=None, variances=(None, None), block=1):
    """Fit the modelled separation to the measured ``(I1, IM)``.

    A Levenberg-Marquardt search over ``(log sigma_t, albedo, g)`` (``c``
    optimal inside, the projector blur held at ``blur``) on the cheaper
    ``search`` model (``_search``), then on the full model Gauss-Newton steps of all five
    parameters ``(sigma_t, sigma_s, g, c, blur)``, whose Jacobian also gives
    the intervals: the residual's scatter, plus, for a Monte Carlo model, its
    own noise (``_model_noise``).

    Parameters
    ----------
    single, multiple : ndarray
        Measured separation, camera frames (NaN where masked).
    model : CaptureModel
        The forward model at the final resolution.
    start : Estimate
        Where to start (the naive estimate).
    blur : float
        First guess of the projector's blur, px (``estimate_blur``).
    fit_blur : bool
        Whether the blur may change (not when it is known): in the Gauss-Newton
        steps, or in the search for a model that says ``search_blur`` (the slab).
    search_blur : bool
        Search the blur too (when ``estimate_blur`` could not tell it).
    search : CaptureModel, optional
    weights : (ndarray, ndarray), optional
        Of ``single`` and ``multiple``; ``fit_weights`` of each (with ``variances``) by default.
    variances : (ndarray or None, ndarray or None)
        The separation's noise variance of ``single`` and ``multiple`` (``Separation.single_var``).
    block : int
        Compare block means of ``block`` x ``block`` px (``_Objective``), for heavy-tailed noise.

    Returns
    -------
    Estimate
    """
    objective = dict(weights=weights, variances=variances, block=block)
    search = search or model
    free_blur = search_blur or (fit_blur and getattr(model, "search_blur", False))
    sigma_t, sigma_s, g, blur = _search(_Objective(search, single, multiple, blur, **objective), start, free_blur,
                                        scan=search_blur and free_blur)
    if hasattr(model, "anchor") and model is not search:
        model.anchor(sigma_t, g)
    if progress:
        progress(0.8, "refining at full resolution")
    fine = _Objective(model, single, multiple, blur, **objective)
    theta = np.array([sigma_t, sigma_s, g, fine.weigh_by_model(sigma_t, g, sigma_s, blur), blur])
    # on the search's own model the search has converged: the Jacobian is wanted only for the intervals
    if hasattr(model, "anchor") and getattr(model, "estimator", None) == "fit":
        theta, jac, res = _anchored_gauss_newton(fine, theta, fit_blur)
    else:
        theta, jac, res = _gauss_newton(fine, theta, fit_blur, steps=0 if model is search else 3)
    cov = np.full((5, 5), np.nan)
    cov[:jac.shape[1], :jac.shape[1]] = _residual_covariance(jac, res, fine.shapes)
    noise = _model_noise(fine, theta, jac)
    if noise is not None:
        cov[:jac.shape[1], :jac.shape[1]] += noise
    return Estimate(*(float(v) for v in theta[:4]), _relative_rms(res, fine), model.bounces, float(theta[4]), cov)


def _search(coarse, start, search_blur, moves=3, scan=False):
    """Levenberg-Marquardt over ``(log sigma_t, albedo, g[, blur])``, ``c`` optimal inside: ``(sigma_t, sigma_s, g, blur)``.

    A model of reweighted paths (with ``anchor``) is re-anchored where it
    ends until it ends ``near`` its anchor (at most ``moves`` times): the
    reweighting's noise grows with the distance from the anchor. With
    ``scan`` (a blur nothing has measured) the search starts from
    ``_blur_scan``.
    """
    x = np.array([math.log(start.sigma_t), min(max(start.albedo, 1e-3), 1.0), float(np.clip(start.g, -0.9, 0.9)),
                  coarse.blur])
    anchored = hasattr(coarse.model, "anchor")
    if scan:
        if anchored:
            coarse.model.anchor(math.exp(x[0]), x[2])
        x[1], x[3] = _blur_scan(coarse, math.exp(x[0]), x[2])
    for _ in range(moves if anchored else 1):
        if anchored and not coarse.model.near(math.exp(x[0]), x[2]):
            coarse.model.anchor(math.exp(x[0]), x[2])
        x = _levenberg_marquardt(coarse, x, search_blur)
        if not anchored or coarse.model.near(math.exp(x[0]), x[2]):
            break
    return math.exp(x[0]), math.exp(x[0]) * float(x[1]), float(x[2]), float(x[3])


def _blur_scan(objective, sigma_t, g, count=6):
    """The ``(albedo, blur)`` to start a search from, over a grid of blurs up to the stripe width.

    At zero blur the misfit's slope in the blur vanishes (blurring an edge
    moves a pixel's mean at second order), so a search started there stays
    there; and the blur trades against the albedo (both move light from
    ``I1`` to ``IM``), so each blur of the grid gets its best albedo.
    """
    def misfit(albedo, blur):
        return float(np.sum(objective.at(sigma_t, g, albedo * sigma_t, blur)[1] ** 2))

    best = None
    for blur in np.linspace(0.0, objective.model.patterns[0].width, count + 1)[:-1]:
        found = optimize.minimize_scalar(misfit, bounds=(1e-3, 1.0), args=(blur,), method="bounded",
                                         options={"xatol": 1e-3})
        if best is None or found.fun < best[0]:
            best = (found.fun, float(found.x), float(blur))
    return best[1], best[2]


def _levenberg_marquardt(objective, x, fit_blur):
    """``x = (log sigma_t, albedo, g, blur)`` minimising the objective's residual (``blur`` held unless ``fit_blur``).

    Its tolerances are a search's (1e-4 of the misfit): the Gauss-Newton steps on the final model refine.
    """
    free = 4 if fit_blur else 3
    top = max(objective.model.patterns[0].width, x[3] + 1e-6)

    def theta(v):
        sigma_t = math.exp(v[0])
        return sigma_t, v[1] * sigma_t, v[2], v[3] if fit_blur else x[3]

    def residual(v):
        sigma_t, sigma_s, g, blur = theta(v)
        return objective.at(sigma_t, g, sigma_s, blur)[1]

    def exact(v):
        """The slopes in ``v`` with ``c`` projected out (variable projection, Kaufman's form)."""
        sigma_t, sigma_s, g, blur = theta(v)
        c = objective.at(sigma_t, g, sigma_s, blur)[0]
        jac = _slope_jacobian(objective, np.array([sigma_t, sigma_s, g, c, blur]), True)[0]
        scale = jac[:, 3]
        jac = jac - np.outer(scale, scale @ jac) / max(float(scale @ scale), 1e-300)
        cols = [sigma_t * jac[:, 0] + sigma_s * jac[:, 1], sigma_t * jac[:, 1], jac[:, 2], jac[:, 4]]
        return np.stack(cols[:free], axis=1)

    slopes = hasattr(objective.model, "pattern_slopes") and objective.model.estimator == "fit"
    result = optimize.least_squares(residual, x[:free], jac=exact if slopes else "2-point",
                                    bounds=([-np.inf, 1e-6, -G_BOUND, 0.0][:free], [np.inf, 1.0, G_BOUND, top][:free]),
                                    diff_step=1e-4, x_scale=[0.01, 0.01, 0.01, 0.1][:free], xtol=1e-4, ftol=1e-4,
                                    max_nfev=60)
    return np.concatenate([result.x, x[free:]])


def _gauss_newton(objective, theta, fit_blur, steps=3, rtol=1e-3):
    """Gauss-Newton steps from ``theta`` while they lower the misfit by ``rtol``.

    Returns the parameters, the Jacobian at the last linearisation point and the residual.
    """
    jac, res = _jacobian(objective, theta, fit_blur)
    for _ in range(steps):
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        trial = _bounded(theta + np.append(step, [0.0] * (5 - step.size)))
        trial[3] = objective.at(trial[0], trial[2], trial[1], trial[4])[0]
        trial_res = objective.theta_residual(trial)
        if float(trial_res @ trial_res) >= (1.0 - rtol) * float(res @ res):
            if float(trial_res @ trial_res) < float(res @ res):
                theta, res = trial, trial_res
            break
        theta = trial
        jac, res = _jacobian(objective, theta, fit_blur)
    return theta, jac, res


def landscape(single, multiple, model, estimate, n_g=9, n_s=21, weights=None, variances=(None, None), block=1):
    """The misfit of Eq. (10), corrected, over ``g`` and ``sigma_s`` around ``estimate`` (``sigma_t``, blur held).

    Returns ``(g, sigma_s, misfit)`` with ``misfit`` of shape ``(n_g, n_s)``, each value the weighted misfit
    at the best scale ``c``, relative to its minimum on the grid.
    """
    objective = _Objective(model, single, multiple, estimate.blur, weights, variances, block)
    g = np.clip(estimate.g + np.linspace(-0.15, 0.15, n_g), -G_BOUND, G_BOUND)
    sigma_s = np.linspace(0.7, min(1.3, estimate.sigma_t / estimate.sigma_s), n_s) * estimate.sigma_s
    misfit = np.array([[float(np.sum(objective.at(estimate.sigma_t, gi, si, estimate.blur)[1] ** 2)) for si in sigma_s]
                       for gi in g])
    return g, sigma_s, misfit / misfit.min()


def separated_components(model, sigma_t, g, blur=0.0):
    """Each bounce's share of the modelled separation, per unit scale ``c`` at ``sigma_s = 1``.

    Returns ``(S, M)``, each ``(K, rows, cols)``: bounce ``k`` alone
    separated. The ``fit`` and harmonic estimators are linear in the images,
    so ``model.separated(sigma_t, g, sigma_s, blur)`` is ``sum_k sigma_s^k
    (S_k, M_k)`` (Sec. 5.3, through the separation); for ``minmax`` it is an
    approximation. ``S_k + M_k`` is bounce ``k`` under full illumination.
    """
    images = model.pattern_images(sigma_t, g, blur)
    # every estimator separates each channel alone: the bounces go through as channels of one separation
    sep = separate(iter(np.moveaxis(images, 1, -1)), model.patterns, model.geometry, estimator=model.estimator)
    return np.moveaxis(sep.single, -1, 0).astype(float), np.moveaxis(sep.multiple, -1, 0).astype(float)


def _bounded(theta):
    """Keep ``0 < sigma_s <= sigma_t``, ``|g| <= G_BOUND`` and ``blur >= 0``."""
    theta = theta.copy()
    theta[0] = max(theta[0], 1e-9)
    theta[1] = min(max(theta[1], 1e-9), theta[0])
    theta[2] = float(np.clip(theta[2], -G_BOUND, G_BOUND))
    theta[4] = max(theta[4], 0.0)
    return theta


def _relative_rms(res, objective):
    """RMS of the weighted residual, per unit weight: a relative misfit."""
    n = sum(int(np.count_nonzero(w)) for w in objective.weights)
    return float(np.sqrt(res @ res / max(n, 1)))


def _jacobian(objective, theta, fit_blur=True):
    """Residual and its Jacobian in ``(sigma_t, sigma_s, g, c[, blur])``: ``c`` analytic, the rest by differences.

    A model that gives its images' slopes (``pattern_slopes``) has them
    used instead, when the separation is linear (``_slope_jacobian``).
    The differences are forward ones, half the renders of central ones (for
    the plane at full resolution 3 sets of every pattern against 6: `make
    demo`'s corrected fit took 20 s against 30 s, its intervals within 6 %
    of the central ones'); a model's images are smooth in its parameters
    (deterministic, or common random numbers), and the Gauss-Newton steps'
    residuals are exact whatever the Jacobian's error.
    Steps are ``difference_step`` of ``sigma_t`` and the same in ``g`` (the
    model's; 1 % by default), 1 % of ``sigma_s`` and 0.05 px of blur.
    """
    if hasattr(objective.model, "pattern_slopes") and objective.model.estimator == "fit":
        return _slope_jacobian(objective, theta, fit_blur)
    base = objective.theta_residual(theta)
    relative = getattr(objective.model, "difference_step", 0.01)
    steps = (relative * theta[0], 0.01 * theta[1], relative, None, 0.05)[:5 if fit_blur else 4]
    cols = []
    for i, h in enumerate(steps):
        if h is None:  # c enters linearly
            models = objective.modelled(theta[0], theta[2], theta[1], theta[4])
            cols.append(np.concatenate([(np.sqrt(w) * m).ravel() for m, w in zip(models, objective.weights)]))
            continue
        up = theta.copy()
        up[i] += h
        cols.append((objective.theta_residual(up) - base) / h)
    return np.stack(cols, axis=1), base


def _slope_jacobian(objective, theta, fit_blur, slopes=None):
    """``_jacobian`` from the model's exact slopes in ``(sigma_t, g, blur)``, ``sigma_s`` and ``c`` by hand.

    The ``fit`` separation is linear in the images, so the separation of a
    slope is the slope of the separation: one separation of five channels
    (the value and its four slopes) gives every column. ``slopes``: the
    model's ``pattern_slopes`` at ``theta``, if already made.
    """
    sigma_t, sigma_s, g, c, blur = theta
    model = objective.model
    slopes = model.pattern_slopes(sigma_t, g, blur) if slopes is None else slopes
    k = np.arange(1, slopes.shape[2] + 1)
    w, dw = sigma_s**k, k * sigma_s ** (k - 1.0)
    # channels: the value, d/dsigma_t, d/dsigma_s, d/dg, d/dblur
    mixed = np.einsum("jnkyx,jk->nyxj", slopes[[0, 1, 0, 2, 3]], np.stack([w, w, dw, w, w]))
    sep = separate(iter(mixed), model.patterns, model.geometry, estimator=model.estimator)
    parts = objective.reduce([np.asarray(part, float) for part in (sep.single, sep.multiple)])
    base = _residual([part[..., 0] for part in parts], objective.data, objective.weights, c)

    def column(j, scale):
        return np.concatenate([(np.sqrt(wt) * scale * part[..., j]).ravel() for part, wt in zip(parts, objective.weights)])

    cols = [column(1, c), column(2, c), column(3, c), column(0, 1.0)] + ([column(4, c)] if fit_blur else [])
    return np.stack(cols, axis=1), base


def _anchored_gauss_newton(objective, theta, fit_blur, steps=6, tol=0.1, reach=(0.2, 0.1, 0.2)):
    """Gauss-Newton on a model of reweighted paths, anchored anew at every step, from ``theta``.

    A model reweighted away from its anchor is noisier the farther it is,
    and a least-squares misfit, which holds the model's noise squared,
    pulls the estimate back toward the anchor (for 1-px stripes at
    ``g = 0`` it followed the anchor half-way: anchored at ``g`` 0.4 the
    fit ended at 0.21). Here each step is taken at the anchor, with the
    gradient ``(J_A^T r_B + J_B^T r_A) / 2`` of two independent halves of
    the photons, whose noises multiply but do not square, so it has no
    pull of its own. Its noise shows in ``(J_A^T r_B - J_B^T r_A) / 2``,
    which has the same spread and no signal. Steps are scaled to move at
    most ``reach`` in ``(log sigma_t, albedo, g)``; the search ends at
    the anchor where every step is within ``tol`` of its parameter's
    standard error plus its noise, or at the ``steps``-th anchor.

    Returns the parameters (the last anchor), the Jacobian and the residual there (all the photons).
    """
    model, free = objective.model, 5 if fit_blur else 4
    for count in range(1, steps + 1):
        model.anchor(theta[0], theta[2])
        halves = model.pattern_slopes(theta[0], theta[2], theta[4], halves=True)
        (jac_a, res_a), (jac_b, res_b) = (_slope_jacobian(objective, theta, fit_blur, h) for h in halves)
        jac, res = (jac_a + jac_b) / 2, (res_a + res_b) / 2
        normal = _inverse_normal(jac)
        step = -normal @ (jac_a.T @ res_b + jac_b.T @ res_a) / 2
        noise = normal @ (jac_a.T @ res_b - jac_b.T @ res_a) / 2
        spread = np.sqrt(np.diag(normal) * float(res @ res) / max(res.size - free, 1))
        if count == steps or np.all(np.abs(step) <= tol * spread + np.abs(noise)):
            return theta, jac, res
        albedo = theta[1] / theta[0]
        moves = np.array([step[0] / theta[0], (step[1] - albedo * step[0]) / theta[0], step[2]])
        step *= min(1.0, *(r / max(abs(m), 1e-300) for r, m in zip(reach, moves)))
        theta = _bounded(theta + np.append(step, [0.0] * (5 - free)))


def entry_pixels(geometry, depth=1.5, margin=2.0):
    """Pixels within ``depth`` px of the entry along the rays, ``margin`` px clear of the beam's edges."""
    u, d = geometry.entry_coordinates()
    return geometry.beam_mask() & (d < depth) & (u > margin) & (u < geometry.entry_length - margin)


def estimate_blur(samples, patterns, geometry, pixels):
    """The projector's blur across the stripes, from the pixels next to the entry (``entry_pixels``).

    There the light is mostly direct, so each pixel's response over the
    shifts is ``m + D r_k(blur)`` with ``r_k`` the blurred pattern over its
    footprint (``separate.footprint_response``); the blur minimising the
    misfit of that per-pixel line fit is returned (px along the entry). With
    few shifts per period the response has only two levels whatever the
    blur (1-px shifts of 1- or 2-px stripes): the blur is then not
    identifiable and ``None`` is returned.

    Parameters
    ----------
    samples : ndarray of shape (N, n)
        The ``n`` pixels' values in each of the ``N`` pattern images.
    """
    samples = samples - samples.mean(axis=0)

    def misfit(blur):
        r = np.stack([footprint_response(geometry, replace(p, blur=blur))[pixels] for p in patterns])
        r = r - r.mean(axis=0)
        amplitude = (r * samples).sum(axis=0) / np.maximum((r * r).sum(axis=0), 1e-300)
        return float(np.nansum((samples - amplitude * r) ** 2))

    top = patterns[0].width
    grid = np.linspace(0.0, top, 13)
    values = np.array([misfit(b) for b in grid])
    if values.max() - values.min() <= 1e-6 * float(np.nansum(samples**2)):
        return None
    best = grid[int(np.argmin(values))]
    step = grid[1] - grid[0]
    result = optimize.minimize_scalar(misfit, bounds=(max(best - step, 0.0), min(best + step, top)), method="bounded",
                                      options={"xatol": 1e-3})
    return float(result.x) if result.fun <= values.min() else float(best)


def fit_naive(single, multiple, sigma_t, model, weights=None):
    """The paper's Eq. (10) on the separated images, at the Eq. (9) ``sigma_t``.

    ``IM`` is matched by ``a sum_{k>=2} sigma_s^(k-1) I_k^(g)`` with the
    full-illumination unit images, ``a`` fixed by ``I1 = a I_1^(g)``; ``g`` is
    found by bounded Brent search, ``sigma_s`` (``<= sigma_t``) inside it.
    """
    w1, wm = weights or (fit_weights(single), fit_weights(multiple))
    cache = {}

    def inner(g):
        if float(g) not in cache:
            cache[float(g)] = model.unit_images(sigma_t, g)
        units = cache[float(g)]
        a = float(np.sum(w1 * np.nan_to_num(single) * units[0]) / np.sum(w1 * units[0] ** 2))
        higher = units[1:]

        def misfit(s):
            m = a * np.tensordot(float(s) ** np.arange(1, len(higher) + 1), higher, axes=1)
            return float(np.sum(wm * (m - np.nan_to_num(multiple)) ** 2))

        r = optimize.minimize_scalar(misfit, bounds=(1e-6 * sigma_t, sigma_t), method="bounded",
                                     options={"xatol": 1e-6 * sigma_t})
        return float(r.fun), float(r.x), a

    best = optimize.minimize_scalar(lambda g: inner(g)[0], bounds=(-0.9, G_BOUND), method="bounded",
                                    options={"xatol": 1e-3})
    fun, sigma_s, a = inner(best.x)
    n = int(np.count_nonzero(wm))
    return Estimate(float(sigma_t), sigma_s, float(best.x), a / sigma_s, float(np.sqrt(fun / max(n, 1))), model.bounces)
