"""The homogeneous scattering medium."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Medium", "bounce_weights"]


def bounce_weights(sigma_s, bounces):
    """``sigma_s^k`` for ``k = 1..bounces``: the weight of bounce ``k``'s image rendered at ``sigma_s = 1``.

    The paper's two-step rendering (Sec. 5.3, Eqs. 10-11): the bounces are
    rendered once per ``g`` and ``sigma_s`` only weighs their sum. The
    paper's ``sigma_s^(k-1)`` leaves ``I_1``'s own factor in its scale; here
    ``I_1`` carries it, so ``k``.
    """
    return float(sigma_s) ** np.arange(1, int(bounces) + 1)


def _finite(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Medium:
    """Scattering coefficients of a homogeneous medium.

    Parameters
    ----------
    sigma_t : float
        Extinction coefficient, 1/px inside the solver (model.md), > 0.
    albedo : float
        Single-scattering albedo ``sigma_s / sigma_t``, in [0, 1].
    g : float
        Henyey-Greenstein mean cosine, in (-1, 1).
    """

    sigma_t: float
    albedo: float
    g: float = 0.0

    def __post_init__(self):
        sigma_t = _finite("sigma_t", self.sigma_t)
        albedo = _finite("albedo", self.albedo)
        g = _finite("g", self.g)
        if sigma_t <= 0:
            raise ValueError(f"sigma_t must be > 0, got {sigma_t!r}")
        if not 0.0 <= albedo <= 1.0:
            raise ValueError(f"albedo must lie in [0, 1], got {albedo!r}")
        if not -1.0 < g < 1.0:
            raise ValueError(f"g must lie in (-1, 1), got {g!r}")
        object.__setattr__(self, "sigma_t", sigma_t)
        object.__setattr__(self, "albedo", albedo)
        object.__setattr__(self, "g", g)

    @classmethod
    def from_sigma_s(cls, sigma_t, sigma_s, g=0.0):
        """Build from extinction and scattering coefficients (``0 <= sigma_s <= sigma_t``)."""
        sigma_t = _finite("sigma_t", sigma_t)
        sigma_s = _finite("sigma_s", sigma_s)
        if sigma_t <= 0:
            raise ValueError(f"sigma_t must be > 0, got {sigma_t!r}")
        if not 0.0 <= sigma_s <= sigma_t:
            raise ValueError(f"sigma_s must lie in [0, sigma_t={sigma_t}], got {sigma_s!r}")
        return cls(sigma_t, sigma_s / sigma_t, g)

    @property
    def sigma_s(self):
        """Scattering coefficient, same unit as ``sigma_t``."""
        return self.albedo * self.sigma_t

    @property
    def sigma_a(self):
        """Absorption coefficient ``sigma_t - sigma_s``."""
        return self.sigma_t - self.sigma_s

    @property
    def reduced_sigma_s(self):
        """Reduced scattering coefficient ``sigma_s (1 - g)`` (the similarity relation's; diffusion sees only it)."""
        return self.sigma_s * (1.0 - self.g)

    def scaled(self, factor):
        """The same medium with coefficients multiplied by ``factor`` (a unit change).

        Parameters
        ----------
        factor : float
            Old units per new unit: the pixel size in mm takes 1/mm to 1/px.
        """
        return Medium(self.sigma_t * factor, self.albedo, self.g)
