"""Independent Monte Carlo renderer of the plane model (model.md, "Checks").

Photons start on the lit entry rays, fly free paths drawn with rate
``sigma_t``, scatter into an in-plane direction drawn from ``p`` restricted
to the circle with their weight multiplied by ``albedo * share``, and are
lost at the walls. Bounce ``k`` is tallied (``tally``) either at the k-th collision
(``"collision"``: add ``w * albedo * p(pi/2)`` to its pixel, model.md's
estimator) or along the flight that ends in it (``"track"``: add
``w * sigma_s * p(pi/2)`` times the chord through every pixel crossed, the
track-length estimator of the same fluence, with lower variance).

Batches run in parallel, each with its own splitmix64 stream drawn from the
seed, so results do not depend on the number of threads; the spread of the
batch images gives the noise estimate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..limits import check_memory
from ..patterns import irradiance
from ..phase import PlanePhase
from .kernels import uniform
from .raster import box_span, deposit

__all__ = ["MCResult", "render_mc"]

def _guide_table(cdf, size=16384):
    """``guide[i]``: the last CDF node at or below ``i / size``, so a lookup walks a step or two."""
    return np.clip(np.searchsorted(cdf, np.arange(size) / size, side="right") - 1, 0, cdf.size - 2)


@njit(cache=True)
def _sample_offset(xi, theta_tab, cdf_tab, guide):
    k = guide[int(xi * guide.shape[0])]
    while k < cdf_tab.shape[0] - 2 and cdf_tab[k + 1] <= xi:
        k += 1
    span = cdf_tab[k + 1] - cdf_tab[k]
    frac = (xi - cdf_tab[k]) / span if span > 0.0 else 0.5
    return theta_tab[k] + frac * (theta_tab[k + 1] - theta_tab[k])


@njit(parallel=True, cache=True)
def _trace(out, counts, seeds, n_photons, entry, theta0, w0, sigma_t, albedo, toward_camera, share,
           pattern, theta_tab, cdf_tab, guide, track):
    n_batches, n_bounces, ny, nx = out.shape[:4]
    ex, ey, tx, ty, length = entry
    code, width, shift = pattern
    for b in prange(n_batches):
        state = np.empty(1, np.uint64)
        state[0] = seeds[b]
        img = out[b]
        weight = np.empty(1)  # deposit's one channel
        collisions = 0
        for _ in range(n_photons):
            u = uniform(state) * length
            w = w0 * irradiance(u, int(code), width, shift, 0.0)
            if w == 0.0:
                continue
            x, y = ex + u * tx, ey + u * ty
            theta = theta0
            wx, wy = math.cos(theta), math.sin(theta)
            t0, t1 = box_span(x, y, wx, wy, nx, ny)
            if t1 <= max(t0, 0.0):
                continue
            x += wx * max(t0, 0.0)
            y += wy * max(t0, 0.0)
            for k in range(n_bounces):
                free = -math.log(1.0 - uniform(state)) / sigma_t
                wall = box_span(x, y, wx, wy, nx, ny)[1]
                if track:
                    weight[0] = w * albedo * sigma_t * toward_camera
                    deposit(img[k], x, y, wx, wy, 0.0, min(free, wall), weight, 0.0, 0.0)
                if free >= wall:
                    break
                x += wx * free
                y += wy * free
                collisions += 1
                if not track:
                    ix = min(max(int(math.floor(x)), 0), nx - 1)
                    iy = min(max(int(math.floor(y)), 0), ny - 1)
                    img[k, iy, ix, 0] += w * albedo * toward_camera
                w *= albedo * share
                theta += _sample_offset(uniform(state), theta_tab, cdf_tab, guide)
                wx, wy = math.cos(theta), math.sin(theta)
        counts[b] = collisions


@dataclass(frozen=True, eq=False)
class MCResult:
    """Monte Carlo bounce images (region-local, physical ``sigma_s``).

    Attributes
    ----------
    images : ndarray of shape (K, ny, nx)
        Mean over batches of ``I_k``, integrated over each pixel.
    stderr : ndarray of shape (K, ny, nx)
        Standard error of ``images`` per pixel, from the spread of the batches.
    photons : int
    collisions : int
        Scattering events simulated inside the region.
    seconds : float
        Wall time of the tracing (compilation excluded after the first call).
    """

    images: np.ndarray
    stderr: np.ndarray
    photons: int
    collisions: int
    seconds: float

    def noise(self):
        """Relative L2 noise of each bounce image: ``||stderr|| / ||images||``."""
        num = np.sqrt((self.stderr**2).sum(axis=(1, 2)))
        return num / np.maximum(np.sqrt((self.images**2).sum(axis=(1, 2))), 1e-300)


def render_mc(medium, geometry, *, bounces=8, pattern=None, phase="paper", photons=1_000_000,
              seed=0, batches=16, tally="track"):
    """Render ``I_1..I_K`` of the plane model by Monte Carlo.

    Parameters
    ----------
    medium : Medium
        Coefficients in 1/px.
    geometry : Geometry
    bounces : int
    pattern : Pattern, optional
    phase : {"paper", "flatland"}
    photons : int
        Total photons, split evenly over ``batches``.
    seed : int
    batches : int
        Independent batches (>= 2) for the noise estimate.
    tally : {"track", "collision"}

    Returns
    -------
    MCResult
    """
    if tally not in ("track", "collision"):
        raise ValueError(f"tally must be 'track' or 'collision', got {tally!r}")
    if int(batches) < 2 or int(photons) < int(batches):
        raise ValueError(f"need batches >= 2 and photons >= batches, got {batches!r}, {photons!r}")
    if int(bounces) < 1:
        raise ValueError(f"bounces must be >= 1, got {bounces!r}")
    if pattern is not None and pattern.blur:
        raise ValueError("the Monte Carlo lights sharp patterns only; render a blurred pattern with the solver")
    ph = PlanePhase(medium.g, phase)
    theta_tab, cdf_tab = ph.sampling_table
    per_batch = int(photons) // int(batches)
    (ex, ey), (tx, ty) = geometry.local_entry()
    code = (0, 0.0, 0.0) if pattern is None else (pattern.code, pattern.width, pattern.shift)
    check_memory(8 * int(batches) * int(bounces) * geometry.ny * geometry.nx, "the Monte Carlo's tallies")
    out = np.zeros((int(batches), int(bounces), geometry.ny, geometry.nx))
    counts = np.zeros(int(batches), np.int64)
    seeds = np.random.SeedSequence(int(seed)).generate_state(int(batches), dtype=np.uint64)
    start = time.perf_counter()
    _trace(out[..., None], counts, seeds, per_batch, (ex, ey, tx, ty, geometry.entry_length),
           math.radians(geometry.direction_deg), geometry.beam_width / per_batch,
           medium.sigma_t, medium.albedo, ph.toward_camera, ph.share,
           (float(code[0]), float(code[1]), float(code[2])), theta_tab, cdf_tab, _guide_table(cdf_tab), tally == "track")
    seconds = time.perf_counter() - start
    stderr = out.std(axis=0, ddof=1) / math.sqrt(out.shape[0])
    return MCResult(out.mean(axis=0), stderr, per_batch * int(batches), int(counts.sum()), seconds)
