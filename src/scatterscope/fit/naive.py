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
    """
    w1, wm = weights or (fit_weights(single), fit_weights(multiple))
    cache = {}

    def inner(g):
        if float(g) not in cache:
            cache[float(g)] = forward.unit_images(sigma_t, g)
        units = cache[float(g)]
        a = float(np.sum(w1 * np.nan_to_num(single) * units[0]) / np.sum(w1 * units[0] ** 2))
        higher = units[1:]

        def misfit(s):
            m = a * np.tensordot(bounce_weights(s, len(higher)), higher, axes=1)
            return float(np.sum(wm * (m - np.nan_to_num(multiple)) ** 2))

        r = optimize.minimize_scalar(misfit, bounds=(1e-6 * sigma_t, sigma_t), method="bounded",
                                     options={"xatol": 1e-6 * sigma_t})
        return float(r.fun), float(r.x), a

    best = optimize.minimize_scalar(lambda g: inner(g)[0], bounds=(G.start_range[0], G.upper), method="bounded",
                                    options={"xatol": 1e-3})
    fun, sigma_s, a = inner(best.x)
    n = int(np.count_nonzero(wm))
    return Estimate(float(sigma_t), sigma_s, float(best.x), a / sigma_s, float(np.sqrt(fun / max(n, 1))), forward.bounces,
                    method="the paper's Eq. (10): bounded Brent search over g, sigma_s inside, sigma_t of Eq. (9)",
                    success=bool(best.success), message=str(best.message), nfev=len(cache), ndata=n, nvarys=3,
                    chisqr=fun)
