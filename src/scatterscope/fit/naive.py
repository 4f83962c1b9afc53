"""The paper's estimate (Eq. 10): ``g`` and ``sigma_s`` so that the bounces sum to the multiple scattering."""

from __future__ import annotations

import numpy as np
from scipy import optimize

from ..medium import bounce_weights
from .estimate import Estimate
from .objective import fit_weights
from .parameters import G


def fit_naive(single, multiple, sigma_t, forward, weights=None):
    """The paper's Eq. (10) on the separated images, at the Eq. (9) ``sigma_t``.

    ``IM`` is matched by ``a sum_{k>=2} sigma_s^(k-1) I_k^(g)`` with the
    full-illumination unit images, ``a`` fixed by ``I1 = a I_1^(g)``; ``g`` is
    found by bounded Brent search, ``sigma_s`` (``<= sigma_t``) inside it.
    A Monte Carlo model's misfit is summed over the products of two
    independent halves of its photons (``unit_halves``): squared, its own
    noise pulled the slab's naive ``g`` down by 0.04 at 2e5 photons and 0.11
    at 5e4 on milk-a (0.515 at 1e6), a bias of this project's, not the paper's.
    """
    w1, wm = weights or (fit_weights(single), fit_weights(multiple))
    cache = {}
    measured = np.nan_to_num(multiple)

    def inner(g):
        if float(g) not in cache:
            cache[float(g)] = forward.unit_halves(sigma_t, g)
        halves = cache[float(g)]
        first = halves.mean(axis=0)[0]  # I_1, the closed form in both halves
        a = float(np.sum(w1 * np.nan_to_num(single) * first) / np.sum(w1 * first ** 2))
        higher = halves[:, 1:]

        def misfit(s):
            one, two = (a * np.tensordot(bounce_weights(s, higher.shape[1]), h, axes=1) - measured for h in higher)
            return float(np.sum(wm * one * two))

        r = optimize.minimize_scalar(misfit, bounds=(1e-6 * sigma_t, sigma_t), method="bounded",
                                     options={"xatol": 1e-6 * sigma_t})
        return float(r.fun), float(r.x), a

    best = optimize.minimize_scalar(lambda g: inner(g)[0], bounds=(G.start_range[0], G.upper), method="bounded",
                                    options={"xatol": 1e-3})
    fun, sigma_s, a = inner(best.x)
    n = int(np.count_nonzero(wm))
    return Estimate(float(sigma_t), sigma_s, float(best.x), a / sigma_s, float(np.sqrt(max(fun, 0.0) / max(n, 1))), forward.bounces,
                    method="the paper's Eq. (10): bounded Brent search over g, sigma_s inside, sigma_t of Eq. (9)",
                    success=bool(best.success), message=str(best.message), nfev=len(cache), ndata=n, nvarys=3,
                    chisqr=fun)
