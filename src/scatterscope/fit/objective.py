"""The misfit of the modelled separation: weights, block means, the residual with the best scale ``c``."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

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


def pooled_variance(variance, used, size=3):
    """Each point's noise variance taken from its ``size`` x ``size`` neighbours where ``used``, itself left out.

    A variance estimated from the same few images as the value it weighs
    comes out high where the value does (a render's firefly, a camera's
    bright outlier), so weights made from it favour the values that came
    out low, and the fit leans toward them (on a Mitsuba render of a forward,
    nearly white medium, albedo 0.888 for 0.9 and ``sigma_t`` 1.9 % high;
    docs/validation.md). The neighbours' variances carry the same noise
    level, where it changes slowly, and none of the point's own draw (but
    for the pixels on a block's border that the separation's 3 x 3
    smoothing lends to its neighbours, ``separate._smoothed``). A point
    with no neighbour in use keeps its own. ``variance`` and ``used``
    are 2-D grids (pixels or blocks).
    """
    variance = np.asarray(variance, float)
    used = used & np.isfinite(variance)
    ring = np.ones((size, size))
    ring[size // 2, size // 2] = 0.0
    total = ndimage.convolve(np.where(used, variance, 0.0), ring, mode="constant")
    count = ndimage.convolve(used.astype(float), ring, mode="constant")
    return np.where(count > 0, total / np.maximum(count, 1.0), variance)


def scaled_residual(models, data, weights):
    """Best common scale ``c`` of the models for the data (linear least squares) and the weighted residual."""
    num = sum(float(np.sum(w * d * m)) for m, d, w in zip(models, data, weights))
    den = sum(float(np.sum(w * m * m)) for m, w in zip(models, weights))
    c = num / den if den > 0 else 0.0
    return c, weighted_residual(models, data, weights, c)


def weighted_residual(models, data, weights, c):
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

    def pooled(self, variance):
        """``pooled_variance`` of block values ``variance`` (raveled) on the block grid."""
        return pooled_variance(variance.reshape(self.shape), self.count.reshape(self.shape) > 0).ravel()

    def mean(self, image, power=1):
        """Block means of ``image`` (``power=2``: the variance of a block mean of independent pixels)."""
        total = np.bincount(self.labels[self.used], np.nan_to_num(np.ravel(image)[self.used]),
                            minlength=self.count.size)
        return total / np.maximum(self.count, 1) ** power


class Objective:
    """The weighted misfit of the modelled separation, ``c`` always at its best.

    With ``block > 1`` model and data are compared as means over blocks of
    ``block`` x ``block`` px, weighted by ``fit_weights`` of the block means
    and their variances (``variances``, the separation's per pixel): a
    render's per-pixel noise can be heavy-tailed (zeros and fireflies where
    few samples land), and weights estimated from single pixels then favour
    the low ones; a block mean has ``1 / block`` of the relative noise. The
    variances that weigh the blocks (or pixels) are their neighbours'
    (``pooled_variance``), not their own.
    """

    def __init__(self, forward, single, multiple, blur, weights=None, variances=(None, None), block=1):
        self.forward, self.blur = forward, blur
        self.weights = weights or (fit_weights(single, variances[0]), fit_weights(multiple, variances[1]))
        self.blocks = None
        if block > 1:
            self.blocks = [_Blocks(w, int(block)) for w in self.weights]
            binned = [b.mean(d) for b, d in zip(self.blocks, (single, multiple))]
            self.spread = [None if v is None else b.pooled(b.mean(v, power=2)) for b, v in zip(self.blocks, variances)]
            self.weights = tuple(np.where(b.count > 0, fit_weights(d, v), 0.0)
                                 for b, d, v in zip(self.blocks, binned, self.spread))
            single, multiple = binned
        else:
            self.spread = [None if v is None else pooled_variance(v, w > 0) for v, w in zip(variances, self.weights)]
        self.data = (single, multiple)
        self.evaluations = 0  # of the model: the fit's nfev

    def weigh_by_model(self, sigma_t, sigma_s, g, blur):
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
        spread = [None if v is None else np.array(v, float) for v in self.spread]
        batches = self.batch_modelled(sigma_t, sigma_s, g, blur)
        # a linear separation's model is its batches' mean: one reweighting of the paths, not two
        modelled = self.modelled(sigma_t, sigma_s, g, blur) if batches is None else [b.mean(axis=0) for b in batches]
        c = scaled_residual(modelled, self.data, self.weights)[0]
        if batches is not None:  # the model's own noise: the variance of the mean of its batches
            self.evaluations += 1
            noise = [c * c * np.var(b, axis=0, ddof=1) / len(b) for b in batches]
            spread = [n if v is None else v + n for v, n in zip(spread, noise)]
        self.weights = tuple(np.where(w > 0, fit_weights(c * np.asarray(m), v), 0.0)
                             for w, m, v in zip(self.weights, modelled, spread))
        return c

    def batch_modelled(self, sigma_t, sigma_s, g, blur):
        """``modelled`` of each of a Monte Carlo model's batches, ``(B, ...)`` per part; ``None`` for a
        deterministic model or a separation that is not linear (their mean is then not ``modelled``)."""
        if not hasattr(self.forward, "batch_pattern_images") or self.forward.estimator != "fit":
            return None
        parts = [self.reduce(self.forward.separate_bounces(batch, sigma_s))
                 for batch in self.forward.batch_pattern_images(sigma_t, g, blur)]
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

    def modelled(self, sigma_t, sigma_s, g, blur):
        self.evaluations += 1
        return self.reduce(self.forward.separated(sigma_t, sigma_s, g, blur))

    def at(self, sigma_t, sigma_s, g, blur):
        return scaled_residual(self.modelled(sigma_t, sigma_s, g, blur), self.data, self.weights)

    def theta_residual(self, theta):
        sigma_t, sigma_s, g, c, blur = theta
        return weighted_residual(self.modelled(sigma_t, sigma_s, g, blur), self.data, self.weights, c)


def data_points(objective):
    """The data points with weight: pixels, or blocks."""
    return sum(int(np.count_nonzero(w)) for w in objective.weights)


def relative_rms(res, objective):
    """RMS of the weighted residual, per unit weight: a relative misfit."""
    return float(np.sqrt(res @ res / max(data_points(objective), 1)))
