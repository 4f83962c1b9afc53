"""Deterministic bounce recursion of the plane model, ``L_k = T L_{k-1}`` (Eq. 4)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController

from ..geometry import Geometry
from ..limits import check_memory
from ..medium import bounce_weights
from ..phase import PlanePhase
from .beam import beam_fluences, entry_rays, irradiances
from .propagation import propagate

__all__ = ["Bounces", "render_bounces", "render_patterns"]

# OpenBLAS threads spin for a while after each product and take the cores the
# compiled propagation needs next: a render runs on one BLAS thread (docs/benchmarks.md).
_THREADS = ThreadpoolController()
BATCH_CELLS = 1 << 20  # render_patterns: light-field cells (bins x pixels) of the patterns one recursion carries


class BounceImages:
    """Bounce images rendered at ``sigma_s = 1`` (``unit_images``, ``(K, ny, nx)``), weighted for any ``sigma_s``
    (paper Sec. 5.3): what the plane's ``Bounces`` and the slab's ``SlabBounces`` share."""

    @property
    def n_bounces(self):
        return self.unit_images.shape[0]

    def images(self, sigma_s):
        """Physical bounce images ``I_k``, ``(K, ny, nx)``.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        return self.unit_images * bounce_weights(sigma_s, self.n_bounces)[:, None, None]


@dataclass(frozen=True, eq=False)
class Bounces(BounceImages):
    """Per-bounce images and light fields rendered with ``sigma_s = 1``.

    The paper's first step (Sec. 5.3): ``T`` is applied with ``sigma_s = 1``,
    so bounce ``k`` is the physical one divided by ``sigma_s^k``; any
    ``sigma_s`` is then a weighting, Eq. (11), with no re-rendering.
    Arrays are region-local (``geometry.embed`` places them in the frame).

    Attributes
    ----------
    sigma_t : float
        Extinction coefficient used in ``T``, 1/px.
    phase : PlanePhase
    geometry : Geometry
    angles : ndarray of shape (n_angles,)
        Travel direction at the centre of each light-field bin, rad.
    unit_images : ndarray of shape (K, ny, nx)
        ``I_k / sigma_s^k``, k = 1..K, integrated over each pixel.
    unit_lightfields : ndarray of shape (K, n_angles, ny, nx) or None
        ``L_k / sigma_s^k``, k = 1..K: radiance averaged over each pixel and
        direction bin (per unit irradiance of the beam).
    beam : ndarray of shape (ny, nx)
        Fluence of ``L_0`` integrated over each pixel, px^2.
    """

    sigma_t: float
    phase: PlanePhase
    geometry: object
    angles: np.ndarray
    unit_images: np.ndarray
    unit_lightfields: np.ndarray | None
    beam: np.ndarray

    def _kept_fields(self):
        if self.unit_lightfields is None:
            raise ValueError("light fields were not kept: render with lightfields=True")
        return self.unit_lightfields

    def lightfields(self, sigma_s):
        """Physical bounce light fields ``L_k``, ``(K, n_angles, ny, nx)``.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        return self._kept_fields() * bounce_weights(sigma_s, self.n_bounces)[:, None, None, None]

    def total(self, sigma_s):
        """Sum of the bounce images, the image of Eq. (6) truncated at K bounces.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.
        """
        return np.tensordot(bounce_weights(sigma_s, self.n_bounces), self.unit_images, axes=1)

    def total_lightfield(self, sigma_s):
        """The complete light field of Eq. (11), truncated at K bounces.

        Parameters
        ----------
        sigma_s : float
            Scattering coefficient, 1/px.

        ``sum_k sigma_s^k L_k`` with ``L_k`` rendered at ``sigma_s = 1``; the
        paper writes ``sigma_s^(k-1)`` because its common scale ``c`` takes one
        factor of ``sigma_s``.
        """
        return np.tensordot(bounce_weights(sigma_s, self.n_bounces), self._kept_fields(), axes=1)


def scatter_matrix(phase, n_angles):
    """Circulant float32 matrix taking bin radiances to bin emissions (``sigma_s = 1``)."""
    kernel = phase.bin_kernel(n_angles) * (2.0 * np.pi / n_angles)
    offsets = (np.arange(n_angles)[:, None] - np.arange(n_angles)[None, :]) % n_angles
    return kernel[offsets].astype(np.float32)


def _refined(geometry, factor):
    """The geometry on a grid ``factor`` times finer, region-local, lengths in fine pixels."""
    (ex, ey), (tx, ty) = geometry.local_entry()
    n = geometry.entry_length * factor
    entry = ((ex * factor, ey * factor), (ex * factor + tx * n, ey * factor + ty * n))
    return Geometry((0, 0, geometry.nx * factor, geometry.ny * factor), entry, geometry.direction_deg)


def _bin(fine, factor):
    """Sum ``factor x factor`` blocks of the last two axes."""
    shape = fine.shape[:-2] + (fine.shape[-2] // factor, factor, fine.shape[-1] // factor, factor)
    return fine.reshape(shape).sum(axis=(-3, -1))


def render_bounces(medium, geometry, *, bounces=8, pattern=None, phase="paper", n_angles=64, supersample=2,
                   lightfields=False, tol=None):
    """Render the bounce images of the plane model (model.md) with ``sigma_s = 1``.

    Discretisation (``docs/model.md`` of the project): the beam ``L_0`` is
    exact (``beam_fluence``); light fields are bin averages over
    ``n_angles`` direction bins offset so that one bin is centred on the beam;
    scattering uses the bin-averaged kernel ``PlanePhase.bin_kernel`` (a
    matrix product over the angle axis); propagation is ``propagation.propagate``.

    Parameters
    ----------
    medium : Medium
        Its ``sigma_t`` (1/px) and ``g``; the images are at ``sigma_s = 1``
        (``Bounces.images`` weighs them), its albedo used only by ``tol``.
    geometry : Geometry
    bounces : int
        Number of bounce images K (the most, with ``tol``).
    pattern : Pattern, optional
        Lit entry rays; all by default.
    phase : {"paper", "flatland"}
    n_angles : int
    supersample : int
        The solver's grid is this many times finer than the pixels; results
        are binned back. The error falls about as ``supersample^-1.5``
        (``docs/model.md``).
    lightfields : bool
        Keep ``L_1..L_K`` (costs one more propagation and K light fields of memory).
    tol : float, optional
        Stop at the first bounce whose physical image
        holds at most ``tol`` of the light of all bounces so far;
        ``Bounces.n_bounces`` says where.

    Returns
    -------
    Bounces
    """
    sigma_t, g, sigma_s = medium.sigma_t, medium.g, medium.sigma_s
    if tol is not None and not (0 < tol < 1 and sigma_s):
        raise ValueError(f"tol needs a medium with sigma_s > 0 and 0 < tol < 1, got tol={tol!r}")
    bounces, n_angles, s = _checked(bounces, n_angles, supersample)
    ph = PlanePhase(g, phase)
    with _THREADS.limit(limits=1, user_api="blas"):
        angles, images, fields, beam = _render_unit(sigma_t / s, _refined(geometry, s), ph, bounces, [_scaled(pattern, s)],
                                                    n_angles, lightfields, None if tol is None else (tol, sigma_s / s))
    if fields is not None:
        fields = _binned(fields[0], s, 2).astype(np.float32)
    return Bounces(float(sigma_t), ph, geometry, angles, _binned(images[0], s), fields, _bin(beam[0], s) / s**2)


def render_patterns(medium, geometry, *, patterns, bounces=8, phase="paper", n_angles=64, supersample=2):
    """``render_bounces(medium, geometry, ...).unit_images`` under each of ``patterns`` (``None``: all lit),
    ``(N, K, ny, nx)``.

    A recursion carries several patterns (a leading axis of the light
    fields), sharing each sweep and each scattering product, as many as keep
    a light field within ``BATCH_CELLS``: beyond it memory is slower than the
    renders one by one (docs/benchmarks.md).
    """
    sigma_t = medium.sigma_t
    bounces, n_angles, s = _checked(bounces, n_angles, supersample)
    fine, ph = _refined(geometry, s), PlanePhase(medium.g, phase)
    chunk = max(1, BATCH_CELLS // (n_angles * fine.nx * fine.ny))
    images = []
    with _THREADS.limit(limits=1, user_api="blas"):
        for i in range(0, len(patterns), chunk):
            images += list(_render_unit(sigma_t / s, fine, ph, bounces, [_scaled(p, s) for p in patterns[i:i + chunk]],
                                        n_angles, False, None)[1])
    return np.stack([_binned(im, s) for im in images])


def _checked(bounces, n_angles, supersample):
    if int(bounces) < 1:
        raise ValueError(f"bounces must be >= 1, got {bounces!r}")
    if int(n_angles) < 8:
        raise ValueError(f"n_angles must be >= 8, got {n_angles!r}")
    if int(supersample) < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample!r}")
    return int(bounces), int(n_angles), int(supersample)


def _scaled(pattern, factor):
    return None if pattern is None else pattern.scaled(factor)


def _binned(fine, s, extra=1):
    """Fine-grid bounce images (or light fields, ``extra=2``) back on the pixels, ``(K, ...)``.

    Fine units: lengths and the beam's irradiance per width are ``s`` times larger (docs/model.md).
    """
    k = np.arange(1, fine.shape[0] + 1, dtype=float)
    return _bin(fine, s) * (s ** -(k + extra)).reshape((-1,) + (1,) * (fine.ndim - 1))


def _render_unit(sigma_t, geometry, ph, bounces, patterns, n_angles, lightfields, stop):
    """The recursion on the solver's own grid (one pixel = one cell), every pattern at once.

    Returns ``(angles, images, fields, beam)``, each with a leading pattern
    axis; ``stop`` is ``(tol, sigma_s)`` or None (on the light of all patterns together).
    """
    d = 2.0 * np.pi / n_angles
    angles = math.radians(geometry.direction_deg) + d * np.arange(n_angles)
    beam = beam_fluences(geometry, sigma_t, irradiances(entry_rays(geometry)[0], patterns))
    scatter = scatter_matrix(ph, n_angles)
    n, shape = len(patterns), beam.shape[1:]
    cells = n * math.prod(shape)
    # the images, the light fields kept, and three fields of the recursion in flight
    check_memory(cells * (8 * bounces + 4 * n_angles * ((bounces if lightfields else 0) + 3)), "the solver's light fields")
    images = np.empty((n, bounces) + shape)
    images[:, 0] = ph.toward_camera * beam
    fields = np.empty((n, bounces, n_angles) + shape, np.float32) if lightfields else None
    emission = (ph.beam_kernel(n_angles)[:, None, None] * beam[:, None]).astype(np.float32)
    count, light = bounces, images[:, 0].sum()
    for k in range(1, bounces + 1):
        if k == count and not lightfields:
            break
        field = propagate(emission.reshape((-1,) + shape), np.tile(angles, n), sigma_t).reshape(emission.shape)
        if lightfields:
            fields[:, k - 1] = field
        if k == count:
            break
        images[:, k] = ph.toward_camera * d * field.sum(axis=1, dtype=np.float64)
        if stop is not None:
            share = images[:, k].sum() * stop[1] ** k
            light += share
            if share <= stop[0] * light:
                count = k + 1
        if lightfields or k + 1 < count:
            emission = np.matmul(scatter, field.reshape(n, n_angles, -1)).reshape(field.shape)
    return angles, images[:, :count], None if fields is None else fields[:, :count], beam
