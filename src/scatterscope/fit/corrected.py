"""The corrected fit: the search, the final Gauss-Newton steps, the landscape of the misfit."""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from ..medium import bounce_weights
from .estimate import Estimate
from .jacobian import jacobian, slope_jacobian
from .models import separated_components
from .objective import Objective, data_points, relative_rms, scaled_residual
from .parameters import NAMES, G, bounded
from .uncertainty import inverse_curvature, inverse_normal, model_noise, noise_share, residual_covariance


def fit_corrected(single, multiple, forward, start, *, blur=0.0, fit_blur=True, search_blur=False, search=None,
                  progress=None, weights=None, variances=(None, None), block=1):
    """Fit the modelled separation to the measured ``(I1, IM)``.

    A trust-region search (SciPy's ``least_squares``, "trf") over ``(log sigma_t, albedo, g)`` (``c``
    optimal inside, the projector blur held at ``blur``) on the cheaper
    ``search`` model (``_search``), then on the full model Gauss-Newton steps of all five
    parameters ``(sigma_t, sigma_s, g, c, blur)`` (a model of reweighted
    paths anchored anew at each, ``_anchored_gauss_newton``), whose Jacobian
    also gives the intervals: the residual's scatter, plus, for a Monte
    Carlo model, its own noise (``model_noise``), both through the curvature
    of the misfit without the model's noise (``inverse_curvature``), the
    residual's scatter from its halves' residuals crossed (without it too).

    Parameters
    ----------
    single, multiple : ndarray
        Measured separation, camera frames (NaN where masked).
    forward : CaptureModel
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
        Compare block means of ``block`` x ``block`` px (``Objective``), for heavy-tailed noise.

    Returns
    -------
    Estimate
    """
    objective = dict(weights=weights, variances=variances, block=block)
    search = search or forward
    free_blur = search_blur or (fit_blur and getattr(forward, "search_blur", False))
    coarse = Objective(search, single, multiple, blur, **objective)
    sigma_t, sigma_s, g, blur = _search(coarse, start, free_blur, scan=search_blur and free_blur)
    if hasattr(forward, "anchor") and forward is not search:
        forward.anchor(sigma_t, g)
    if progress:
        progress(0.8, "refining at full resolution")
    fine = Objective(forward, single, multiple, blur, **objective)
    theta = np.array([sigma_t, sigma_s, g, fine.weigh_by_model(sigma_t, sigma_s, g, blur), blur])
    halves = None
    if forward is not search and hasattr(forward, "anchor") and forward.estimator == "fit":
        theta, jac, res, ending, halves, crossed = _anchored_gauss_newton(fine, theta, fit_blur)
        method = "trust-region search (SciPy least_squares, trf) on the search model, then Gauss-Newton anchored anew at each step"
    else:  # on the search's own model the search has converged: the Jacobian is wanted only for the intervals
        theta, jac, res, ending = _gauss_newton(fine, theta, fit_blur, steps=0 if forward is search else 3)
        crossed = (res, None)  # a deterministic model: its residual alone
        method = "trust-region search (SciPy least_squares, trf), then Gauss-Newton"
    jac = held_at_bound(jac, theta)
    bread = inverse_curvature(jac, None if halves is None else [held_at_bound(h, theta) for h in halves])
    cov = np.full((len(NAMES),) * 2, np.nan)
    cov[:jac.shape[1], :jac.shape[1]] = residual_covariance(jac, crossed[0], fine.shapes, bread, crossed[1])
    noise = model_noise(fine, theta, jac, bread)
    if noise is not None:
        cov[:jac.shape[1], :jac.shape[1]] += noise
    return Estimate(*(float(v) for v in theta[:4]), relative_rms(res, fine), forward.bounces, float(theta[4]), cov,
                    method=method, success=ending[0], message=ending[1], nfev=coarse.evaluations + fine.evaluations,
                    ndata=data_points(fine), nvarys=jac.shape[1], chisqr=float(res @ res),
                    noise_share=math.nan if halves is None else noise_share(*halves))


def held_at_bound(jac, theta):
    """The Jacobian for the intervals: a blur fitted to its bound at 0 is held there (its column zeroed).

    The images move with the square of a small blur, so its column is zero
    where the paths were anchored at blur 0 and tiny, not zero, where they
    were anchored a hair above it (milk-sine's first anchor at 0.0026 px):
    there that column's huge variance leaked into the others through their
    correlations and widened the albedo's interval 3.4 times, g's 1.9.
    """
    blur = NAMES.index("blur")
    if jac.shape[1] <= blur or theta[blur] > 0.0:
        return jac
    held = jac.copy()
    held[:, blur] = 0.0
    return held


def _search(coarse, start, search_blur, moves=3, scan=False):
    """Trust-region steps over ``(log sigma_t, albedo, g[, blur])``, ``c`` optimal inside: ``(sigma_t, sigma_s, g, blur)``.

    A model of reweighted paths (with ``anchor``) is re-anchored where it
    ends until it ends ``near`` its anchor (at most ``moves`` times): the
    reweighting's noise grows with the distance from the anchor. It starts
    on the paths the model holds where they are ``near`` the start. A round
    that will be followed by another (away from its anchor) stops where it
    settles (``_trust_region_search``'s ``away``): its last, short steps
    there would be taken again from the new anchor. With
    ``scan`` (a blur nothing has measured) the search starts from
    ``_blur_scan``.
    """
    x = np.array([math.log(start.sigma_t), min(max(start.albedo, 1e-3), 1.0), float(np.clip(start.g, *G.start_range)),
                  coarse.blur])
    anchored = hasattr(coarse.forward, "anchor")

    def away(v):  # from the model's paths (the naive fit's last trace is within its tolerance of the start)
        return anchored and not coarse.forward.near(math.exp(v[0]), v[2])

    def anchor(v):
        if away(v):
            coarse.forward.anchor(math.exp(v[0]), v[2])

    if scan:
        anchor(x)
        x[1], x[3] = _blur_scan(coarse, math.exp(x[0]), x[2])
    for left in reversed(range(moves if anchored else 1)):
        anchor(x)
        x = _trust_region_search(coarse, x, search_blur, away if left else None)
        if not away(x):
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
        return float(np.sum(objective.at(sigma_t, albedo * sigma_t, g, blur)[1] ** 2))

    best = None
    for blur in np.linspace(0.0, objective.forward.patterns[0].width, count + 1)[:-1]:
        found = optimize.minimize_scalar(misfit, bounds=(1e-3, 1.0), args=(blur,), method="bounded",
                                         options={"xatol": 1e-3})
        if best is None or found.fun < best[0]:
            best = (found.fun, float(found.x), float(blur))
    return best[1], best[2]


def _trust_region_search(objective, x, fit_blur, away=None):
    """``x = (log sigma_t, albedo, g, blur)`` minimising the objective's residual (``blur`` held unless ``fit_blur``).

    Its tolerances are a search's (1e-4 of the misfit): the Gauss-Newton steps on the final model refine.
    With ``away``, a predicate of ``x``, it stops at the first iteration where ``away`` holds that moved each
    parameter by at most its ``x_scale`` (0.01 in ``log sigma_t``, albedo and ``g``, 0.1 px of blur).
    """
    free = 4 if fit_blur else 3
    top = max(objective.forward.patterns[0].width, x[3] + 1e-6)
    scales = np.array([0.01, 0.01, 0.01, 0.1][:free])
    last = x[:free]

    def settled(v):  # trf's callback: each iteration's x
        nonlocal last
        moved, last = np.abs(v - last), v
        if np.all(moved <= scales) and away(np.concatenate([v, x[free:]])):
            raise StopIteration

    def theta(v):
        sigma_t = math.exp(v[0])
        return sigma_t, v[1] * sigma_t, v[2], v[3] if fit_blur else x[3]

    slopes = hasattr(objective.forward, "pattern_slopes") and objective.forward.estimator == "fit"
    kept = {}  # the last point's scale and slopes: trf asks the Jacobian where a trial is accepted, nearly every one

    def residual(v):
        sigma_t, sigma_s, g, blur = theta(v)
        if not slopes:
            return objective.at(sigma_t, sigma_s, g, blur)[1]
        made = objective.forward.pattern_slopes(sigma_t, g, blur)  # the images, with their slopes for exact()
        objective.evaluations += 1
        c, res = scaled_residual(objective.reduce(objective.forward.separate_bounces(made[0], sigma_s)),
                                 objective.data, objective.weights)
        kept.clear()
        kept[tuple(v)] = (c, made)
        return res

    def exact(v):
        """The slopes in ``v`` with ``c`` projected out (variable projection, Kaufman's form)."""
        sigma_t, sigma_s, g, blur = theta(v)
        if tuple(v) not in kept:
            residual(v)
        c, made = kept[tuple(v)]
        jac = slope_jacobian(objective, np.array([sigma_t, sigma_s, g, c, blur]), True, made)[0]
        scale = jac[:, 3]
        jac = jac - np.outer(scale, scale @ jac) / max(float(scale @ scale), 1e-300)
        cols = [sigma_t * jac[:, 0] + sigma_s * jac[:, 1], sigma_t * jac[:, 1], jac[:, 2], jac[:, 4]]
        return np.stack(cols[:free], axis=1)

    result = optimize.least_squares(residual, x[:free], jac=exact if slopes else "2-point",
                                    bounds=([-np.inf, 1e-6, G.lower, 0.0][:free], [np.inf, 1.0, G.upper, top][:free]),
                                    diff_step=1e-4, x_scale=scales, xtol=1e-4, ftol=1e-4, max_nfev=60,
                                    callback=None if away is None else settled)
    return np.concatenate([result.x, x[free:]])


def _gauss_newton(objective, theta, fit_blur, steps=3, rtol=1e-3):
    """Gauss-Newton steps from ``theta`` while they lower the misfit by ``rtol``.

    Returns the parameters, the Jacobian at the last linearisation point, the residual and ``(success, message)``.
    """
    jac, res = jacobian(objective, theta, fit_blur)
    if steps == 0:
        return theta, jac, res, (True, "the search's own model: no steps after the search")
    for taken in range(steps):
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        trial = bounded(theta + np.append(step, [0.0] * (len(NAMES) - step.size)))
        trial[3] = objective.at(trial[0], trial[1], trial[2], trial[4])[0]
        trial_res = objective.theta_residual(trial)
        if float(trial_res @ trial_res) >= (1.0 - rtol) * float(res @ res):
            if float(trial_res @ trial_res) < float(res @ res):
                theta, res = trial, trial_res
            return theta, jac, res, (True, f"the misfit fell by less than {rtol:g} after {taken} steps")
        theta = trial
        jac, res = jacobian(objective, theta, fit_blur)
    return theta, jac, res, (False, f"the misfit still fell by over {rtol:g} at the last of {steps} steps")


def _anchored_gauss_newton(objective, theta, fit_blur, steps=6, tol=(1.0, 0.1), reach=(0.2, 0.1, 0.2), short=0.1):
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
    most ``reach`` in ``(log sigma_t, albedo, g)``. Steps reaching a bound
    of ``g`` or the blur are projected (``_halves_step``).

    The search ends with a step taken from the last anchor without tracing
    again, or at the ``steps``-th anchor. Every anchor traces the same
    streams (one seed), so anchors near each other share their Monte Carlo
    noise: the steps converge on one draw of the model, quadratically, as
    Gauss-Newton does, and that draw's noise is what ``model_noise`` puts in
    the intervals. But ``J^T J`` holds the model's noise, which shortens
    every step by its share (``noise_share``). Where that share is at most
    ``short`` in every direction, a step within ``tol[0]`` standard errors
    in every parameter ends the search: it falls short by at most ``short``
    of itself, and the step after it is quadratically smaller (on the Mitsuba
    captures, after one of 0.5-0.9 standard errors, 0.001-0.05 of one).
    Where the noise is larger (1-px stripes: the steps are short and
    converge slowly), only a step within ``tol[1]`` of its standard error
    plus its noise does (a looser 0.5 stopped 1-px stripes far from their
    truth).

    Returns the parameters, the Jacobian (all the photons) at the last anchor, the residual at the parameters
    (linearly from the anchor's, as the last step was taken), ``(success, message)``, the Jacobians of the
    two halves at the last anchor (for ``inverse_curvature``) and their residuals at the parameters (for
    ``residual_covariance``, crossed).
    """
    forward, free = objective.forward, 5 if fit_blur else 4
    for count in range(1, steps + 1):
        forward.anchor(theta[0], theta[2])
        halves = forward.pattern_slopes(theta[0], theta[2], theta[4], halves=True)
        objective.evaluations += 1
        (jac_a, res_a), (jac_b, res_b) = (slope_jacobian(objective, theta, fit_blur, h) for h in halves)
        jac, res = (jac_a + jac_b) / 2, (res_a + res_b) / 2
        normal = inverse_normal(jac)
        step, noise = _halves_step(jac_a, res_a, jac_b, res_b, theta)
        spread = np.sqrt(np.diag(normal) * float(res @ res) / max(res.size - free, 1))
        full = noise_share(jac_a, jac_b) <= short
        converged = bool(np.all(np.abs(step) <= (tol[0] * spread if full else tol[1] * spread + np.abs(noise))))
        last = count == steps or converged
        albedo = theta[1] / theta[0]
        moves = np.array([step[0] / theta[0], (step[1] - albedo * step[0]) / theta[0], step[2]])
        step *= min(1.0, *(r / max(abs(m), 1e-300) for r, m in zip(reach, moves)))
        moved = bounded(theta + np.append(step, [0.0] * (len(NAMES) - free)))
        if last:
            taken = (moved - theta)[:free]
            res = res + jac @ taken  # at the estimate: the step's own linear model
            within = f"{tol[0]:g} of its standard error" if full else f"{tol[1]:g} of its standard error plus its noise"
            ending = (converged, f"every step within {within} at anchor {count}" if converged else
                      f"stopped at anchor {steps}, the steps still longer than the noise allows")
            return moved, jac, res, ending, (jac_a, jac_b), (res_a + jac_a @ taken, res_b + jac_b @ taken)
        theta = moved


def _halves_step(jac_a, res_a, jac_b, res_b, theta):
    """The Gauss-Newton step of ``_anchored_gauss_newton`` and its noise, projected on the box of the parameters.

    A step that would take ``g`` or the blur past a bound moves it to the bound and solves for the others with
    that move held (an active set): clipped afterwards, the others kept the share of a move the bound took away
    (milk-a's search left a blur of 0.05 px, which the fit wanted below 0: the next anchor's step was then 1.6
    standard errors in ``sigma_s``, 0.44 projected; milk-b and milk-sine needed a fourth anchor, now three).
    """
    free = jac_a.shape[1]
    lower = np.array([-np.inf, -np.inf, G.lower, -np.inf, 0.0])[:free]  # sigma_t, sigma_s and c: bounded() clips
    upper = np.array([np.inf, np.inf, G.upper, np.inf, np.inf])[:free]
    fixed, move = np.zeros(free, bool), np.zeros(free)
    while True:
        keep = ~fixed
        ra, rb = res_a + jac_a @ move, res_b + jac_b @ move
        normal = inverse_normal((jac_a[:, keep] + jac_b[:, keep]) / 2)
        step, noise = move.copy(), np.zeros(free)
        step[keep] = -normal @ (jac_a[:, keep].T @ rb + jac_b[:, keep].T @ ra) / 2
        noise[keep] = normal @ (jac_a[:, keep].T @ rb - jac_b[:, keep].T @ ra) / 2
        crossed = keep & ((theta[:free] + step < lower) | (theta[:free] + step > upper))
        if not crossed.any() or crossed.sum() == keep.sum():
            return step, noise
        fixed |= crossed
        move[crossed] = np.clip(theta[:free] + step, lower, upper)[crossed] - theta[:free][crossed]


def landscape(single, multiple, forward, estimate, n_g=9, n_s=21, weights=None, variances=(None, None), block=1):
    """The misfit of Eq. (10), corrected, over ``g`` and ``sigma_s`` around ``estimate`` (``sigma_t``, blur held).

    Returns ``(g, sigma_s, misfit)`` with ``misfit`` of shape ``(n_g, n_s)``, each value the weighted misfit
    at the best scale ``c``, relative to its minimum on the grid.
    """
    objective = Objective(forward, single, multiple, estimate.blur, weights, variances, block)
    g = np.clip(estimate.g + np.linspace(-0.15, 0.15, n_g), G.lower, G.upper)
    sigma_s = np.linspace(0.7, min(1.3, estimate.sigma_t / estimate.sigma_s), n_s) * estimate.sigma_s
    misfit = np.array([_misfits(objective, estimate.sigma_t, gi, sigma_s, estimate.blur) for gi in g])
    return g, sigma_s, misfit / misfit.min()


def _misfits(objective, sigma_t, g, sigma_s, blur):
    """The misfit at ``(sigma_t, g, blur)`` for each of ``sigma_s``. A linear separation separates the bounces
    once (``separated_components``), each ``sigma_s`` then only weighs them (Sec. 5.3); another, each anew."""
    if objective.forward.estimator != "fit":
        return [float(np.sum(objective.at(sigma_t, s, g, blur)[1] ** 2)) for s in sigma_s]
    parts = objective.reduce([np.moveaxis(p, 0, -1) for p in separated_components(objective.forward, sigma_t, g, blur)])
    return [float(np.sum(scaled_residual([p @ bounce_weights(s, p.shape[-1]) for p in parts], objective.data,
                                         objective.weights)[1] ** 2)) for s in sigma_s]
