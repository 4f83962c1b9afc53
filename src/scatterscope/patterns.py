"""Projector patterns: shifted 1-D stripes (the paper's Fig. 9) and sinusoids.

Binary stripes have lit width ``W`` projector pixels and period ``2W``; the
``N`` shifts step by ``2W / N`` pixels, which must be a whole number.
Sinusoids ``0.5 (1 + cos(2 pi (c - k 2W/N) / 2W))`` have the same period and
need at least three shifts (amplitude and mean per pixel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Pattern

__all__ = ["PatternSet"]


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
