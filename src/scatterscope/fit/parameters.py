"""The fitted parameters, each with its unit and range, in the order of every parameter vector (lmfit's
``Parameter``, without a value: the values live in ``Estimate``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Parameter", "PARAMETERS", "NAMES", "G", "bounded"]


@dataclass(frozen=True)
class Parameter:
    """One fitted quantity.

    Parameters
    ----------
    name : str
        As in ``Estimate`` and ``result.json``.
    unit : str
        Inside the fit (coefficients 1/px; ``Result`` converts).
    lower, upper : float
        The range a fit keeps it in.
    description : str
    start : (float, float), optional
        Where a search may start and the naive fit may look (inside the range); the range by default.
    """

    name: str
    unit: str
    lower: float
    upper: float
    description: str
    start: tuple | None = None

    @property
    def start_range(self):
        return self.start or (self.lower, self.upper)

    def clip(self, value):
        return float(np.clip(value, self.lower, self.upper))


PARAMETERS = (
    Parameter("sigma_t", "1/px", 0.0, math.inf, "extinction coefficient"),
    Parameter("sigma_s", "1/px", 0.0, math.inf, "scattering coefficient, at most sigma_t"),
    # beyond 0.95 the HG lobe is narrower than the models' angular resolution
    Parameter("g", "", -0.95, 0.95, "Henyey-Greenstein mean cosine", start=(-0.9, 0.9)),
    Parameter("c", "", 0.0, math.inf, "scale from the model's radiance to the camera's values"),
    Parameter("blur", "px", 0.0, math.inf, "the projector's blur, standard deviation along the entry"),
)
NAMES = tuple(p.name for p in PARAMETERS)  # the order of Estimate.cov and of theta
G = PARAMETERS[NAMES.index("g")]
_POSITIVE = 1e-9  # the coefficients a fit holds above 0 (the log of sigma_t, the albedo sigma_s / sigma_t)


def bounded(theta):
    """``theta = (sigma_t, sigma_s, g, c, blur)`` within the ranges, ``0 < sigma_s <= sigma_t``."""
    theta = np.array([p.clip(v) for p, v in zip(PARAMETERS, theta)])
    theta[0] = max(theta[0], _POSITIVE)
    theta[1] = min(max(theta[1], _POSITIVE), theta[0])
    return theta
