"""The misfit's weights: each block's noise variance from its neighbours, so that a noisy value does not weigh itself."""

import numpy as np
import pytest

from scatterscope.fit.objective import Objective, fit_weights, pooled_variance, scaled_residual


class Flat:
    """A model whose separated ``I1`` and ``IM`` are 1 everywhere: the fit's scale ``c`` is then a weighted mean."""

    estimator = "minmax"

    def __init__(self, shape):
        self.shape = shape

    def separated(self, sigma_t, sigma_s, g, blur):
        return np.ones(self.shape), np.ones(self.shape)


def test_a_points_pooled_variance_is_its_neighbours_not_its_own():
    variance = np.full((5, 5), 2.0)
    variance[2, 2] = 100.0
    used = np.ones((5, 5), bool)
    used[0, 4] = used[1, 3] = used[1, 4] = used[0, 3] = False
    pooled = pooled_variance(variance, used)
    assert pooled[2, 2] == 2.0  # its 8 neighbours'
    assert pooled[1, 1] == pytest.approx((7 * 2.0 + 100.0) / 8)
    assert pooled[0, 0] == 2.0  # a corner: its 3 neighbours
    lone = np.zeros((3, 3), bool)
    lone[1, 1] = True
    assert pooled_variance(variance[:3, :3], lone)[1, 1] == 2.0  # no neighbour in use: its own


def test_the_fits_scale_is_not_pulled_low_by_the_values_own_variances():
    # every pixel the mean of 4 exponential draws of mean 1 (a render's skewed noise), its variance from the same 4
    rng = np.random.default_rng(1)
    shape = (60, 80)
    draws = rng.gamma(1.0, 1.0, size=(4, 2) + shape)
    value, variance = draws.mean(axis=0), draws.var(axis=0, ddof=1) / 4
    objective = Objective(Flat(shape), value[0], value[1], 0.0, variances=(variance[0], variance[1]), block=4)
    c = objective.weigh_by_model(0.0, 0.0, 0.0, 0.0)
    # over 100 seeds c was 1.0003 +- 0.0048 (one draw's sd): 3 sd
    assert c == pytest.approx(1.0, abs=0.015)
    # the same blocks weighed by their own variances lean low (0.969 +- 0.005 over 100 seeds)
    own = [np.where(b.count > 0, fit_weights(b.mean(v), b.mean(s, power=2)), 0.0)
           for b, v, s in zip(objective.blocks, value, variance)]
    assert scaled_residual([np.ones(b.count.size) for b in objective.blocks], objective.data, own)[0] < 0.985
