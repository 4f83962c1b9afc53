"""The covariance of an estimate: the residuals' (spatial, HAC), the model's own noise."""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg

from .objective import weighted_residual


def inverse_normal(jac):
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


def _against_normal(jac_a, jac_b):
    """The halves' cross product ``(J_A^T J_B + J_B^T J_A) / 2`` against ``J^T J`` of their mean ``J``, in unit
    columns (those of zeros left out): ``(values, vectors, used, norms)`` of the generalized eigenproblem, the
    vectors ``J^T J``-orthonormal. Raises ``LinAlgError`` where ``J^T J`` is singular."""
    mean = (jac_a + jac_b) / 2
    norms = np.linalg.norm(mean, axis=0)
    used = norms > 0
    a, b, m = (j[:, used] / norms[used] for j in (jac_a, jac_b, mean))
    values, vectors = linalg.eigh((a.T @ b + b.T @ a) / 2, m.T @ m)
    return values, vectors, used, norms


def noise_share(jac_a, jac_b):
    """The largest share of ``J^T J`` that is the model's noise, over every direction, for the Jacobians of two
    independent halves of a Monte Carlo model and their mean ``J``.

    ``J^T J`` holds the noise (its expectation is the noise-free one plus
    a quarter of each half's noise covariance); the halves' cross product
    ``(J_A^T J_B + J_B^T J_A) / 2`` does not (their noises are
    independent). The share is one less the least eigenvalue of the cross
    product relative to ``J^T J`` (columns of zeros left out): a
    Gauss-Newton step through ``J^T J`` falls short of its minimum by at
    most that share. 1 where ``J^T J`` is singular.
    """
    try:
        values = _against_normal(jac_a, jac_b)[0]
    except linalg.LinAlgError:
        return 1.0
    return float(1.0 - values.min())


CURVATURE_FLOOR = 1.0 / 16.0  # of J^T J's, in any direction: the bread at most 16 times (J^T J)^-1 there


def inverse_curvature(jac, halves=None):
    """The bread of the intervals: ``(J^T J)^-1`` (``inverse_normal``), or, given the Jacobians ``halves = (J_A,
    J_B)`` of two independent halves of a Monte Carlo model, the inverse of their cross product.

    ``J^T J`` of a Monte Carlo model holds its noise, which adds curvature
    the misfit does not have (``noise_share``): its inverse understates
    the spread in the directions where that noise is a large share. Where
    it is small (milk-a: 0.02) the two agree; where single scattering is
    weak and ``sigma_t``, ``sigma_s`` and ``g`` trade along one valley it is
    not (0.51 on a Mitsuba render at ``g`` 0.8, albedo 0.95: the model's
    seeds spread ``sigma_t`` by 0.0245 /mm where a jackknife through
    ``J^T J`` claimed 0.006, through the cross product 0.012;
    docs/validation.md). The cross product's curvature is taken at least
    ``CURVATURE_FLOOR`` of ``J^T J``'s in every direction: where the noise
    is as large as the curvature the halves cannot tell how flat it is. (It
    is never above ``J^T J``'s: their difference is ``(J_A - J_B)^T (J_A -
    J_B) / 4``.)
    """
    if halves is None:
        return inverse_normal(jac)
    try:
        values, vectors, used, norms = _against_normal(*halves)
    except linalg.LinAlgError:
        return inverse_normal(jac)
    inner = (vectors / np.maximum(values, CURVATURE_FLOOR)) @ vectors.T
    out = np.zeros((jac.shape[1],) * 2)
    out[np.ix_(used, used)] = inner / np.outer(norms[used], norms[used])
    return out


def iid_covariance(jac, res, n_params, bread=None, other=None):
    """``s^2 (J^T J)^-1`` with ``s^2`` the residual variance per degree of freedom (``bread`` for ``(J^T J)^-1``;
    with ``other``, ``s^2`` from ``res . other``: ``spatial_covariance``'s crossed residuals, at least 0)."""
    dof = max(res.size - n_params, 1)
    square = float(res @ res) if other is None else max(float(res @ other), 0.0)
    return (inverse_normal(jac) if bread is None else bread) * square / dof


def _newey_west_lag(n):
    """Newey & West's (1994) bandwidth for ``n`` correlated samples along one axis: ``floor(4 (n/100)^(2/9))``."""
    return int(4.0 * (n / 100.0) ** (2.0 / 9.0))


def _scores(jac, res, shapes):
    """``J_i r_i`` on each grid of ``shapes``, the images on one grid summed cell by cell."""
    grids, start = {}, 0
    for shape in shapes:
        n = int(np.prod(shape))
        scores = (jac[start:start + n] * res[start:start + n, None]).reshape(tuple(shape) + (jac.shape[1],))
        grids[tuple(shape)] = grids.get(tuple(shape), 0.0) + scores
        start += n
    return grids


def spatial_covariance(jac, res, shapes, bread=None, other=None):
    """The sandwich covariance ``B M B`` of a least-squares fit whose residuals are correlated in space.

    ``B = (J^T J)^-1`` (or ``bread``: ``inverse_curvature``); ``M`` sums the scores ``J_i r_i`` of every pair of
    cells within ``L`` cells of each other on the same image, weighted by
    the product of Bartlett kernels ``(1 - |dy|/(L+1)) (1 - |dx|/(L+1))``
    (positive semi-definite; a spatial HAC estimator, Conley 1999), with
    ``L = _newey_west_lag`` of the grid's side. ``jac`` and ``res`` hold the
    images one after another, each raveled on its grid of ``shapes``; images
    on one grid (``I1`` and ``IM``, separated from the same samples, their
    errors correlated at each pixel) have their scores summed cell by cell,
    so the pairs between them count as well. With
    independent residuals it is ``s^2 (J^T J)^-1`` in expectation; with
    residuals correlated over a few cells (model error has structure) it
    widens the intervals by what that correlation costs, where
    ``iid_covariance`` would count every cell as independent.

    ``other``: the residual of an independent draw of a Monte Carlo model
    (the other half of its photons; ``res`` the first's). The scores are
    then crossed, ``J_i r_A,i`` with ``J_j r_B,j`` (symmetrised): the
    data's noise and the model's error, which the halves share, stay; the
    model's own noise, which ``model_noise`` counts, drops out (it is not
    PSD then; ``residual_covariance`` bounds it).
    """
    jac = np.asarray(jac)
    p = jac.shape[1]
    left = _scores(jac, res, shapes)
    right = left if other is None else _scores(jac, other, shapes)
    meat = np.zeros((p, p))
    for shape, scores in left.items():
        crossed = right[shape]
        lag_y, lag_x = (_newey_west_lag(side) for side in shape)
        for dy in range(-lag_y, lag_y + 1):
            for dx in range(-lag_x, lag_x + 1):
                weight = (1.0 - abs(dy) / (lag_y + 1)) * (1.0 - abs(dx) / (lag_x + 1))
                a = scores[max(dy, 0):shape[0] + min(dy, 0), max(dx, 0):shape[1] + min(dx, 0)]
                b = crossed[max(-dy, 0):shape[0] + min(-dy, 0), max(-dx, 0):shape[1] + min(-dx, 0)]
                meat += weight * np.einsum("yxp,yxq->pq", a, b)
    meat = (meat + meat.T) / 2
    used = np.count_nonzero(np.any(jac != 0.0, axis=1))
    bread = inverse_normal(jac) if bread is None else bread
    return bread @ meat @ bread * used / max(used - p, 1)


def residual_covariance(jac, res, shapes, bread=None, other=None):
    """``spatial_covariance``, never below ``iid_covariance`` (independent residuals) in any direction, both through
    ``bread`` (``inverse_curvature``; ``(J^T J)^-1`` by default), both of ``res`` crossed with ``other`` where given.

    ``iid + E`` with ``E`` the positive part of ``spatial - iid`` bounds both
    from above: a HAC estimate from a few hundred cells can come out below
    the independent one by chance (or by residuals anticorrelated between
    neighbours), and an interval narrower than independent noise allows
    would claim more than the data hold.
    """
    iid = iid_covariance(jac, res, jac.shape[1], bread, other)
    values, vectors = np.linalg.eigh(spatial_covariance(jac, res, shapes, bread, other) - iid)
    return iid + (vectors * np.maximum(values, 0.0)) @ vectors.T


def model_noise(objective, theta, jac, bread=None):
    """Covariance of the parameters from the model's own Monte Carlo noise, or ``None`` for a deterministic model.

    A jackknife over the model's independent batches: each batch left out
    in turn gives another model, whose Gauss-Newton step from ``theta``
    (the Jacobian held, through ``bread``: ``inverse_curvature``, ``(J^T J)^-1``
    by default) says where that model would have put the estimate;
    the spread of those steps, times ``(B - 1) / B``, is the variance. It
    keeps the noise's correlations between pixels and orders, which the
    residual's scatter misses.
    """
    forward = objective.forward
    if not hasattr(forward, "batch_pattern_images"):
        return None
    sigma_t, sigma_s, g, c, blur = theta
    batches = forward.batch_pattern_images(sigma_t, g, blur)
    total, n = batches.sum(axis=0, dtype=np.float64), len(batches)
    bread = inverse_normal(jac) if bread is None else bread
    steps = []
    for b in range(n):
        left_out = objective.reduce(forward.separate_bounces((total - batches[b]) / (n - 1), sigma_s))
        res = weighted_residual(left_out, objective.data, objective.weights, c)
        steps.append(-bread @ (jac.T @ res))
    steps = np.array(steps)
    spread = steps - steps.mean(axis=0)
    return (n - 1) / n * spread.T @ spread
