"""Eq. (9): ``sigma_t`` from the decay of single scattering along the beam; the checks of the paper's Sec. 7."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from .estimate import Z95
from .uncertainty import iid_covariance


class AnalysisError(ValueError):
    """The capture cannot be analysed as asked; the message gives the number that failed."""


@dataclass(frozen=True)
class Attenuation:
    """The fit of Eq. (9), ``s(d) = c exp(-sigma_t d)``, to ``I1`` along the rays.

    Attributes
    ----------
    sigma_t, sigma_t_ci : float, (float, float)
        Extinction coefficient per ``unit`` (1/px from ``attenuation``) and its 95 % interval.
    c : float
        Scale of the exponential.
    relative_misfit : float
        Weighted relative misfit over the pixels used, ``sqrt(sum w (model - I1)^2 / sum w I1^2)``.
    distance, profile, count : ndarray
        The profile ``s(d)``: mean ``I1`` in 1-px bins of distance ``d`` from
        the entry (px), and the pixels in each bin.
    pixels : ndarray of shape (n, 2)
        ``(row, col)`` of every pixel used; ``weights`` their weights.
    """

    sigma_t: float
    sigma_t_ci: tuple
    c: float
    relative_misfit: float
    distance: np.ndarray
    profile: np.ndarray
    count: np.ndarray
    pixels: np.ndarray
    weights: np.ndarray
    unit: str = "1/px"

    def in_unit(self, pixel_size, unit):
        """The fit with ``sigma_t`` per ``unit`` (``Estimate.in_unit``); the profile stays in px."""
        return replace(self, sigma_t=self.sigma_t / pixel_size, sigma_t_ci=tuple(v / pixel_size for v in self.sigma_t_ci),
                       unit=unit)


def _noise_floor(image, geometry):
    """What ``I1`` holds where no direct light falls: the larger of its robust spread and its RMS there.

    The RMS also catches quantised images, whose spread is zero when most
    values are one level.
    """
    away = ~geometry.beam_mask() & np.isfinite(image)
    values = image[away] if away.sum() >= 20 else image[np.isfinite(image)]
    if not values.size:
        return 0.0
    spread = 1.4826 * float(np.median(np.abs(values - np.median(values))))
    return max(spread, float(np.sqrt(np.mean(values**2))))


def _profile_pixels(single, geometry, margin):
    """Pixels on the beam, ``margin`` px clear of its edges and of the walls, with their distance from the entry."""
    u, d = geometry.entry_coordinates()
    rows, cols = np.indices(single.shape)
    x0, y0, x1, y1 = geometry.region
    clear = ((cols + 0.5 > x0 + margin) & (cols + 0.5 < x1 - margin)
             & (rows + 0.5 > y0 + margin) & (rows + 0.5 < y1 - margin))
    keep = geometry.beam_mask() & clear & (u >= margin) & (u <= geometry.entry_length - margin) & np.isfinite(single)
    return keep, d


def attenuation(single, geometry, *, margin=1.0, snr=3.0, quantum=0.0, strict=True, diagnostics=None):
    """Fit Eq. (9) to ``I1`` (a camera frame) robustly.

    Pixels used: on the beam, at least ``margin`` px from its edges and the
    walls, not masked, and above ``snr`` times the noise floor (the spread of
    ``I1`` off the beam, and at least ``quantum``, the camera's step: 1 for
    integer images). The fit is weighted least squares of the pixel
    values with a soft-L1 loss (outliers count linearly), weights
    ``1 / (I1 + floor)`` (shot-noise-like); the interval comes from the
    Jacobian and the residual scatter.

    Raises
    ------
    AnalysisError
        When the beam crosses too little of the medium, ``I1`` has too
        little signal, or it is too weak to fit beyond the entry (a medium
        too dense, paper Sec. 7). With ``strict=False`` these are appended
        to ``diagnostics`` instead, and only a fit that cannot be made raises.
    """
    def check(ok, message):
        if ok:
            return
        if strict or diagnostics is None:
            raise AnalysisError(message)
        diagnostics.append(message)

    keep, d = _profile_pixels(single, geometry, margin)
    span = float(d[keep].max()) if keep.any() else 0.0
    check(span >= 4.0, f"the beam crosses only {span:.1f} px of the medium clear of the walls; at least 4 px are needed")
    floor = max(_noise_floor(single, geometry), quantum, 1e-12 * float(np.nanmax(np.abs(single))))
    peak = float(np.nanmax(single[keep])) if keep.any() else 0.0
    check(peak >= 10.0 * floor, f"too little signal: I1 peaks at {peak / floor:.1f} times its noise floor; at least 10 is needed")
    bright = keep & (single > snr * floor)
    depth = float(d[bright].max() - d[bright].min()) if bright.any() else 0.0
    check(depth >= 3.0, f"I1 falls to {snr:g} times its noise floor within {depth:.1f} px of the entry: "
                        "the medium is too dense to fit sigma_t (at least 3 px of decay are needed)")
    keep = bright if np.count_nonzero(bright) >= 3 else keep
    if np.count_nonzero(keep) < 3:
        raise AnalysisError(f"only {np.count_nonzero(keep)} pixels of I1 to fit Eq. (9); at least 3 are needed")
    dist, value = d[keep], single[keep].astype(float)
    weight = 1.0 / (np.abs(value) + floor)
    positive = value > 0
    start = [max(float(value.max()), 1e-300), 0.1]
    if np.count_nonzero(positive) >= 2 and np.ptp(dist[positive]) > 0:
        slope, intercept = np.polyfit(dist[positive], np.log(value[positive]), 1, w=np.sqrt(value[positive]))
        start = [math.exp(intercept), max(-slope, 1e-6)]

    def residual(p):
        return np.sqrt(weight) * (p[0] * np.exp(-p[1] * dist) - value) / math.sqrt(max(abs(value.mean()), 1e-300))

    fit = optimize.least_squares(residual, start, loss="soft_l1",
                                 f_scale=3.0, bounds=([0, 0], [np.inf, np.inf]))
    cov = iid_covariance(fit.jac, fit.fun, 2)
    err = Z95 * math.sqrt(max(cov[1, 1], 0.0))
    bins = np.floor(dist).astype(int)
    count = np.bincount(bins)
    used = count > 0
    profile = np.bincount(bins, value)[used] / count[used]
    misfit = fit.x[0] * np.exp(-fit.x[1] * dist) - value
    return Attenuation(float(fit.x[1]), (float(fit.x[1] - err), float(fit.x[1] + err)), float(fit.x[0]),
                       float(np.sqrt(np.sum(weight * misfit**2) / np.sum(weight * value**2))),
                       np.nonzero(used)[0] + 0.5, profile, count[used], np.argwhere(keep), weight)
