"""Where the light is in a capture's images: the beam's direction, its entry through the tank wall, and the stripes.

For ``scatterscope init``, from the pattern images on the medium grid (one
channel, black removed; ``(N, rows, cols)``) and the full image (or their
sum):

- **direction**: the stripes of each ray run along the beam, so the
  dominant orientation of the pattern images' deviations from their mean
  (the structure tensor, summed over the lit pixels) is across the beam; of
  the two senses along it, the one in which the full image decays; then
  refined to the slope along which the beam's pixels, traced back to the
  wall, agree best with one sinusoid per image (for sharp stripes also by
  their third harmonic, which multiple scattering's lagging stripes hardly
  have, the two weighted by their errors: ``_combined``);
- **entry**: the wall the light comes through is the grid's side facing
  against the direction (as ``simulate`` lays it out); along each row of
  pixels across the beam the light starts where the full image rises from
  the background to the beam (sub-pixel from the partly lit pixel), and the
  lit span along the wall is where it does;
- **stripes**: each pixel near the entry (2 px clear of the lit span's ends,
  where a blur cuts the stripes unevenly) traced back along the beam to the
  point ``u`` where its ray entered; every image's values against ``u`` are
  fitted with one period ``2 w`` and a phase per image (least squares,
  period searched); the phases give the shift order, image 0's the origin
  of ``u`` (the format: image 0 lights ``u mod 2w < w``); ``kind`` from how
  large the third harmonic is (a square wave's is a third of its first;
  a sinusoid has none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Located", "LocateError", "locate", "MIN_CONTRAST"]

MIN_CONTRAST = 0.1  # stripes with less contrast at the entry are not resolved
LENGTH = 30  # px of the beam from the wall over which the rays' slope is fitted
REACH = 0.05  # the rays' slope is fitted where the images' swing is above this fraction of its top
SHARPEST = 2.5  # px: the shortest third harmonic's period the slope is aligned by (2 px is the pixels' Nyquist limit)
LAG = 0.02  # the fundamental's pull toward the wall's normal by multiple scattering, of the angle (1.8 % measured)
CLEAR = 2.0  # px of the lit span's ends left out of the stripes' fit: a blur there cuts the stripes unevenly
THIRD = 0.07  # third over first harmonic above which the patterns are stripes (0.15 for 4-px stripes blurred 0.5 px)


class LocateError(ValueError):
    """No beam, or stripes too washed out to measure; the message says which, with the number."""


@dataclass(frozen=True)
class Located:
    """What ``locate`` found, each with its standard uncertainty; coordinates in grid px, pixel (x, y) covering
    ``[x, x+1) x [y, y+1)``."""

    entry: tuple
    entry_sd: float
    direction_deg: float
    direction_sd: float
    width_px: float
    width_sd: float
    order: tuple
    kind: str
    contrast: float


def _back(k, shape):
    """Continuous points of the frame ``np.rot90(a, k)`` (``shape`` its own) back in the frame of ``a``."""
    def point(x, y):
        rows, cols = shape
        for _ in range(k % 4):  # one quarter turn back: (x', y') -> (cols' - y', x'), the turned frame's width cols'
            x, y, rows, cols = rows - y, x, cols, rows
        return x, y
    return point


def _axis(stack, lit):
    """The beam's axis (deg, one of its two senses), roughly: across the dominant orientation of the stripes'
    gradients (the structure tensor), off the wall and the beam's sides, whose edges run across it."""
    from scipy.ndimage import binary_erosion

    mean = stack.mean(axis=0)
    dev = (stack - mean) / np.maximum(mean, 1e-12 * mean.max())  # the stripes' modulation: no decay along the rays
    gy, gx = np.gradient(dev, axis=(1, 2))
    inner = binary_erosion(lit, iterations=2)
    m = inner if inner.sum() >= 12 else lit
    a, b, c = np.sum(gx[:, m] ** 2), np.sum(gx[:, m] * gy[:, m]), np.sum(gy[:, m] ** 2)
    across = np.linalg.eigh(np.array([[a, b], [b, c]]))[1][:, 1]
    return math.degrees(math.atan2(across[0], -across[1]))


def _rise(profile, first, decays=True):
    """Where ``profile`` (dark before index ``first``, lit from it) crosses half of its lit level: the edge of a sharp
    step through a partly lit pixel, and of a blurred one alike; continuous coordinate.

    Where the light ``decays`` away from the edge (along the rays) the level is the one just inside carried back a
    pixel (exponentially, from ``first + 1`` and ``first + 2``); where it does not (along the wall), the mean 2 to 5 px
    past ``first``, beyond the rise of an edge that the optics or a rectification's resampling blurred (``first``, a
    threshold's first pixel, is then the partly lit one, whose next pixel still rises: carried back from there, the
    level fell and the lit span came out 0.3 px too long).
    """
    inside = profile[first + 1:first + 3] if decays else profile[first + 2:first + 6]
    if len(inside) < 2 or inside.min() <= 0:
        level = float(profile[min(first, len(profile) - 1)])
    else:
        level = float(inside[0] ** 2 / inside[1] if decays else inside.mean())

    def lit(i):  # the share of pixel i lit; beyond the frame is dark
        return float(profile[i]) / max(level, 1e-300) if i >= 0 else 0.0

    edge = first + 1.5
    for i in range(first - 1, min(first + 3, len(profile))):
        before, here = lit(i - 1), lit(i)
        if here >= 0.5:
            edge = i - 0.5 + (0.5 - before) / max(here - before, 1e-300)
            break
    return min(max(edge, first - 1.5), first + 1.5)  # a row that hardly rises (noise at a dim beam's side) says no more


def _wall(full, lit, slope):
    """Where the light crosses the wall, in the frame where it travels roughly +x: the wall's x, its sd, and the
    lit span's ends along the wall (measured a pixel inside, carried back along the rays)."""
    edges = []
    for r in np.flatnonzero(lit.any(axis=1)):
        c = int(np.flatnonzero(lit[r])[0])
        if c + 3 < full.shape[1]:
            edges.append(_rise(full[r], c))
    if len(edges) < 3:
        raise LocateError("no beam found: the lit pixels reach no wall")
    edges = np.array(edges)
    x0 = max(float(np.median(edges)), 0.0)
    c = min(int(x0) + 1, full.shape[1] - 1)  # the first column wholly inside
    rows = np.flatnonzero(lit[:, c])
    if len(rows) < 4:
        raise LocateError("no beam found: fewer than 4 lit pixels along the wall")
    column = full[:, c]
    lo = _rise(column, int(rows[0]), decays=False)
    hi = len(column) - _rise(column[::-1], len(column) - 1 - int(rows[-1]), decays=False)
    back = slope * (c + 0.5 - x0)  # from the column's centre back along the rays to the wall
    sd = float(1.2533 * np.std(edges) / math.sqrt(len(edges)))  # of a median
    return x0, sd, lo - back, hi - back


def _fit_period(u, values, longest):
    """One period and a phase per image fitted to ``values`` ``(N, n)`` against ``u``: (period, its sd, the phases,
    the median third harmonic over the first: about a third of it for stripes, none for sinusoids)."""
    def cost(period):
        return float(np.sum(_misfit(_basis(u, period), values) ** 2))

    coarse = np.linspace(2.0, max(longest, 2.5), 400)
    best = coarse[int(np.argmin([cost(p) for p in coarse]))]
    fine = np.linspace(best * 0.97, best * 1.03, 301)
    costs = np.array([cost(p) for p in fine])
    i = int(np.clip(np.argmin(costs), 1, len(fine) - 2))
    curvature = (costs[i + 1] - 2 * costs[i] + costs[i - 1]) / (fine[1] - fine[0]) ** 2
    variance = costs[i] / max(values.size - 3 * len(values) - 1, 1)
    sd = math.sqrt(2 * variance / curvature) if curvature > 0 else float("inf")
    period = float(fine[i])
    basis = _basis(u, period)
    coef = np.linalg.lstsq(basis, values.T, rcond=None)[0]
    third = np.linalg.lstsq(_basis(u, period, (3,))[:, 1:], values.T - basis @ coef, rcond=None)[0]
    harmonic = float(np.median(np.hypot(*third) / np.maximum(np.hypot(coef[1], coef[2]), 1e-300)))
    return period, sd, np.arctan2(coef[2], coef[1]), harmonic


def _basis(u, period, harmonics=(1,)):
    """A constant and the cosine and sine of each harmonic of ``period`` at ``u``, ``(len(u), 1 + 2 len(harmonics))``."""
    waves = [f(2 * np.pi * n * u / period) for n in harmonics for f in (np.cos, np.sin)]
    return np.stack([np.ones_like(u), *waves], axis=1)


def _misfit(basis, values):
    """The images' ``values`` ``(N, n)`` less their least-squares fit by ``basis`` (one set of coefficients each)."""
    return values.T - basis @ np.linalg.lstsq(basis, values.T, rcond=None)[0]


def _alignment(u, values, period, harmonic):
    """How badly the images' modulation lines up against ``u``: the residual of one sinusoid of ``period``, or, with
    ``harmonic`` 3, minus the third harmonic's share of what the first leaves."""
    left = _misfit(_basis(u, period), values)
    if harmonic == 1:
        return float(np.sum(left ** 2))
    return float(np.sum(_misfit(_basis(u, period, (3,))[:, 1:], left.T) ** 2) - np.sum(left ** 2))


def _slope(images, reach, x0, slope, period, harmonic):
    """The rays' slope that makes every pixel of the beam's first ``LENGTH`` px (of ``reach``), traced back along it,
    agree with one sinusoid per image (a wrong slope smears the stripes with the distance), and its sd (deg).

    Multiple scattering's stripes lag behind the rays' by a phase that grows away from the wall (their light comes
    from upstream, where the beam is brighter), which tilts the fundamental's best slope toward the wall's normal
    by 1-2 % of the slope. Sharp stripes (``harmonic`` 3) are aligned by their third harmonic instead, which the
    blur of multiple scattering leaves to single scattering.
    """
    yy, xx = np.mgrid[0:reach.shape[0], 0:reach.shape[1]] + 0.5
    band = reach & (xx > x0) & (xx < x0 + LENGTH)
    mean = images[:, band].mean(axis=0)
    values = images[:, band] / np.maximum(mean, 1e-12 * mean.max()) - 1.0  # the modulation, which hardly decays
    y, x = yy[band], xx[band] - x0

    def search(angles):
        cost = np.array([_alignment(y - math.tan(math.radians(a)) * x, values, period, harmonic) for a in angles])
        return int(np.clip(np.argmin(cost), 1, len(angles) - 2)), cost

    angles = math.degrees(math.atan(slope)) + np.linspace(-5.0, 5.0, 201)
    fine = angles[search(angles)[0]] + np.linspace(-0.1, 0.1, 41)
    j, cost = search(fine)
    curvature = (cost[j + 1] - 2 * cost[j] + cost[j - 1]) / (fine[1] - fine[0]) ** 2
    harmonics = (1,) if harmonic == 1 else (1, 3)
    u = y - math.tan(math.radians(fine[j])) * x
    variance = np.sum(_misfit(_basis(u, period, harmonics), values) ** 2) / max(values.size - (1 + 2 * len(harmonics)) * len(values), 1)
    return math.tan(math.radians(fine[j])), (math.sqrt(2 * variance / curvature) if curvature > 0 else float("inf"))


def _combined(fundamental, third):
    """The rays' slope and its sd (deg) from the fundamental's ``(slope, sd)`` and the third harmonic's, weighted by
    their mean squared errors: the fundamental's sd and its pull by multiple scattering (up to ``LAG`` of the angle
    from the wall's normal), the third's sd. Steep rays go by the third harmonic; near the normal, where the pull
    vanishes, by the fundamental, whose noise is the smaller (a rectified 32 x 24 capture: 0.08-0.11 deg against the
    third's 0.09-0.72)."""
    (s1, sd1), (s3, sd3) = fundamental, third
    a1, a3 = math.degrees(math.atan(s1)), math.degrees(math.atan(s3))
    w1, w3 = 1.0 / (sd1 ** 2 + (LAG * a1) ** 2 + 1e-300), 1.0 / (sd3 ** 2 + 1e-300)
    return math.tan(math.radians((w1 * a1 + w3 * a3) / (w1 + w3))), math.sqrt(1.0 / (w1 + w3))


def _stripes(images, lit, x0, slope, span, kind):
    """Width, its sd, the shift order, the entry's ends along the wall, the kind and the contrast, from the first
    6 px of the beam traced back along the rays (the frame where the light travels roughly +x)."""
    y_lo, y_hi = span
    yy, xx = np.mgrid[0:lit.shape[0], 0:lit.shape[1]] + 0.5
    traced, clear = yy - slope * (xx - x0), min(CLEAR, (y_hi - y_lo) / 8)
    near = lit & (xx > x0) & (xx < x0 + 6) & (traced > y_lo + clear) & (traced < y_hi - clear)
    y_wall = traced[near]
    values = images[:, near]
    low, high = values.min(axis=0), values.max(axis=0)
    contrast = float(np.median((high - low) / np.maximum(high + low, 1e-12)))
    if contrast < MIN_CONTRAST:
        raise LocateError(f"the stripes are not resolved at the entry: contrast {contrast:.3f} ((max - min) / (max + min)), "
                          f"below {MIN_CONTRAST:g}; focus the projector or widen the stripes")
    values = values - values.mean(axis=0)
    period, period_sd, phases, harmonic = _fit_period(y_wall - y_lo, values, (y_hi - y_lo) / 2)
    sense = 1.0
    if len(images) > 2 and np.mod(phases[1] - phases[0], 2 * np.pi) > np.pi:  # the names' order runs against +y
        sense = -1.0
        period, period_sd, phases, harmonic = _fit_period(y_hi - y_wall, values, (y_hi - y_lo) / 2)
    width = period / 2.0
    # a square wave's third harmonic is a third of its first, less the pixel's footprint and the blur; below 3.5 px
    # stripes the footprint and a little blur leave too little of it to tell, and they are taken as stripes
    kind = kind or ("stripes" if width < 3.5 or harmonic > THIRD else "sine")
    # image k's fundamental peaks at u = k s + w / 2 (stripes: (u - k s) mod 2w < w) or u = k s (sinusoids); image 0
    # is the one whose pattern starts nearest the lit span's start, which is the origin of u
    peak = width / 2.0 if kind == "stripes" else 0.0
    offsets = (phases / (2 * np.pi) * period - peak + period / 2.0) % period - period / 2.0
    first = int(np.argmin(np.abs(offsets)))
    order = tuple(int(i) for i in np.argsort(np.mod(phases - phases[first], 2 * np.pi)))
    ends = (y_lo + offsets[first], y_hi) if sense > 0 else (y_hi - offsets[first], y_lo)
    return float(width), period_sd / 2.0, order, ends, kind, contrast


def locate(stack, full=None, kind=None):
    """The ``Located`` beam and stripes of the pattern images ``stack`` ``(N, rows, cols)`` (and ``full``);
    ``kind`` ("stripes" or "sine") when known, else found.

    Raises
    ------
    LocateError
    """
    stack = np.nan_to_num(np.asarray(stack, np.float64))
    full = stack.mean(axis=0) * 2.0 if full is None else np.nan_to_num(np.asarray(full, np.float64))
    swing = stack.max(axis=0) - stack.min(axis=0)
    top = np.percentile(swing, 99.5)
    lit = swing > 0.2 * top if top > 0 else np.zeros(swing.shape, bool)
    if lit.sum() < 12:
        raise LocateError(f"no beam found: {int(lit.sum())} pixels change between the pattern images by a fifth of the "
                          "largest change; is the projector on and the beam in the frame?")
    axis_deg = _axis(stack, lit)
    t = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg))])
    ys, xs = np.nonzero(lit)
    decay = np.polyfit((xs + 0.5) * t[0] + (ys + 0.5) * t[1], np.log(np.maximum(full[ys, xs], 1e-12)), 1)[0]
    rough = ((axis_deg if decay < 0 else axis_deg + 180.0) + 180.0) % 360.0 - 180.0
    k = int(round(rough / 90.0)) % 4  # quarter turns after which the light travels roughly +x
    full_k, lit_k, images = np.rot90(full, k), np.rot90(lit, k), np.rot90(stack, k, axes=(1, 2))
    slope = math.tan(math.radians(rough - 90.0 * k))  # px the rays move down per px along x
    x0 = _wall(full_k, lit_k, slope)[0]
    ys, xs = np.nonzero(lit_k)
    period, _, _, third = _fit_period(ys + 0.5 - slope * (xs + 0.5 - x0),
                                      images[:, lit_k] / np.maximum(images[:, lit_k].mean(axis=0), 1e-300) - 1.0,
                                      max(float(np.ptp(ys)) / 2, 2.5))
    reach = np.rot90(swing > REACH * top, k)
    slope, direction_sd = _slope(images, reach, x0, slope, period, 1)
    if kind != "sine" and third > THIRD and period / 3 >= SHARPEST:
        slope, direction_sd = _combined((slope, direction_sd), _slope(images, reach, x0, slope, period, 3))
    direction = (90.0 * k + math.degrees(math.atan(slope)) + 180.0) % 360.0 - 180.0
    x0, entry_sd, y_lo, y_hi = _wall(full_k, lit_k, slope)
    width, width_sd, order, ends, kind, contrast = _stripes(images, lit_k, x0, slope, (y_lo, y_hi), kind)
    back = _back(k, full_k.shape)
    entry = tuple(tuple(float(v) for v in back(x0, y)) for y in ends)
    return Located(entry, entry_sd, float(direction), direction_sd, width, width_sd, order, kind, contrast)
