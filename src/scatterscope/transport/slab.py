"""The finite-height slab: 3-D scattering in a tank of depth ``H``, seen from above.

Coordinates: ``x, y`` as in the plane model (region-local pixels), ``z`` the
height above the absorbing floor, up to the surface at ``z = H`` (pixels
too). The light sheet enters between heights ``z0`` and ``z1`` with
irradiance 1 per px^2 normal to the beam, travelling in the plane. The
side walls and the floor absorb. The surface is index-matched by default
(light crossing it is gone, except what travels straight up to the
camera); a liquid of refractive index ``Slab.index`` under air reflects a
flight reaching it with the Fresnel reflectance (all of it past the
critical angle), and the camera sees the radiance through it times
``(1 - R(0)) / n^2`` (``Slab.camera_transmittance``).

The image of bounce ``k`` is the radiance toward the camera of the light
scattered for the ``k``-th time, attenuated up to the surface, averaged over
each pixel. The camera is overhead and far away by default (every pixel
seen straight up, ``+z``); a ``Slab.camera`` centre makes each point seen
along its own line toward it, refracted at the surface, at the pixel where
that line crosses the plane the images were rectified on
(``kernels.toward_camera``): a tilted camera sees the beam at another
scattering angle, through a longer path, and each height of the sheet
shifted (parallax).

- ``I_1`` in closed form (``slab_single``): ``sigma_s p(pi/2)
  * integral over the pixel of exp(-sigma_t d) dA * integral over the sheet
  of exp(-sigma_t (H - z)) dz``, with ``p`` the 3-D HG; with a camera,
  ``sigma_s p(cos theta) T / cos theta_z`` times the integral over the
  sheet's heights along each pixel's line of sight of ``exp(-sigma_t l(z))``
  and the beam's fluence where the line crosses height ``z`` (Gauss-Legendre
  in ``z``, the fluence bilinear in its logarithm), ``theta`` between the
  beam and the line, ``theta_z`` between the line and ``+z``;
- ``I_2`` deterministically (``slab_second``, overhead cameras): the beam's
  fluence convolved with the second order's response to a source in one
  pixel, cast by rays (``kernels.cast_second``): exact but for the
  directions' quadrature and the source's spread within a pixel; an
  independent check of the Monte Carlo's second order;
- ``I_k`` by Monte Carlo (``render_slab``): photons start on the lit rays
  at heights uniform in the sheet; every flight is a forced collision
  (the weight takes the probability of colliding before the walls), and at
  each collision the next-event estimate toward the camera,
  ``w p(cos theta_z) exp(-sigma_t (H - z))``, is added to the collision's
  order. Run at albedo 1, order ``k`` is ``sigma_t^k`` times the image at
  ``sigma_s = 1``, so any ``sigma_s`` is a weighting (Sec. 5.3). The HG
  directions are drawn by inverting its CDF, so with the same seed the
  paths move smoothly with ``g`` (common random numbers). The photons do
  not depend on the pattern, only their weights do, so one run tallies
  every pattern of a capture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numba import get_num_threads

from ..geometry import Geometry
from ..limits import check_memory
from ..medium import Medium, bounce_weights
from ..phase import henyey_greenstein
from .beam import beam_fluence
from .kernels import OVERHEAD, cast_second, fresnel, no_record, walk_slab
from .solver import BounceImages

__all__ = ["Slab", "SlabBounces", "slab_single", "slab_second", "single_unit", "render_slab", "slab_orders"]


@dataclass(frozen=True)
class Slab:
    """Depth of the tank and the lit band of heights, px.

    Attributes
    ----------
    height : float
        ``H``, floor to surface.
    sheet : (float, float) or None
        Heights ``(z0, z1)`` between which the light enters; all of ``[0, H]`` by default.
    index : float
        Refractive index of the liquid under an air surface: 1 (index-matched,
        the default) lets all light out; above 1 the surface reflects
        (Fresnel, total internal reflection past the critical angle) and the
        camera sees the transmitted radiance, ``T(0) / n^2`` of it. The side
        walls stay index-matched.
    camera : (float, float, float) or None
        The camera's centre, px: region-local ``x, y`` and the height above
        the floor; ``None`` (the default): overhead, far away.
    reference : float or None
        Height of the plane the images were rectified on (the board's), px;
        the sheet's middle by default.
    """

    height: float
    sheet: tuple | None = None
    index: float = 1.0
    camera: tuple | None = None
    reference: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.height) and self.height > 0):
            raise ValueError(f"slab height must be > 0 px, got {self.height!r}")
        if not (math.isfinite(self.index) and self.index >= 1.0):
            raise ValueError(f"refractive index must be >= 1, got {self.index!r}")
        z0, z1 = self.band
        if not 0.0 <= z0 < z1 <= self.height:
            raise ValueError(f"sheet {self.sheet!r} must satisfy 0 <= z0 < z1 <= height = {self.height:g}")
        if self.camera is not None and not (len(self.camera) == 3 and all(map(math.isfinite, self.camera))
                                            and self.camera[2] > self.height):
            raise ValueError(f"camera {self.camera!r} must be three finite numbers (px), the last, its height, above the "
                             f"surface's ({self.height:g})")

    @property
    def seen_from(self):
        """``walk_slab``'s camera: ``(cx, cy, cz, reference)``, or ``OVERHEAD``."""
        if self.camera is None:
            return OVERHEAD
        return (*map(float, self.camera), float(sum(self.band) / 2 if self.reference is None else self.reference))

    @property
    def band(self):
        return (0.0, float(self.height)) if self.sheet is None else (float(self.sheet[0]), float(self.sheet[1]))

    @property
    def camera_transmittance(self):
        """Radiance out through the surface, straight up, per radiance inside: ``(1 - R(0)) / n^2``."""
        r = ((self.index - 1.0) / (self.index + 1.0)) ** 2
        return (1.0 - r) / self.index**2

    def escape_depth(self, sigma_t):
        """``integral over the sheet of exp(-sigma_t (H - z)) dz``, px: light sent up from the sheet that reaches the surface.

        Parameters
        ----------
        sigma_t : float
            Extinction coefficient, 1/px.
        """
        z0, z1 = self.band
        return (math.exp(-sigma_t * (self.height - z1)) - math.exp(-sigma_t * (self.height - z0))) / sigma_t


SIGHT_NODES = 8  # Gauss-Legendre nodes over the sheet's heights along a line of sight


@lru_cache(maxsize=8)
def sight(slab, geometry):
    """Each pixel's line of sight through the sheet, for a slab with a camera: ``(cos, transmittance, weights,
    lengths, rows, cols)``: the cosine between the beam and the line (in the liquid), the surface's transmittance of
    radiance along it over the line's cosine with ``+z`` (it crosses a layer ``dz`` in ``dz / cos``), and for each
    of ``SIGHT_NODES`` heights of the sheet the quadrature weight (px), the length from there up to the surface and
    the array coordinates where the line crosses that height, ``(nodes, ny, nx)``."""
    cx, cy, cz, zref = slab.seen_from
    n, h = slab.index, slab.height
    gy, gx = np.mgrid[0:geometry.ny, 0:geometry.nx] + 0.5
    air = np.stack([cx - gx, cy - gy, np.full(gx.shape, cz - zref)])
    air /= np.linalg.norm(air, axis=0)
    sx, sy = gx + air[0] * (h - zref) / air[2], gy + air[1] * (h - zref) / air[2]  # where it crosses the surface
    ox, oy = air[0] / n, air[1] / n
    oz = np.sqrt(1.0 - ox ** 2 - oy ** 2)
    wx, wy = geometry.direction
    transmittance = (1.0 - np.vectorize(fresnel)(oz, n)) / n ** 2
    z0, z1 = slab.band
    nodes, weights = np.polynomial.legendre.leggauss(SIGHT_NODES)
    z = (z0 + z1) / 2 + (z1 - z0) / 2 * nodes
    lengths = (h - z)[:, None, None] / oz
    return (wx * ox + wy * oy, transmittance / oz, (z1 - z0) / 2 * weights, lengths, sy - oy * lengths - 0.5,
            sx - ox * lengths - 0.5)


def single_unit(sigma_t, g, geometry, slab, fluences):
    """``I_1 / sigma_s`` of the slab, ``(C, ny, nx)``, from ``fluences`` ``(C, ny, nx)``: ``beam_fluences`` at
    ``sigma_t`` (1/px), per unit height of the sheet; overhead, each pixel's own; with a camera, taken where each
    line of sight crosses the sheet (``sight``)."""
    if slab.camera is None:
        return float(henyey_greenstein(0.0, g)) * slab.escape_depth(sigma_t) * slab.camera_transmittance * fluences
    cos, transmittance, weights, lengths, rows, cols = sight(slab, geometry)
    out = np.zeros(fluences.shape)
    for weight, length, r, c in zip(weights, lengths, rows, cols):
        out += weight * np.exp(-sigma_t * length) * np.stack([_between(f, r, c) for f in fluences])
    return henyey_greenstein(cos, g) * transmittance * out


def _between(image, rows, cols):
    """``image`` (pixel means) at array points: bilinear in its logarithm among lit pixels, exact for the beam's
    exponential decay (bilinear in the values put a pixel half-way along an 0.25/px decay 0.8 % high); bilinear
    in the values where a neighbour is dark (0 beyond the frame)."""
    from scipy.ndimage import map_coordinates

    def at(values):
        return map_coordinates(values, (rows, cols), order=1, mode="grid-constant", cval=0.0)

    lit = image > 0
    among_lit = at(lit.astype(float)) >= 1.0 - 1e-9
    logs = at(np.log(np.where(lit, image, 1.0)))
    return np.where(among_lit, np.exp(logs), at(image))


def view_cosine(slab, geometry):
    """The cosine between the beam and each pixel's line of sight: 0 overhead, ``(ny, nx)`` with a camera."""
    return 0.0 if slab.camera is None else sight(slab, geometry)[0]


def slab_single(medium, geometry, *, slab, pattern=None):
    """``I_1`` of the slab in closed form, region-local (ny, nx); radiance per unit irradiance."""
    fluence = beam_fluence(medium, geometry, pattern=pattern)[None]
    return medium.sigma_s * single_unit(medium.sigma_t, medium.g, geometry, slab, fluence)[0]


def slab_second(medium, geometry, *, slab, pattern=None, directions=2048, sub=4, heights=2, points=2):
    """``I_2`` of the slab seen from overhead, region-local (ny, nx); radiance per unit irradiance.

    A horizontal shift moves the whole tank's second order with it: both
    scattering points lie in the tank, so the straight path between them
    does, and the walls only bound where the points may be. ``I_2`` is then
    the beam's fluence in the sheet, on ``sub x sub`` cells of each pixel
    (``beam_fluence`` on a grid ``sub`` times finer), convolved with the
    response to a unit source in each cell (``kernels.cast_second``: from
    ``points x points`` points of it, at ``heights`` Gauss-Legendre nodes of
    the sheet, ``directions`` rays on a Fibonacci sphere each). Against 32 x 32
    points a pixel, 8192 directions and 4 heights, the defaults' 4 x 4 px
    block sums came out within 0.23 % rms (0.63 % at most) under a 4-px stripe
    at ``g`` 0.8, within 0.06 % at ``g`` 0-0.3 and 0.01 % under full light,
    their whole sums within 0.015 %
    (docs/benchmarks.md): what is left is mostly where in a cell the light
    scatters first, which matters most for a forward-peaked ``g``.

    Parameters
    ----------
    medium : Medium
        ``sigma_t`` (1/px), ``albedo`` and the 3-D HG's ``g``.
    geometry : Geometry
    slab : Slab
        Seen from overhead (``camera`` None); any surface ``index``.
    pattern : Pattern, optional
        Lit entry rays; all by default.
    directions, sub, heights, points : int
        The rays' quadrature: directions, cells a pixel side, heights of the sheet, sources a cell side.
    """
    from scipy import signal

    if slab.camera is not None:
        raise ValueError("slab_second sees the slab from overhead: its camera must be None")
    n, ny, nx = int(sub), geometry.ny, geometry.nx
    shape = (get_num_threads(), n, n, 2 * ny - 1, 2 * nx - 1)
    check_memory(8 * math.prod(shape), "the second order's kernel")
    fine_medium, fine_geometry, _ = _coarser(medium, geometry, slab, 1.0 / n)
    lit = None if pattern is None else pattern.scaled(n)
    fine = beam_fluence(fine_medium, fine_geometry, pattern=lit)[:ny * n, :nx * n] / n**2  # the region rounded up
    z0, z1 = slab.band
    nodes, weights = np.polynomial.legendre.leggauss(int(heights))
    wx, wy = geometry.direction
    kernel = cast_second(np.zeros(shape), _sphere(int(directions)), (z0 + z1) / 2 + (z1 - z0) / 2 * nodes,
                         (z1 - z0) / 2 * weights, int(points), wx, wy, float(slab.height), float(medium.sigma_t), float(medium.g),
                         float(slab.index)).sum(axis=0)
    whole = sum(signal.fftconvolve(fine[j::n, i::n], kernel[j, i], mode="full") for j in range(n) for i in range(n))
    return medium.sigma_s ** 2 * slab.camera_transmittance * whole[ny - 1:2 * ny - 1, nx - 1:2 * nx - 1]


def _sphere(n):
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice), ``(n, 3)``."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclass(frozen=True, eq=False)
class SlabBounces(BounceImages):
    """Slab bounce images at ``sigma_s = 1`` (``I_k / sigma_s^k``), region-local, with the Monte Carlo's noise.

    ``unit_images[0]`` is the closed form; ``unit_stderr[0]`` is zero.
    ``unit_lightfields[k - 1]`` (when kept) is the fluence of order-``k``
    light, integrated over the depth and the polar angle, per radian of
    azimuth (``angles``, rad, travel direction, 0 = +x, pi/2 = +y): the
    slab's counterpart of the plane model's ``L_k``. ``batch_images``
    (when kept) holds each independent batch's ``unit_images``, ``(B, K, ny, nx)``.

    Attributes
    ----------
    sigma_t, g : float
        The medium rendered, 1/px.
    geometry : Geometry
    slab : Slab
    unit_images, unit_stderr : ndarray of shape (K, ny, nx)
    photons : int
        Traced in all.
    unit_lightfields, angles, batch_images : ndarray, optional
        As above.
    """

    sigma_t: float
    g: float
    geometry: object
    slab: Slab
    unit_images: np.ndarray
    unit_stderr: np.ndarray
    photons: int
    unit_lightfields: np.ndarray | None = None
    angles: np.ndarray | None = None
    batch_images: np.ndarray | None = None

    def lightfields(self, sigma_s):
        """The angular distribution of order-``k`` light, ``(K_l, n_angles, ny, nx)``.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        if self.unit_lightfields is None:
            raise ValueError("light fields were not kept: render with lightfields > 0")
        return self.unit_lightfields * bounce_weights(sigma_s, len(self.unit_lightfields))[:, None, None, None]

    def stderr(self, sigma_s):
        """The Monte Carlo standard error of ``images``.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        return self.unit_stderr * bounce_weights(sigma_s, self.n_bounces)[:, None, None]

    def total(self, sigma_s):
        """Sum of the bounce images.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        return self.images(sigma_s).sum(axis=0)


def _tally(sigma_t, geometry, slab, g, bounces, table, photons, seeds, batches, n_fields, n_angles):
    """One run of ``walk_slab``: ``out (batch, pattern, order, y, x)``, the azimuthal fields and photons per batch."""
    per_batch = max(1, int(photons) // batches)
    (ex, ey), (tx, ty) = geometry.local_entry()
    z0, z1 = slab.band
    w0 = geometry.beam_width * (z1 - z0) / per_batch
    cells = batches * geometry.ny * geometry.nx
    check_memory(8 * cells * (len(table) * bounces + n_fields * int(n_angles)), "the slab's Monte Carlo tallies")
    out = np.zeros((batches, len(table), bounces, geometry.ny, geometry.nx))
    fields = np.zeros((batches, n_fields, int(n_angles), geometry.ny, geometry.nx) if n_fields > 0 else (batches, 0, 1, 1, 1))
    wx, wy = geometry.direction
    walk_slab(seeds.generate_state(batches, dtype=np.uint64), per_batch, (ex, ey, tx, ty, geometry.entry_length), wx, wy,
              w0, (z0, z1), float(slab.height), float(sigma_t), float(g), float(slab.index), slab.seen_from, geometry.nx,
              geometry.ny, table, out, fields, no_record())
    return out, fields, per_batch


def _coarser(medium, geometry, slab, factor):
    """The same tank and medium on pixels ``factor`` times larger (the region rounded up)."""
    (ex, ey), _ = geometry.local_entry()
    (ax, ay), (bx, by) = geometry.entry
    entry = ((ex / factor, ey / factor), ((ex + bx - ax) / factor, (ey + by - ay) / factor))
    region = (0, 0, math.ceil(geometry.nx / factor), math.ceil(geometry.ny / factor))
    sheet = None if slab.sheet is None else tuple(v / factor for v in slab.sheet)
    camera = None if slab.camera is None else tuple(v / factor for v in slab.camera)
    reference = None if slab.reference is None else slab.reference / factor
    return (Medium(medium.sigma_t * factor, medium.albedo, medium.g), Geometry(region, entry, geometry.direction_deg),
            replace(slab, height=slab.height / factor, sheet=sheet, camera=camera, reference=reference))


def render_slab(medium, geometry, *, slab, bounces=6, pattern=None, photons=1_000_000, seed=0, batches=16,
                exact_first=True, lightfields=0, n_angles=32, tail=None, keep_batches=False):
    """Bounce images of the slab at ``sigma_s = 1``: ``I_1`` exact, ``I_2..I_K`` by Monte Carlo.

    Parameters
    ----------
    medium : Medium
        Its ``sigma_t`` (1/px) and ``g`` (the 3-D HG's); the images are at
        ``sigma_s = 1`` (``SlabBounces.images`` weighs them), so its albedo is not used.
    geometry : Geometry
    slab : Slab
        The tank's height, light sheet and surface.
    bounces : int
    pattern : Pattern, or list of Pattern, optional
        Lit entry rays; all by default. A list is traced once and tallied
        for every pattern (one ``SlabBounces`` each, same paths).
    photons, seed, batches
        Monte Carlo size, stream and independent batches (>= 2, for the noise).
    exact_first : bool
        ``I_1`` from the closed form (default) or from the Monte Carlo (a check of its normalisation).
    lightfields : int
        Keep the angular distribution of the first this many orders of light
        (``SlabBounces.unit_lightfields``; for the first pattern), in
        ``n_angles`` azimuth bins, one centred on the beam.
    n_angles : int
        Azimuth bins of the light fields.
    tail : (int, float), optional
        ``(k0, share)``: trace orders beyond ``k0`` with only ``share`` of
        the photons, in a second run on a stream of its own. The high
        orders hold little of the light and cost most of the collisions
        (every photon makes all ``bounces``), so this buys speed for some
        noise where it matters least; both runs keep common random numbers.
    keep_batches : bool
        Keep each batch's images (``SlabBounces.batch_images``, float32), for
        the noise of whatever is computed from them (a jackknife).

    Returns
    -------
    SlabBounces, or a list of them for a list of patterns
    """
    sigma_t, g = medium.sigma_t, medium.g
    many = isinstance(pattern, (list, tuple))
    patterns = list(pattern) if many else [pattern]
    batches, bounces = int(batches), int(bounces)
    table = np.array([(0.0, 1.0, 0.0, 0.0) if p is None else (float(p.code), p.width, p.shift, p.blur) for p in patterns])
    head = bounces if tail is None else max(1, min(bounces, int(tail[0])))
    n_fields = min(int(lightfields), head - 1)
    out, fields, per_batch = _tally(sigma_t, geometry, slab, g, head, table, photons, np.random.SeedSequence(int(seed)),
                                    batches, n_fields, n_angles)
    if head < bounces:
        rest, _, _ = _tally(sigma_t, geometry, slab, g, bounces, table, max(batches, int(photons * tail[1])),
                            np.random.SeedSequence([int(seed), 1]), batches, 0, n_angles)
        out = np.concatenate([out, rest[:, :, head:]], axis=2)
    wx, wy = geometry.direction
    # albedo 1 makes order k the image at sigma_s = sigma_t: divide by sigma_t^k for sigma_s = 1
    scale = (float(sigma_t) ** -np.arange(1, bounces + 1))[:, None, None]
    results = []
    for q, p in enumerate(patterns):
        images = out[:, q].mean(axis=0) * scale
        stderr = out[:, q].std(axis=0, ddof=1) / math.sqrt(batches) * scale
        if exact_first:
            images[0] = slab_single(Medium(sigma_t, 1.0, g), geometry, slab=slab, pattern=p) / sigma_t
            stderr[0] = 0.0
        kept = None
        if keep_batches:
            kept = (out[:, q] * scale).astype(np.float32)
            kept[:, 0] = images[0]
        results.append(SlabBounces(float(sigma_t), float(g), geometry, slab, images, stderr, per_batch * batches,
                                   batch_images=kept))
    if n_fields > 0:
        width = 2.0 * math.pi / int(n_angles)
        unit = fields.mean(axis=0) * (float(sigma_t) ** -np.arange(1, n_fields + 1))[:, None, None, None] / width
        angles = np.mod(math.atan2(wy, wx) + width * np.arange(int(n_angles)), 2.0 * math.pi)
        results[0] = replace(results[0], unit_lightfields=unit.astype(np.float32), angles=angles)
    return results if many else results[0]


def slab_orders(medium, geometry, *, slab, tol=1e-4, most=60, pixels=6400):
    """Orders until one holds at most ``tol`` of the light of ``medium`` (1/px), plus two; a quick Monte Carlo, the
    orders past 6 on a quarter of its photons (they made three quarters of its collisions; only their sums count).

    The light of an order summed over the image does not depend on the pixels, so a region of more than ``pixels``
    is rendered on a coarser one of the same tank (its tallies, ``most`` images a batch, would grow with it).
    """
    if geometry.nx * geometry.ny > pixels:
        medium, geometry, slab = _coarser(medium, geometry, slab, math.ceil(math.sqrt(geometry.nx * geometry.ny / pixels)))
    light = render_slab(medium, geometry, slab=slab, bounces=most, photons=40_000, tail=(6, 0.25))
    light = light.images(medium.sigma_s).sum(axis=(1, 2))
    share = light / np.cumsum(light)
    return int(np.argmax(share <= tol)) + 2 if (share <= tol).any() else most
