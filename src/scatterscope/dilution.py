"""A dilution series (Narasimhan et al. 2006) from this project's analyses of each concentration.

Per channel, with the 95 % intervals of every analysis as its weights:

- ``sigma_s(c) = c sigma_s0``, a weighted line through the origin;
- ``sigma_a(c) = sigma_a_w + c sigma_a0``, a weighted line whose intercept is
  the absorption of the water the medium is diluted in;
- ``g`` tested for constancy (a chi-square test of its weighted mean);
- the undiluted medium, ``c = 1``, extrapolated from the lines.

An interval is 1.96 standard errors of the weighted least-squares fit, its
standard errors scaled by ``sqrt(chi2 / dof)`` when the points scatter more
than their intervals say (the Birge ratio). A concentration at which
single scattering holds less than half the light over the beam is flagged
(``single_share``): its analysis models every order, so it stays in the fit,
but the dilution method's premise no longer holds there. A capture the
analysis refused (too dense to analyse, the paper's Fig. 21) is flagged and
left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtrc  # the chi-square survival function (scipy.stats takes 0.7 s to import)

__all__ = ["Line", "ChannelSeries", "fit_series", "DOMINANT"]

DOMINANT = 0.5  # single scattering dominates while it holds more than this share of the light over the beam
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Line:
    """``y = intercept + slope c`` fitted to points with standard errors; intervals 95 %."""

    slope: float
    slope_interval: tuple[float, float]
    intercept: float
    intercept_interval: tuple[float, float]
    chi2: float
    dof: int

    def at(self, c):
        return self.intercept + self.slope * c

    def interval_at(self, c, cov):
        half = Z95 * math.sqrt(max(float(np.array([1.0, c]) @ cov @ np.array([1.0, c])), 0.0))
        return self.at(c) - half, self.at(c) + half


@dataclass(frozen=True)
class ChannelSeries:
    """One channel of a dilution series: the points, the fitted lines, ``g`` and the undiluted medium (1/mm)."""

    concentrations: np.ndarray
    sigma_s: np.ndarray
    sigma_a: np.ndarray
    g: np.ndarray
    errors: dict
    single_share: np.ndarray
    scattering: Line
    absorption: Line
    g_mean: float
    g_interval: tuple[float, float]
    g_p_value: float
    undiluted: dict

    @property
    def g_constant(self):
        """Whether the points' ``g`` agree with one value (chi-square test at 5 %)."""
        return self.g_p_value >= 0.05

    @property
    def dominated(self):
        """The concentrations at which single scattering no longer dominates."""
        return self.concentrations[self.single_share < DOMINANT]


def _error(interval):
    return (interval[1] - interval[0]) / (2.0 * Z95)


def _weighted_line(c, y, err, through_origin=False):
    """Weighted least squares of ``y`` on ``c``; the line and the covariance of ``(intercept, slope)``."""
    design = c[:, None] if through_origin else np.stack([np.ones_like(c), c], axis=1)
    w = 1.0 / np.maximum(err, 1e-12 * np.abs(y).max()) ** 2
    normal = design.T @ (w[:, None] * design)
    cov = np.linalg.inv(normal)
    coef = cov @ (design.T @ (w * y))
    dof = len(c) - design.shape[1]
    chi2 = float(np.sum(w * (y - design @ coef) ** 2))
    if dof > 0 and chi2 > dof:
        cov = cov * (chi2 / dof)
    if through_origin:
        coef, cov = np.array([0.0, coef[0]]), np.array([[0.0, 0.0], [0.0, cov[0, 0]]])
    half = Z95 * np.sqrt(np.diag(cov))
    line = Line(float(coef[1]), (float(coef[1] - half[1]), float(coef[1] + half[1])),
                float(coef[0]), (float(coef[0] - half[0]), float(coef[0] + half[0])), chi2, dof)
    return line, cov


def fit_series(records, concentrations):
    """The dilution series of analyses ``records`` (``result.json`` mappings, 1/mm) at ``concentrations``.

    ``None`` in ``records`` marks a capture the analysis refused; it is left
    out. Every record must have the same channels. Returns one
    ``ChannelSeries`` per channel.

    Raises
    ------
    ValueError
        Fewer than three analysed concentrations, a concentration <= 0, or
        records not in 1/mm or of different channel counts.
    """
    if len(records) != len(concentrations):
        raise ValueError(f"{len(records)} captures but {len(concentrations)} concentrations; give one per capture")
    if min(concentrations) <= 0:
        raise ValueError(f"concentrations must be > 0, got {min(concentrations):g}")
    used = [(c, r) for c, r in zip(concentrations, records) if r is not None]
    if len(used) < 3:
        raise ValueError(f"{len(used)} analysed concentrations; the lines and their intervals need at least 3")
    if any(r["unit"] != "1/mm" for _, r in used) or len({len(r["channels"]) for _, r in used}) != 1:
        raise ValueError("every analysis must be in 1/mm (a pixel size) and have the same channels")
    c = np.array([c for c, _ in used], float)
    series = []
    for k in range(len(used[0][1]["channels"])):
        chans = [r["channels"][k] for _, r in used]
        values = {n: np.array([ch[n] for ch in chans]) for n in ("sigma_s", "sigma_a", "g")}
        errors = {n: np.array([_error(ch["intervals_95"][n]) for ch in chans]) for n in ("sigma_s", "sigma_a", "g")}
        scattering, cov_s = _weighted_line(c, values["sigma_s"], errors["sigma_s"], through_origin=True)
        absorption, cov_a = _weighted_line(c, values["sigma_a"], errors["sigma_a"])
        w = 1.0 / errors["g"] ** 2
        g_mean = float(np.sum(w * values["g"]) / w.sum())
        g_chi2 = float(np.sum(w * (values["g"] - g_mean) ** 2))
        g_half = Z95 * math.sqrt(max(1.0, g_chi2 / (len(c) - 1)) / w.sum())
        sigma_s1, sigma_a1 = scattering.at(1.0), absorption.at(1.0)
        undiluted = {"sigma_s": sigma_s1, "sigma_s_interval": scattering.interval_at(1.0, cov_s),
                     "sigma_a": sigma_a1, "sigma_a_interval": absorption.interval_at(1.0, cov_a),
                     "sigma_t": sigma_s1 + sigma_a1, "albedo": sigma_s1 / (sigma_s1 + sigma_a1), "g": g_mean}
        series.append(ChannelSeries(c, values["sigma_s"], values["sigma_a"], values["g"], errors,
                                    np.array([ch["single_share"] for ch in chans]), scattering, absorption, g_mean,
                                    (g_mean - g_half, g_mean + g_half), float(chdtrc(len(c) - 1, g_chi2)), undiluted))
    return series
