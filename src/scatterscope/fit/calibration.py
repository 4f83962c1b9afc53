"""The projector's blur, read off the pixels next to the entry."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import optimize

from ..separate import footprint_response


def entry_pixels(geometry, depth=1.5, margin=2.0):
    """Pixels within ``depth`` px of the entry along the rays, ``margin`` px clear of the beam's edges."""
    u, d = geometry.entry_coordinates()
    return geometry.beam_mask() & (d < depth) & (u > margin) & (u < geometry.entry_length - margin)


def estimate_blur(samples, patterns, geometry, pixels):
    """The projector's blur across the stripes, from the pixels next to the entry (``entry_pixels``).

    There the light is mostly direct, so each pixel's response over the
    shifts is ``m + D r_k(blur)`` with ``r_k`` the blurred pattern over its
    footprint (``separate.footprint_response``); the blur minimising the
    misfit of that per-pixel line fit is returned (px along the entry). With
    few shifts per period the response has only two levels whatever the
    blur (1-px shifts of 1- or 2-px stripes): the blur is then not
    identifiable and ``None`` is returned.

    Parameters
    ----------
    samples : ndarray of shape (N, n)
        The ``n`` pixels' values in each of the ``N`` pattern images.
    """
    samples = samples - samples.mean(axis=0)

    def misfit(blur):
        r = np.stack([footprint_response(geometry, replace(p, blur=blur))[pixels] for p in patterns])
        r = r - r.mean(axis=0)
        amplitude = (r * samples).sum(axis=0) / np.maximum((r * r).sum(axis=0), 1e-300)
        return float(np.nansum((samples - amplitude * r) ** 2))

    top = patterns[0].width
    grid = np.linspace(0.0, top, 13)
    values = np.array([misfit(b) for b in grid])
    if values.max() - values.min() <= 1e-6 * float(np.nansum(samples**2)):
        return None
    best = grid[int(np.argmin(values))]
    step = grid[1] - grid[0]
    result = optimize.minimize_scalar(misfit, bounds=(max(best - step, 0.0), min(best + step, top)), method="bounded",
                                      options={"xatol": 1e-3})
    return float(result.x) if result.fun <= values.min() else float(best)
