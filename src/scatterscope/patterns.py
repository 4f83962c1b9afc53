"""Projector patterns: shifted 1-D stripes (the paper's Fig. 9) and sinusoids.

``Pattern`` is what one image puts on the entry rays (``irradiance``, with
the projector's blur; ``irradiance`` here is its compiled twin for the
kernels); ``PatternSet`` is the set of images a projector shows.

Binary stripes have lit width ``W`` projector pixels and period ``2W``; the
``N`` shifts step by ``2W / N`` pixels, which must be a whole number.
Sinusoids ``0.5 (1 + cos(2 pi (c - k 2W/N) / 2W))`` have the same period and
need at least three shifts (amplitude and mean per pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import special

__all__ = ["Pattern", "PatternSet", "irradiance", "irradiance_slope"]


@dataclass(frozen=True)
class Pattern:
    """Which entry rays a projector image lights.

    Ray ``u`` (distance along the entry segment from ``entry[0]``, px) gets
    irradiance ``(u - shift) mod 2w < w`` for ``"stripes"`` and
    ``0.5 (1 + cos(2 pi (u - shift) / 2w))`` for ``"sine"``. A defocused
    projector convolves this with a Gaussian of standard deviation ``blur``
    (px along the entry); the sum over a period of shifts stays exact.

    Parameters
    ----------
    width : float
        Lit width, px along the entry (half the period).
    shift : float
        Offset of the pattern along the entry, px.
    kind : {"stripes", "sine"}
    blur : float
        The projector's defocus, px along the entry.
    """

    width: float
    shift: float = 0.0
    kind: str = "stripes"
    blur: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"pattern width must be > 0 px, got {self.width!r}")
        if not math.isfinite(self.shift):
            raise ValueError(f"pattern shift must be finite, got {self.shift!r}")
        if self.kind not in ("stripes", "sine"):
            raise ValueError(f"pattern kind must be 'stripes' or 'sine', got {self.kind!r}")
        if not (math.isfinite(self.blur) and self.blur >= 0):
            raise ValueError(f"pattern blur must be >= 0 px, got {self.blur!r}")

    @property
    def code(self):
        """Integer kind code for compiled kernels (1 stripes, 2 sine)."""
        return 1 if self.kind == "stripes" else 2

    def scaled(self, factor):
        """The same pattern with lengths in units ``factor`` times smaller (a finer grid).

        Parameters
        ----------
        factor : float
            New units per px.
        """
        return Pattern(self.width * factor, self.shift * factor, self.kind, self.blur * factor)

    def irradiance(self, u):
        """Irradiance in [0, 1] of the rays entering at ``u``.

        Parameters
        ----------
        u : array_like
            Distance along the entry segment from ``entry[0]``, px.
        """
        w = self.width
        phase = np.mod(np.asarray(u, dtype=float) - self.shift, 2.0 * w)
        if self.kind == "sine":
            # A Gaussian blur multiplies the one harmonic by its Fourier transform.
            return 0.5 * (1.0 + math.exp(-0.5 * (math.pi * self.blur / w) ** 2) * np.cos(np.pi * phase / w))
        if self.blur == 0.0:
            return (phase < w).astype(float)
        # Lit intervals [2wm, 2wm + w) near u, each convolved with the Gaussian.
        reach = math.ceil(6.0 * self.blur / (2.0 * w)) + 1
        z = np.sqrt(0.5) / self.blur
        total = np.zeros_like(phase)
        for m in range(-reach, reach + 1):
            a = phase - 2.0 * w * m
            total += 0.5 * (special.erf(z * a) - special.erf(z * (a - w)))
        return total


@njit(cache=True)
def _phase(u, shift, width):
    """``(u - shift) mod 2 width`` by ``floor`` (a float ``%`` compiles to the slow ``fmod``)."""
    x = u - shift
    return x - 2.0 * width * math.floor(x / (2.0 * width))


@njit(cache=True)
def _near_edges(phase, width, z):
    """The range of lit intervals ``[2 width m, 2 width m + width)`` with an edge within ``6 / z`` of ``phase``
    or around it: the only terms of the blurred stripes that are not exactly 0 in double precision."""
    reach = 6.0 / z
    return (int(math.ceil((phase - width - reach) / (2.0 * width))),
            int(math.floor((phase + reach) / (2.0 * width))) + 1)


@njit(cache=True)
def irradiance(u, code, width, shift, blur):
    """Compiled ``Pattern(width, shift, kind, blur).irradiance(u)`` of one ray (``code`` 0: all lit, 1 stripes, 2 sine)."""
    if code == 0:
        return 1.0
    phase = _phase(u, shift, width)
    if code == 2:
        damp = math.exp(-0.5 * (math.pi * blur / width) ** 2)
        return 0.5 * (1.0 + damp * math.cos(math.pi * phase / width))
    if blur == 0.0:
        return 1.0 if phase < width else 0.0
    z = math.sqrt(0.5) / blur
    total = 0.0
    for m in range(*_near_edges(phase, width, z)):
        rise, fall = z * (phase - 2.0 * width * m), z * (phase - 2.0 * width * m - width)
        if rise < -6.0 or fall > 6.0:
            continue  # both erf are +-1 in double precision: the term is exactly 0
        if rise > 6.0 and fall < -6.0:
            total += 1.0  # inside the stripe: exactly 1, as above
            continue
        total += 0.5 * (math.erf(rise) - math.erf(fall))
    return total


@njit(cache=True)
def irradiance_slope(u, code, width, shift, blur):
    """``d/dblur`` of ``irradiance``: 0 unblurred (and for full light)."""
    if code == 0 or blur == 0.0:
        return 0.0
    phase = _phase(u, shift, width)
    if code == 2:
        damp = math.exp(-0.5 * (math.pi * blur / width) ** 2)
        return -0.5 * damp * (math.pi / width) ** 2 * blur * math.cos(math.pi * phase / width)
    z = math.sqrt(0.5) / blur
    total = 0.0
    for m in range(*_near_edges(phase, width, z)):
        a = phase - 2.0 * width * m
        b = a - width
        # an edge over 6 / z away adds below 1e-15 of a near one's
        if abs(z * a) < 6.0:
            total += a * math.exp(-(z * a) ** 2)
        if abs(z * b) < 6.0:
            total -= b * math.exp(-(z * b) ** 2)
    return -total * z / (blur * math.sqrt(math.pi))


@dataclass(frozen=True)
class PatternSet:
    """A set of shifted projector patterns.

    Parameters
    ----------
    width : int
        Lit stripe width in projector pixels (half the period).
    shifts : int
        Number of shifted images covering one period.
    size : (width, height)
        Projector resolution in pixels.
    orientation : {"vertical", "horizontal"}
        Vertical stripes vary along the projector's columns.
    kind : {"stripes", "sine"}
    """

    width: int
    shifts: int
    size: tuple = (1280, 720)
    orientation: str = "vertical"
    kind: str = "stripes"

    def __post_init__(self):
        if int(self.width) != self.width or self.width < 1:
            raise ValueError(f"width must be a whole number of projector pixels >= 1, got {self.width!r}")
        if self.kind not in ("stripes", "sine"):
            raise ValueError(f"kind must be 'stripes' or 'sine', got {self.kind!r}")
        if self.orientation not in ("vertical", "horizontal"):
            raise ValueError(f"orientation must be 'vertical' or 'horizontal', got {self.orientation!r}")
        if len(self.size) != 2 or min(self.size) < 1:
            raise ValueError(f"size must be two positive numbers of pixels, got {self.size!r}")
        minimum = 3 if self.kind == "sine" else 2
        if self.shifts < minimum:
            raise ValueError(f"{self.kind} need at least {minimum} shifts, got {self.shifts}")
        if self.kind == "stripes" and (2 * self.width) % self.shifts:
            raise ValueError(f"{self.shifts} shifts cannot cover the period {2 * self.width} px evenly "
                             f"(the shift step must be a whole number of pixels)")

    @property
    def period(self):
        return 2 * self.width

    @property
    def step(self):
        """Shift between consecutive images, projector pixels."""
        return self.period / self.shifts

    def profile(self, k):
        """Values in [0, 1] of image ``k`` along the axis across the stripes."""
        n = self.size[0] if self.orientation == "vertical" else self.size[1]
        # the same rule as the rays a capture's image lights; stripes start at pixel 0
        return Pattern(self.width, k * self.step, self.kind).irradiance(np.arange(n))

    def image(self, k):
        """8-bit image ``k``, shape ``(height, width)``."""
        values = np.round(255.0 * self.profile(k)).astype(np.uint8)
        w, h = self.size
        return np.broadcast_to(values[None, :], (h, w)) if self.orientation == "vertical" \
            else np.broadcast_to(values[:, None], (h, w))

    def names(self):
        return [f"{self.kind}_{k:02d}.png" for k in range(self.shifts)]

    def manifest(self):
        """What ``patterns.toml`` records (TOML-ready)."""
        return {
            "format": "scatterscope-patterns/1",
            "kind": self.kind,
            "orientation": self.orientation,
            "size": list(self.size),
            "width_projector_px": int(self.width),
            "period_projector_px": self.period,
            "shifts": self.shifts,
            "shift_step_projector_px": self.step,
            "images": self.names(),
            "white": "white.png",
            "black": "black.png",
        }
