"""Henyey-Greenstein phase function in the plane of the light field.

Direction convention: ``theta`` is the angle between the incoming and the
outgoing *travel* directions, as in the paper's Eq. (2) (so forward
scattering is ``theta = 0`` and the denominator reads ``1 + g^2 - 2 g cos``;
pbrt and Mitsuba point both directions away from the scattering point and
write ``+ 2 g cos`` for the same function).

Two in-plane variants are offered:

``"paper"`` (default)
    The sphere-normalised HG of Eq. (2), evaluated at the in-plane angle and
    integrated over the circle only: the part of each scattering that leaves
    the plane is lost. Its in-plane share is
    ``E(m) / (pi (1 - |g|))``, ``m = 4|g| / (1 + |g|)^2``, with ``E`` the
    complete elliptic integral of the second kind (1/2 for ``g = 0``).
``"flatland"``
    HG normalised over the circle (a wrapped Cauchy distribution, Fourier
    coefficients ``g^|n|``, mean cosine ``g``): nothing leaves the plane.

Both variants view the scattering toward the camera with the 3-D HG at
90 degrees, ``p(pi/2)``, so ``I_1`` is the same in both and they differ from
the second bounce on.

The slab's Monte Carlo uses the 3-D HG itself; its compiled kernels
(``hg``, ``sample_hg``, ``hg_ratio``, ``hg_score``) sit here beside the NumPy
``henyey_greenstein`` they are tested against (``tests/test_phase.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit
from scipy.special import ellipe

__all__ = [
    "henyey_greenstein",
    "hg",
    "sample_hg",
    "hg_ratio",
    "hg_score",
    "flatland_hg",
    "inplane_share",
    "PlanePhase",
    "VARIANTS",
]

VARIANTS = ("paper", "flatland")
_QUAD_NODES, _QUAD_WEIGHTS = np.polynomial.legendre.leggauss(48)


def henyey_greenstein(cos_theta, g):
    """Sphere-normalised HG phase function, the paper's Eq. (2), in 1/sr.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle between the incoming and outgoing travel directions.
    g : float
        Mean cosine, in (-1, 1).
    """
    cos_theta = np.asarray(cos_theta, dtype=float)
    return (1.0 - g * g) / (4.0 * np.pi * (1.0 + g * g - 2.0 * g * cos_theta) ** 1.5)


@njit(cache=True)
def hg(mu, g):
    """Compiled ``henyey_greenstein`` of one cosine ``mu`` (travel directions), 1/sr."""
    d = 1.0 + g * g - 2.0 * g * mu  # d * sqrt(d), not d ** 1.5: pow took a tenth of a trace
    return (1.0 - g * g) / (4.0 * math.pi) / (d * math.sqrt(d))


@njit(cache=True)
def sample_hg(g, xi):
    """Cosine of an HG scattering angle drawn by the uniform number ``xi`` in [0, 1) (inverse CDF)."""
    if abs(g) < 1e-6:
        return 1.0 - 2.0 * xi
    s = (1.0 - g * g) / (1.0 - g + 2.0 * g * xi)
    return min(1.0, max(-1.0, (1.0 + g * g - s * s) / (2.0 * g)))


@njit(cache=True)
def hg_ratio(mu, g, g0):
    """``p_g(mu) / p_g0(mu)``: the likelihood ratio of one scattering reweighted from ``g0`` to ``g``."""
    x = (1.0 + g0 * g0 - 2.0 * g0 * mu) / (1.0 + g * g - 2.0 * g * mu)
    return (1.0 - g * g) / (1.0 - g0 * g0) * x * math.sqrt(x)


@njit(cache=True)
def hg_score(mu, g):
    """``d log p_g(mu) / dg``."""
    return -2.0 * g / (1.0 - g * g) + 3.0 * (mu - g) / (1.0 + g * g - 2.0 * g * mu)


def flatland_hg(cos_theta, g):
    """HG normalised over the circle (wrapped Cauchy), in 1/rad.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the in-plane angle between the travel directions.
    g : float
        Mean cosine, in (-1, 1).
    """
    cos_theta = np.asarray(cos_theta, dtype=float)
    return (1.0 - g * g) / (2.0 * np.pi * (1.0 + g * g - 2.0 * g * cos_theta))


def inplane_share(g):
    """Integral of Eq. (2) over the circle of in-plane directions (closed form).

    Parameters
    ----------
    g : float
        Mean cosine, in (-1, 1).
    """
    a = abs(float(g))
    return float(ellipe(4.0 * a / (1.0 + a) ** 2) / (np.pi * (1.0 - a)))


def _check_g(g):
    if not np.isfinite(g) or not -1.0 < g < 1.0:
        raise ValueError(f"g must lie in (-1, 1), got {g!r}")


@dataclass(frozen=True)
class PlanePhase:
    """The phase function as the plane model uses it.

    Parameters
    ----------
    g : float
        Mean cosine of the 3-D HG, in (-1, 1).
    variant : {"paper", "flatland"}
        How the function is restricted to the plane (module docstring).
    """

    g: float
    variant: str = "paper"

    def __post_init__(self):
        _check_g(self.g)
        if self.variant not in VARIANTS:
            raise ValueError(f"phase variant must be one of {VARIANTS}, got {self.variant!r}")

    def p(self, theta):
        """Phase function at in-plane angle ``theta``, per radian of the circle.

        Parameters
        ----------
        theta : array_like
            Between the incoming and outgoing travel directions, rad.
        """
        c = np.cos(theta)
        if self.variant == "paper":
            return henyey_greenstein(c, self.g)
        return flatland_hg(c, self.g)

    @property
    def share(self):
        """Fraction of one scattering that stays in the plane."""
        return inplane_share(self.g) if self.variant == "paper" else 1.0

    @property
    def toward_camera(self):
        """``p(pi/2)`` of the 3-D HG: the share scattered toward the camera, 1/sr."""
        return float(henyey_greenstein(0.0, self.g))

    def _mean_over(self, lo, hi, weight=None):
        """Mean of ``p`` (times ``weight``) over each interval ``[lo, hi]``, Gauss-Legendre."""
        half = 0.5 * (hi - lo)[:, None]
        t = 0.5 * (hi + lo)[:, None] + half * _QUAD_NODES[None, :]
        f = self.p(t) if weight is None else self.p(t) * weight(t)
        return 0.5 * (f * _QUAD_WEIGHTS[None, :]).sum(axis=1)

    def beam_kernel(self, n_angles):
        """Mean of ``p`` over each direction bin around a collimated beam.

        Parameters
        ----------
        n_angles : int
            Direction bins over the circle.

        Bin ``m`` is centred on ``m * dtheta`` from the beam, ``dtheta = 2 pi / n``;
        ``sum(kernel) * dtheta`` is the in-plane share.
        """
        d = 2.0 * np.pi / n_angles
        c = np.arange(n_angles) * d
        k = self._mean_over(c - d / 2, c + d / 2)
        return k * (self.share / (k.sum() * d))

    def bin_kernel(self, n_angles):
        """Bin-to-bin scattering kernel ``K[n]`` for an offset of ``n`` bins.

        Parameters
        ----------
        n_angles : int
            Direction bins over the circle.

        ``K[n]`` is ``p`` averaged over both bins (a triangle of half-width
        ``dtheta`` around ``n dtheta``), so a bin-averaged radiance scatters into
        bin averages and ``sum(K) * dtheta`` is exactly the in-plane share.
        """
        d = 2.0 * np.pi / n_angles
        c = np.arange(n_angles) * d
        left = self._mean_over(c - d, c, lambda t: (t - (c[:, None] - d)) / d)
        right = self._mean_over(c, c + d, lambda t: ((c[:, None] + d) - t) / d)
        k = left + right
        return k * (self.share / (k.sum() * d))

    @cached_property
    def sampling_table(self):
        """Inverse-CDF table of the normalised in-plane density: ``(theta, cdf)``.

        ``theta`` spans ``[-pi, pi]`` on 16385 nodes; the CDF integrates ``p``
        exactly per cell (Gauss-Legendre), so linear interpolation of the
        inverse is accurate far beyond Monte Carlo noise.
        """
        theta = np.linspace(-np.pi, np.pi, 16385)
        mass = self._mean_over(theta[:-1], theta[1:]) * np.diff(theta)
        cdf = np.concatenate([[0.0], np.cumsum(mass)])
        return theta, cdf / cdf[-1]
