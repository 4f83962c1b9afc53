"""The compiled kernels the Monte Carlo renderers share (CPU, Numba).

One place for what a photon does: its random stream (``uniform``), its
flight through the tank to the next collision (``fly``, with the walls
``exit_distance`` and the surface's ``fresnel``), its turn at a collision
(``turn``), and the slab's photon loop (``walk_slab``), which tallies
either images or the collisions kept for reweighting, from the same
streams; and the deterministic kernel of the slab's second order
(``cast_second``). The HG kernels are in ``phase.py`` and the patterns' in
``patterns.py``, each beside the NumPy function it is tested against. A GPU
backend would sit beside this module with the same functions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..patterns import irradiance
from ..phase import hg, sample_hg

__all__ = ["GONE", "OUTSIDE", "OVERHEAD", "uniform", "exit_distance", "fresnel", "turn", "fly", "toward_camera",
           "walk_slab", "no_record", "no_images", "cast_second"]

GONE = -2  # walk_slab's record: the photon has left, no later collision
OUTSIDE = -1  # a collision outside every pixel: not tallied
OVERHEAD = (0.0, 0.0, -1.0, 0.0)  # walk_slab's camera: far above, every pixel seen straight down

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


@njit(cache=True)
def uniform(state):
    """Next double in [0, 1) of a splitmix64 stream held in ``state[0]``."""
    state[0] += _GOLDEN
    z = state[0]
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def exit_distance(px, py, pz, dx, dy, dz, nx, ny, h):
    """Distance along ``d`` from inside the box ``[0, nx] x [0, ny] x [0, h]`` to its boundary."""
    return max(min(_axis_exit(px, dx, float(nx)), _axis_exit(py, dy, float(ny)), _axis_exit(pz, dz, h)), 0.0)


@njit(cache=True)
def _axis_exit(p, d, n):
    if d > 0.0:
        return (n - p) / d
    if d < 0.0:
        return -p / d
    return math.inf


@njit(cache=True)
def turn(dx, dy, dz, mu, phi):
    """Direction at angle ``acos(mu)`` from ``d``, azimuth ``phi``."""
    sin_t = math.sqrt(max(0.0, 1.0 - mu * mu))
    if abs(dz) > 0.99999:
        sign = 1.0 if dz > 0.0 else -1.0
        return sin_t * math.cos(phi), sin_t * math.sin(phi), sign * mu
    a = math.sqrt(1.0 - dz * dz)
    cp, sp = math.cos(phi), math.sin(phi)
    nx = sin_t * (dx * dz * cp - dy * sp) / a + dx * mu
    ny = sin_t * (dy * dz * cp + dx * sp) / a + dy * mu
    nz = -sin_t * a * cp + dz * mu
    return nx, ny, nz


@njit(cache=True)
def fresnel(mu, index):
    """Unpolarised Fresnel reflectance leaving a medium of ``index`` into air at incidence cosine ``mu``; 1 past the critical angle."""
    sin_t = index * math.sqrt(max(0.0, 1.0 - mu * mu))
    if sin_t >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = (index * mu - cos_t) / (index * mu + cos_t)
    rp = (index * cos_t - mu) / (index * cos_t + mu)
    return 0.5 * (rs * rs + rp * rp)


@njit(cache=True)
def fly(px, py, pz, dx, dy, dz, w, nx, ny, h, sigma_t, index, state):
    """One flight to the next collision: position, ``dz``, weight (0 where the photon is gone) and the length flown.

    Index-matched (``index == 1``): a collision forced before the walls, the
    weight taking its probability. With a refractive surface a flight that
    would leave through it either collides (with that probability, the
    weight kept) or reaches the surface and is reflected, the weight taking
    the Fresnel reflectance (1 under total internal reflection), and flies on.
    """
    flown = 0.0
    # exp and log, not expm1 and log1p (a fifth of a trace's time): a depth under 1e-16 ends the photon, its
    # weight of that order; a free path loses under 1e-10 of itself where 1 - xi * hit rounds
    while True:
        reach = exit_distance(px, py, pz, dx, dy, dz, nx, ny, h)
        hit = 1.0 - math.exp(-sigma_t * reach)
        if hit <= 0.0:
            return px, py, pz, dz, 0.0, flown
        if index == 1.0 or dz <= 0.0 or (h - pz) > dz * reach * (1.0 + 1e-12):
            w *= hit  # forced collision before the walls
            t = -math.log(1.0 - uniform(state) * hit) / sigma_t
            return px + t * dx, py + t * dy, pz + t * dz, dz, w, flown + t
        xi = uniform(state)
        if xi < hit:
            t = -math.log(1.0 - xi) / sigma_t
            return px + t * dx, py + t * dy, pz + t * dz, dz, w, flown + t
        w *= fresnel(dz, index)
        if w <= 0.0:
            return px, py, pz, dz, 0.0, flown
        px, py, pz, dz = px + reach * dx, py + reach * dy, h, -dz
        flown += reach


@njit(cache=True)
def _sight(px, py, pz, camera, h, index):
    """``toward_camera`` without the weight: direction, length up and the point seen at, for a camera not overhead."""
    cx, cy, cz, zref = camera
    ax, ay, az = cx - px, cy - py, cz - pz
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / norm, ay / norm, az / norm
    ox, oy = ax / index, ay / index
    oz = math.sqrt(max(1.0 - ox * ox - oy * oy, 0.0))
    climb = (h - pz) / oz
    drop = (h - zref) / az
    return ox, oy, oz, climb, px + ox * climb - ax * drop, py + oy * climb - ay * drop


@njit(cache=True)
def toward_camera(px, py, pz, camera, h, index):
    """How the camera sees the point ``(px, py, pz)`` of the slab: the direction ``(ox, oy, oz)`` toward it in the
    liquid, the length from the point up to the surface along it, the point ``(gx, gy)`` of the images it is seen at,
    and the weight that makes a collision's tally there the radiance of the line of sight.

    ``camera = (cx, cy, cz, zref)``: its centre (px; ``cz`` the height above the floor) and the height of the plane
    the images were rectified on (``walk_slab`` sees an ``OVERHEAD`` camera, ``cz <= 0``, straight up without this).
    The ray toward the centre leaves the surface refracted (its horizontal part ``n`` times the liquid's, Snell),
    and is seen where it would cross the reference plane in air (the board was calibrated in the empty tank). The
    direction in air is taken from the point, not from where the refracted ray leaves: the same to first order in
    the depth over the camera's distance. A pixel's tally sums the collisions in the horizontal area it sees at
    their height per unit of its own, and a line of sight crosses a layer ``dz`` in ``dz / oz``: the weight is the
    Jacobian of the seen point in the collision's, over ``oz`` (the Jacobian by central differences of 1e-3 px).
    """
    ox, oy, oz, climb, gx, gy = _sight(px, py, pz, camera, h, index)
    d = 1e-3
    xa = _sight(px + d, py, pz, camera, h, index)
    xb = _sight(px - d, py, pz, camera, h, index)
    ya = _sight(px, py + d, pz, camera, h, index)
    yb = _sight(px, py - d, pz, camera, h, index)
    jac = ((xa[4] - xb[4]) * (ya[5] - yb[5]) - (xa[5] - xb[5]) * (ya[4] - yb[4])) / (4.0 * d * d)
    return ox, oy, oz, climb, gx, gy, abs(jac) / oz


@njit(parallel=True, cache=True)
def walk_slab(seeds, per_batch, entry, wx, wy, w0, band, h, sigma_t, g, index, camera, nx, ny, patterns, images,
              fields, record):
    """The slab's photons on the ``nx`` x ``ny`` px grid, batch ``b`` on the stream ``seeds[b]``.

    Tallies, each kept empty (first axis 0) when not wanted:

    - ``images[batch, pattern, order, y, x]``: the next event toward the
      camera (``toward_camera``; straight up when ``OVERHEAD``), tallied at
      the pixel it is seen at, for every row ``(code, width, shift, blur)`` of
      ``patterns``; ``fields[batch, order - 1, azimuth, y, x]``: for the first
      pattern, the collision estimate of the fluence of order-k light by the
      azimuth it arrived from (the bin centred on the beam first);
    - ``record = (pix, contrib, dist, view, scat, u)``: every collision of
      photon ``p = b * per_batch + j``, for reweighting (``paths.py``): the
      pixel it is seen at (``OUTSIDE``; ``GONE`` after the last), the same
      next-event contribution at full light, the length of the whole path
      from the entry to the surface through it, the cosine of its incoming
      direction with the one toward the camera, the cosine it scattered
      by, and the photon's entry ``u``.

    Weights are at albedo 1 (``sigma_s = sigma_t``). The draws of a photon
    are the same in both tallies, except that ``images`` skips a photon no
    pattern lights before drawing its depth.
    """
    pix, contrib, dist, view, scat, u_out = record
    recording = pix.shape[0] > 0
    bounces = pix.shape[1] if recording else images.shape[2]
    n_patterns = patterns.shape[0]
    n_fields, n_phi = fields.shape[1], fields.shape[2]
    phi0 = math.atan2(wy, wx)
    ex, ey, tx, ty, length = entry
    overhead = camera[2] <= 0.0
    straight_up = (1.0 - fresnel(1.0, index)) / (index * index)  # out through the surface, straight up (n^2 law)
    for b in prange(seeds.shape[0]):
        state = np.array([seeds[b]], dtype=np.uint64)
        lit = np.empty(n_patterns)
        for j in range(per_batch):
            p = b * per_batch + j
            u = length * uniform(state)
            for q in range(n_patterns):
                lit[q] = irradiance(u, int(patterns[q, 0]), patterns[q, 1], patterns[q, 2], patterns[q, 3])
            if not recording and lit.max() == 0.0:
                continue
            if recording:
                u_out[p] = u
            w = w0
            px, py = ex + u * tx, ey + u * ty
            pz = band[0] + (band[1] - band[0]) * uniform(state)
            dx, dy, dz = wx, wy, 0.0
            path = 0.0
            for k in range(bounces):
                px, py, pz, dz, w, flown = fly(px, py, pz, dx, dy, dz, w, nx, ny, h, sigma_t, index, state)
                path += flown
                if w <= 0.0:
                    if recording:
                        pix[p, k:] = GONE
                    break
                if overhead:  # the common case, kept as cheap as before the camera was modelled
                    cos_view, climb, ix, iy = dz, h - pz, int(px), int(py)
                    weight = straight_up
                else:
                    ox, oy, oz, climb, gx, gy, seen = toward_camera(px, py, pz, camera, h, index)
                    cos_view, ix, iy = dx * ox + dy * oy + dz * oz, int(math.floor(gx)), int(math.floor(gy))
                    weight = seen * (1.0 - fresnel(oz, index)) / (index * index)  # out through the surface (n^2 law)
                inside = 0 <= ix < nx and 0 <= iy < ny and 0.0 <= pz <= h
                if recording or inside:
                    e = w * weight * hg(cos_view, g) * math.exp(-sigma_t * climb)
                if recording:
                    pix[p, k] = iy * nx + ix if inside else OUTSIDE
                    contrib[p, k] = e
                    dist[p, k] = path + climb
                    view[p, k] = cos_view
                elif inside:
                    for q in range(n_patterns):
                        images[b, q, k, iy, ix] += e * lit[q]
                if not recording and 1 <= k <= n_fields and 0 <= int(px) < nx and 0 <= int(py) < ny and 0.0 <= pz <= h:
                    spin = (math.atan2(dy, dx) - phi0) * n_phi / (2.0 * math.pi)
                    a = int(math.floor(spin + 0.5)) % n_phi
                    fields[b, k - 1, a, int(py), int(px)] += w * lit[0] / sigma_t
                mu = sample_hg(g, uniform(state))
                if recording:
                    scat[p, k] = mu
                dx, dy, dz = turn(dx, dy, dz, mu, 2.0 * math.pi * uniform(state))


def no_record():
    """``walk_slab``'s ``record`` when it tallies images."""
    empty = np.empty((0, 0), np.float32)
    return np.empty((0, 0), np.int32), empty, empty, empty, empty, np.empty(0)


def no_images():
    """``walk_slab``'s ``patterns``, ``images`` and ``fields`` when it records the collisions."""
    return np.empty((0, 4)), np.empty((0, 0, 0, 0, 0)), np.empty((0, 0, 1, 0, 0))


@njit(parallel=True, cache=True)
def cast_second(kernel, directions, heights, weights, points, wx, wy, h, sigma_t, g, index):
    """The second order's response to unit sources in the sheet, by rays: ``kernel[t, j, i, dy, dx]`` adds, over
    thread ``t``'s share of the rays, the next event toward an overhead camera of light scattered once in
    sub-cell ``(i, j)`` of pixel ``(0, 0)`` (``n`` a side, ``points x points`` sources spread over it), in the
    pixel ``(dx, dy)`` away (indices from the kernel's centre, ``(rows // 2, cols // 2)``).

    A ray leaves each source at each of ``heights`` (quadrature ``weights``, px) in each of ``directions``
    (unit vectors, ``4 pi / count`` sr each), carrying ``p(beam . d)``, ``(wx, wy)`` the beam; along it the light
    still unscattered, ``exp(-sigma_t s)``, scatters again toward the camera, ``p(d_z) exp(-sigma_t (H - z))``
    per unit length, summed exactly over each pixel's stretch of it, until that is under ``exp(-18)`` of the
    start. Below a refractive surface (``index > 1``) a ray reaching it goes on reflected, times the Fresnel
    reflectance; the floor ends it. Both scattering points lie in the tank, so the straight path between them
    does: the walls need no test. Units: px (a unit source; ``sigma_s = 1``).
    """
    n = kernel.shape[1]
    share = 4.0 * math.pi / directions.shape[0]
    threads = kernel.shape[0]
    for t in prange(threads):
        for d in range(t, directions.shape[0], threads):
            ox, oy, oz = directions[d, 0], directions[d, 1], directions[d, 2]
            first = share * hg(wx * ox + wy * oy, g)
            rho = math.sqrt(ox * ox + oy * oy)
            for iz in range(heights.size):
                w = first * weights[iz] / (points * points)
                for j in range(n):
                    for i in range(n):
                        for b in range(points):
                            for a in range(points):
                                _second_ray(kernel[t, j, i], (i + (a + 0.5) / points) / n,
                                            (j + (b + 0.5) / points) / n, heights[iz], ox, oy, oz, rho, w, h, sigma_t,
                                            g, index)
    return kernel


@njit(cache=True)
def _second_ray(out, x, y, z, ox, oy, oz, rho, w, h, sigma_t, g, index):
    """One ray of ``cast_second`` from ``(x, y, z)`` (x, y within pixel (0, 0)) through the pixels' columns."""
    rows, cols = out.shape
    cy, cx = rows // 2, cols // 2
    s, ix, iy = 0.0, 0, 0
    hx, hy = (ox / rho, oy / rho) if rho > 1e-12 else (0.0, 0.0)
    leg_s, leg_z = 0.0, z  # where the leg began: length along the ray and height
    while True:  # legs: up to the surface (and reflected) or down to the floor
        if oz > 1e-12:
            end = leg_s + (h - leg_z) / oz
        elif oz < -1e-12:
            end = leg_s + leg_z / -oz
        else:
            end = math.inf
        a = sigma_t * (1.0 - oz)
        depth = h - leg_z + oz * leg_s  # the next event's attenuation to s: exp(-sigma_t (depth + (1 - oz) s))
        scale = w * hg(oz, g) * math.exp(-sigma_t * depth)
        while s < end and sigma_t * depth + a * s < 18.0:
            if rho > 1e-12:
                tx = (ix + 1.0 - x) / hx if hx > 0.0 else ((x - ix) / -hx if hx < 0.0 else math.inf)
                ty = (iy + 1.0 - y) / hy if hy > 0.0 else ((y - iy) / -hy if hy < 0.0 else math.inf)
                cross = min(tx, ty) / rho
            else:
                tx = ty = cross = math.inf
            s2 = min(s + cross, end)
            j, i = cy + iy, cx + ix
            if not (0 <= j < rows and 0 <= i < cols):
                return
            out[j, i] += scale * ((math.exp(-a * s) - math.exp(-a * s2)) / a if a > 1e-12 else s2 - s)
            x, y, s = x + (s2 - s) * rho * hx, y + (s2 - s) * rho * hy, s2
            if s >= end:
                break
            if tx <= ty:  # onto the next column's edge exactly
                ix += 1 if hx > 0.0 else -1
                x = float(ix) if hx > 0.0 else ix + 1.0
            else:
                iy += 1 if hy > 0.0 else -1
                y = float(iy) if hy > 0.0 else iy + 1.0
        if s < end or oz <= 0.0 or index == 1.0:
            return
        w *= fresnel(oz, index)
        if w <= 0.0:
            return
        leg_s, leg_z, oz = end, h, -oz
