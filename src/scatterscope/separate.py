"""Separation of single and multiple scattering per pixel (paper Sec. 4, Eqs. 7-8; Nayar et al. 2006).

Under high-frequency patterns a pixel's light is its direct part ``D`` when
its ray is lit plus about half the global part ``G``. The paper's estimator
reads ``I1 = Imax - Imin`` and ``IM = 2 Imin`` off the shifts (Eqs. 7-8).

A projector black level ``b`` is removed exactly, by linearity: each image is
``S_k = (1 - b) P_k + b F`` with ``P_k`` the image a perfect projector would
give and ``F`` the full image, and the shifts of one period average ``P_k``
to ``F / 2``, so ``F = 2 mean(S) / (1 + b)`` and ``P_k = (S_k - b F) / (1 - b)``.
Where the ideal model holds this equals Nayar's ``(Imax - Imin) / (1 - b)`` and
``2 (Imin - b Imax) / (1 - b^2)``; where it does not (the stripes leak), it
still returns exactly what the ``b = 0`` capture would.

Estimators:

- ``"minmax"``: the paper's, on ``P_k``. Max and min of noisy samples are
  biased (up and down).
- ``"fit"``: a least-squares fit of each pixel's response over the shifts,
  ``P_k = IM / 2 + I1 r_k``, with ``r_k`` the lit fraction of the pixel's
  footprint under pattern ``k`` (known from the geometry). Linear in the
  samples, so noise does not bias it.
- sinusoids go through the same ``"fit"``, ``r_k`` the footprint's mean of
  the cosine: the projection on the phase each pixel's rays were lit with.
  With ``"minmax"`` they are separated phase-free by the first harmonic's
  magnitude, amplitude ``I1 a / 2`` (``a`` the footprint's damping of the
  cosine) and mean ``(I1 + IM) / 2``: a magnitude, biased up by noise, and
  not linear in the images (the multiple scattering's harmonic adds to it
  at any phase).

Everything streams: an iterable of images is reduced to a few per-pixel sums.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

__all__ = ["Separation", "separate", "footprint_response", "complementary_pairs", "ESTIMATORS"]

ESTIMATORS = ("minmax", "fit")


@dataclass(frozen=True)
class Separation:
    """Single and multiple scattering of one capture (arrays ``(rows, cols, channels)``).

    Attributes
    ----------
    single, multiple : ndarray, float32
        ``I1`` and ``IM``; NaN where ``mask`` is set.
    mask : ndarray of bool
        Pixels that saturated in at least one image.
    estimator : str
    single_var, multiple_var : ndarray or None
        The noise variance of ``I1`` and ``IM`` (``"fit"`` only, with
        complementary patterns, ``complementary_pairs``): from the scatter of
        the sums of complementary images (``N/2 - 1`` degrees of freedom),
        averaged over 3 x 3 pixels. It holds no structure the per-pixel model
        misses, only noise.
    """

    single: np.ndarray
    multiple: np.ndarray
    mask: np.ndarray
    estimator: str
    single_var: np.ndarray | None = None
    multiple_var: np.ndarray | None = None


@lru_cache(maxsize=256)
def footprint_response(geometry, pattern, samples=8, table=512):
    """Lit fraction ``r`` of every pixel's footprint under ``pattern``, (rows, cols).

    A pixel covers a range of entry coordinates (``Geometry.entry_gradient``);
    ``r`` averages the pattern's irradiance over ``samples^2`` points of the
    pixel that lie on the beam (``0 <= u <= entry_length``), so ``r`` is the
    lit share of the light a full pattern would bring there. Away from the
    beam's edges it is tabulated over one period (``_period_table``, shared
    by every shift) and looked up, so the cost does not grow with the frame
    beyond one interpolation.
    """
    u, _ = geometry.entry_coordinates()
    period, length = 2.0 * pattern.width, geometry.entry_length
    spread = _spread(geometry, samples)
    phase = np.arange(table) * (period / table)
    tab = _period_table(geometry, replace(pattern, shift=0.0), samples, table)
    r = np.interp(np.mod(u - pattern.shift, period), np.append(phase, period), np.append(tab, tab[0]))
    reach = np.abs(spread).max()
    edge = (np.abs(u) < reach) | (np.abs(u - length) < reach)
    points = u[edge][:, None] + spread[None, :]
    on_beam = (points >= 0.0) & (points <= length)
    lit = (pattern.irradiance(points) * on_beam).sum(axis=1)
    r[edge] = np.where(on_beam.any(axis=1), lit / np.maximum(on_beam.sum(axis=1), 1), 0.0)
    r.flags.writeable = False  # cached: shared by every call with this geometry and pattern
    return r


def _spread(geometry, samples):
    """Entry coordinates of a pixel's ``samples^2`` points relative to its centre's."""
    du_dx, du_dy = geometry.entry_gradient()
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    return (du_dx * offsets[:, None] + du_dy * offsets[None, :]).ravel()


@lru_cache(maxsize=64)
def _period_table(geometry, pattern, samples, table):
    """A footprint's mean irradiance under ``pattern`` (shift 0) at ``table`` phases of one period."""
    phase = np.arange(table) * (2.0 * pattern.width / table)
    return pattern.irradiance(phase[:, None] + _spread(geometry, samples)[None, :]).mean(axis=1)


def _unmix(total, count, black):
    """``b F`` and the factor ``1 / (1 - b)`` that turn ``S_k`` into ``P_k``."""
    full = 2.0 * total / count / (1.0 + black)
    return black * full, 1.0 / (1.0 - black)


def _minmax(images, black):
    hi = lo = total = None
    count = 0
    for image in images:
        image = np.asarray(image, np.float64)
        if hi is None:
            hi, lo, total = image.copy(), image.copy(), image.copy()
        else:
            np.maximum(hi, image, out=hi)
            np.minimum(lo, image, out=lo)
            total += image
        count += 1
    offset, gain = _unmix(total, count, black)
    return (hi - lo) * gain, 2.0 * (lo - offset) * gain


def _fit(images, responses, black, pairs):
    s0 = s1 = r1 = r2 = None
    noise = _PairScatter(pairs)
    count = 0
    for image, r in zip(images, responses):
        image = np.asarray(image, np.float64)
        noise.add(count, image)
        r = r[..., None]  # one response for every channel
        if s0 is None:
            s0, s1, r1, r2 = image.copy(), r * image, r.copy(), r * r
        else:
            s0 += image
            s1 += r * image
            r1 += r
            r2 += r * r
        count += 1
    offset, gain = _unmix(s0, count, black)
    p0, p1 = (s0 - count * offset) * gain, (s1 - r1 * offset) * gain
    det = count * r2 - r1 * r1
    flat = det <= 1e-9 * count * count  # the pattern never varies here: no direct light to fit
    safe = np.where(flat, 1.0, det)
    direct = np.where(flat, 0.0, (count * p1 - r1 * p0) / safe)
    half_global = np.where(flat, p0 / count, (r2 * p0 - r1 * p1) / safe)
    variance = None
    spread = noise.variance()
    if spread is not None:
        spread = spread * gain * gain  # of one sample P_k
        # the unmixing subtracts c * mean(S) from every sample, c = 2b / (1 + b): it moves the
        # intercept only, by a noise correlated with it, which lowers its variance by c (2 - c) / N
        c = 2.0 * black / (1.0 + black)
        intercept = np.where(flat, 1.0 / count, r2 / safe) - c * (2.0 - c) / count
        variance = (spread * count / safe, 4.0 * spread * intercept)
    return direct, 2.0 * half_global, variance


class _PairScatter:
    """The noise variance of one image from complementary pairs: pattern ``k + N/2`` lights what ``k`` does not.

    ``S_k + S_(k+N/2)`` is then the same light for every ``k`` (the full
    image, by linearity, whatever the medium does), so its scatter over the
    ``N/2`` pairs is twice the noise variance of one image, free of any
    structure the per-pixel model misses. ``pairs`` is ``N/2``, or ``None``
    when the patterns are not complementary (no estimate).
    """

    def __init__(self, pairs):
        self.half, self.first, self.sums = pairs, [], None

    def add(self, k, image):
        if not self.half or self.half < 2:
            return
        if k < self.half:
            self.first.append(image.astype(np.float32))
            return
        pair = self.first[k - self.half] + image
        if self.sums is None:
            self.sums = [np.zeros_like(pair), np.zeros_like(pair)]
        self.sums[0] += pair
        self.sums[1] += pair * pair

    def variance(self):
        if self.sums is None:
            return None
        n = self.half
        return np.maximum(self.sums[1] - self.sums[0] ** 2 / n, 0.0) / (n - 1) / 2.0


def complementary_pairs(patterns):
    """``N/2`` when pattern ``k + N/2`` is pattern ``k`` shifted by half a period (the complement), else ``None``."""
    n = len(patterns)
    if n % 2 or n < 4 or len({(p.kind, p.width, p.blur) for p in patterns}) != 1:
        return None
    period = 2.0 * patterns[0].width
    for a, b in zip(patterns[: n // 2], patterns[n // 2:]):
        gap = (b.shift - a.shift - patterns[0].width) % period
        if min(gap, period - gap) > 1e-9 * period:
            return None
    return n // 2


def _harmonic(images, n, black, attenuation):
    total = re = im = None
    count = 0
    for k, image in enumerate(images):
        image = np.asarray(image, np.float64)
        angle = 2.0 * np.pi * k / n
        if total is None:
            total, re, im = image.copy(), image * np.cos(angle), image * np.sin(angle)
        else:
            total += image
            re += image * np.cos(angle)
            im += image * np.sin(angle)
        count += 1
    offset, gain = _unmix(total, count, black)
    amplitude = 2.0 / count * np.hypot(re, im) * gain
    direct = 2.0 * amplitude / attenuation
    mean = (total / count - offset) * gain
    return direct, 2.0 * mean - direct


def separate(images, patterns, geometry, *, projector_black=0.0, estimator="minmax", saturated=None):
    """Separate single and multiple scattering from the images of one period of shifts.

    Parameters
    ----------
    images : iterable of ndarray, each (rows, cols, channels)
        Linear images, black level subtracted, NaN where saturated; consumed once.
    patterns : list of Pattern
        What each image lit (``Capture.patterns``); all of one kind.
    geometry : Geometry
        Maps pixels to entry rays (for ``"fit"`` and sinusoids).
    projector_black : float
        Light in the black stripes as a fraction of white, ``b`` in ``[0, 1)``.
    estimator : {"minmax", "fit"}
        ``"fit"``: the linear fit of the footprint responses (stripes and
        sinusoids); ``"minmax"``: the paper's for stripes, the first
        harmonic's magnitude for sinusoids (recorded as ``"harmonic"``).
    saturated : ndarray of bool, optional
        Pixels to mask (besides NaN samples).

    Returns
    -------
    Separation
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    if not 0.0 <= projector_black < 1.0:
        raise ValueError(f"projector_black must lie in [0, 1), got {projector_black!r}")
    kinds = {p.kind for p in patterns}
    if len(kinds) != 1:
        raise ValueError(f"all patterns must be of one kind, got {sorted(kinds)}")
    variance = None
    if kinds == {"sine"} and estimator == "minmax":
        direct, global_ = _harmonic(images, len(patterns), projector_black,
                                    _cosine_attenuation(geometry, patterns[0]))
        estimator = "harmonic"
    elif estimator == "fit":
        direct, global_, variance = _fit(images, (footprint_response(geometry, p) for p in patterns), projector_black,
                                         complementary_pairs(patterns))
    else:
        direct, global_ = _minmax(images, projector_black)
    mask = ~np.isfinite(direct) | ~np.isfinite(global_)
    if saturated is not None:
        mask |= saturated
    single = np.where(mask, np.nan, direct).astype(np.float32)
    variances = (None, None) if variance is None else (_smoothed(v, mask) for v in variance)
    return Separation(single, np.where(mask, np.nan, global_).astype(np.float32), mask, estimator, *variances)


def _smoothed(variance, mask):
    """Mean over 3 x 3 pixels of each channel, masked pixels left out; NaN where masked."""
    from scipy.ndimage import uniform_filter

    good = np.where(mask, 0.0, np.nan_to_num(variance, posinf=0.0))
    share = uniform_filter((~mask).astype(float), size=(3, 3, 1), mode="nearest")
    # at least 0: the filter's running sums leave -1e-19 where the variance is 0, and a weight of 1 / (tiny + negative)
    mean = np.maximum(uniform_filter(good, size=(3, 3, 1), mode="nearest"), 0.0) / np.maximum(share, 1e-12)
    return np.where(mask, np.nan, mean).astype(np.float32)


def _cosine_attenuation(geometry, pattern):
    """How much a pixel's footprint damps the pattern's cosine: ``E[cos(k (u + du))] / cos(k u)``."""
    k = np.pi / pattern.width
    du_dx, du_dy = geometry.entry_gradient()
    return float(np.sinc(k * du_dx / (2 * np.pi)) * np.sinc(k * du_dy / (2 * np.pi)))
