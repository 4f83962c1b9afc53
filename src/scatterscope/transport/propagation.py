"""Propagation of an emission field along discrete directions (the ``t``
integral of model.md's transport ``T``).

For every direction bin the emission ``S`` (radiance per unit length,
constant over each pixel) is carried along straight rays with attenuation
``exp(-sigma_t t)`` until the walls:
``L(x) = integral_0^wall exp(-sigma_t t) S(x - t w) dt``.

``propagate`` is the fast kernel (a long-characteristics sweep on a sheared
grid, compiled, parallel over directions); ``propagate_reference`` is a
brute-force quadrature of the same integral for tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["propagate", "propagate_reference"]


@njit(cache=True)
def _sweep(src, dst, along, across, sigma_t):
    """Sweep along axis 1 of ``src`` (``|along| >= |across|``).

    Each column is remapped onto rays of the direction's line family (a
    shear, conservative: two taps per pixel), the 1-D transport along each
    ray is integrated exactly for a piecewise-constant source, and the
    column averages are remapped back. The shear is applied once per column,
    not per step, so its blur does not grow with the distance travelled.
    """
    n0, n1 = src.shape
    slope = across / along
    tau = sigma_t / abs(along)
    decay = math.exp(-tau)
    f_out = -math.expm1(-tau) / sigma_t
    f_in = -math.expm1(-tau) / tau
    f_q = (1.0 - f_in) / sigma_t
    # The shear is anchored at the middle of the marched axis, so that a
    # mirrored setup gives the mirrored result.
    mid = 0.5 * n1
    b_first = math.floor(-slope * (0.5 - mid))
    b_last = math.floor(-slope * (n1 - 0.5 - mid))
    b_min = min(b_first, b_last)
    size = n0 + 2 + abs(b_last - b_first)
    state = np.zeros(size)
    mean = np.zeros(size)
    for step in range(n1):
        j = step if along > 0.0 else n1 - 1 - step
        z = -slope * (j + 0.5 - mid)
        base = math.floor(z)
        f = z - base
        off = int(base - b_min)
        for r in range(n0 + 1):
            q = 0.0
            if r < n0:
                q += (1.0 - f) * src[r, j]
            if r >= 1:
                q += f * src[r - 1, j]
            k = off + r
            held = state[k]
            mean[k] = f_in * held + f_q * q
            state[k] = decay * held + f_out * q
        for i in range(n0):
            dst[i, j] = (1.0 - f) * mean[off + i] + f * mean[off + i + 1]


@njit(parallel=True, cache=True)
def _propagate(source, cos_t, sin_t, sigma_t, out):
    for m in prange(source.shape[0]):
        # the tolerance keeps mirrored diagonal bins on the same sweep axis
        if abs(cos_t[m]) >= abs(sin_t[m]) - 1e-12:
            _sweep(source[m], out[m], cos_t[m], sin_t[m], sigma_t)
        else:
            _sweep(source[m].T, out[m].T, sin_t[m], cos_t[m], sigma_t)


def propagate(source, angles, sigma_t):
    """Carry the emission of each direction bin along its direction.

    Parameters
    ----------
    source : ndarray of shape (n_angles, ny, nx)
        Emission per unit length (radiance / px), constant over each pixel.
    angles : ndarray of shape (n_angles,)
        Travel direction of each bin, rad (0 = +x, pi/2 = +y).
    sigma_t : float
        Extinction coefficient, 1/px.

    Returns
    -------
    ndarray of shape (n_angles, ny, nx), dtype of ``source``
        Radiance averaged over each pixel.
    """
    source = np.ascontiguousarray(source)
    out = np.empty_like(source)
    angles = np.asarray(angles, dtype=float)
    _propagate(source, np.cos(angles), np.sin(angles), float(sigma_t), out)
    return out


def propagate_reference(source, angles, sigma_t, *, samples=4, step=0.02):
    """Brute-force quadrature of the same integral (slow; for tests).

    For ``samples x samples`` points in every pixel, the source is summed
    backwards along the ray with the midpoint rule of step ``step`` px until
    the ray leaves the region; the result is averaged over the points.
    """
    n_angles, ny, nx = source.shape
    s = (np.arange(samples) + 0.5) / samples
    yy = (np.arange(ny)[:, None] + s)[:, :, None, None]
    xx = (np.arange(nx)[:, None] + s)[None, None, :, :]
    yy, xx = np.broadcast_arrays(yy, xx)
    t = (np.arange(int(math.ceil(math.hypot(nx, ny) / step))) + 0.5) * step
    weights = np.exp(-sigma_t * t) * step
    out = np.zeros(source.shape)
    for m, a in enumerate(angles):
        acc = np.zeros(xx.shape)
        for tk, wk in zip(t, weights):
            x = xx - tk * math.cos(a)
            y = yy - tk * math.sin(a)
            inside = (x >= 0) & (x < nx) & (y >= 0) & (y < ny)
            if not inside.any():
                break
            ix = np.clip(x.astype(int), 0, nx - 1)
            iy = np.clip(y.astype(int), 0, ny - 1)
            acc += wk * np.where(inside, source[m][iy, ix], 0.0)
        out[m] = acc.mean(axis=(1, 3))
    return out
