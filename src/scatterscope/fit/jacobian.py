"""Jacobians of the residual: forward differences, or the model's exact slopes through the linear separation."""

from __future__ import annotations

import numpy as np

from ..medium import bounce_weights
from ..separate import separate
from .objective import weighted_residual


def jacobian(objective, theta, fit_blur=True):
    """Residual and its Jacobian in ``(sigma_t, sigma_s, g, c[, blur])``: ``c`` analytic, the rest by differences.

    A model that gives its images' slopes (``pattern_slopes``) has them
    used instead, when the separation is linear (``slope_jacobian``).
    The differences are forward ones, half the renders of central ones
    (docs/benchmarks.md): a model's images are smooth in its parameters
    (deterministic, or common random numbers), and the Gauss-Newton steps'
    residuals are exact whatever the Jacobian's error.
    Steps are ``difference_step`` of ``sigma_t`` and the same in ``g`` (the
    model's; 1 % by default), 1 % of ``sigma_s`` and 0.05 px of blur.
    """
    if hasattr(objective.forward, "pattern_slopes") and objective.forward.estimator == "fit":
        return slope_jacobian(objective, theta, fit_blur)
    base = objective.theta_residual(theta)
    relative = getattr(objective.forward, "difference_step", 0.01)
    steps = (relative * theta[0], 0.01 * theta[1], relative, None, 0.05)[:5 if fit_blur else 4]
    cols = []
    for i, h in enumerate(steps):
        if h is None:  # c enters linearly
            models = objective.modelled(theta[0], theta[1], theta[2], theta[4])
            cols.append(np.concatenate([(np.sqrt(w) * m).ravel() for m, w in zip(models, objective.weights)]))
            continue
        up = theta.copy()
        up[i] += h
        cols.append((objective.theta_residual(up) - base) / h)
    return np.stack(cols, axis=1), base


def slope_jacobian(objective, theta, fit_blur, slopes=None):
    """``jacobian`` from the model's exact slopes in ``(sigma_t, g, blur)``, ``sigma_s`` and ``c`` by hand.

    The ``fit`` separation is linear in the images, so the separation of a
    slope is the slope of the separation: one separation of five channels
    (the value and its four slopes) gives every column. ``slopes``: the
    model's ``pattern_slopes`` at ``theta``, if already made.
    """
    sigma_t, sigma_s, g, c, blur = theta
    forward = objective.forward
    if slopes is None:
        objective.evaluations += 1
        slopes = forward.pattern_slopes(sigma_t, g, blur)
    k = np.arange(1, slopes.shape[2] + 1)
    w, dw = bounce_weights(sigma_s, k.size), k * sigma_s ** (k - 1.0)
    # channels: the value, d/dsigma_t, d/dsigma_s, d/dg, d/dblur
    mixed = np.einsum("jnkyx,jk->nyxj", slopes[[0, 1, 0, 2, 3]], np.stack([w, w, dw, w, w]))
    sep = separate(iter(mixed), forward.patterns, forward.geometry, estimator=forward.estimator)
    parts = objective.reduce([np.asarray(part, float) for part in (sep.single, sep.multiple)])
    base = weighted_residual([part[..., 0] for part in parts], objective.data, objective.weights, c)

    def column(j, scale):
        return np.concatenate([(np.sqrt(wt) * scale * part[..., j]).ravel() for part, wt in zip(parts, objective.weights)])

    cols = [column(1, c), column(2, c), column(3, c), column(0, 1.0)] + ([column(4, c)] if fit_blur else [])
    return np.stack(cols, axis=1), base
