"""The virtual lab: captures simulated with the forward model and a realistic rig.

The forward model is linear in the projected pattern, so each pattern image
is a render of the model lit by that pattern; the projector's black level
mixes in the full-illumination render. The model is the paper's plane
(model.md) or, given a ``Slab``, the finite-height tank (``transport.slab``,
one Monte Carlo run for every pattern, on a random stream of its own, never
the analysis's). The rig then adds what a real projector and camera do,
each effect switchable (``Rig``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .geometry import Geometry
from .patterns import Pattern
from .phase import PlanePhase
from .transport import render_bounces
from .transport.slab import render_slab, slab_orders

__all__ = ["Rig", "Simulation", "simulate", "simulate_sweep", "simulate_colour", "default_geometry"]


@dataclass(frozen=True)
class Rig:
    """What a projector-camera rig adds to the modelled light.

    Attributes
    ----------
    projector_black : float
        Light in the black stripes, as a fraction of white (``light.black_level``).
    blur_px : float
        Projector defocus: Gaussian standard deviation across the stripes, px along the entry.
    peak : float
        The brightest pixel of the full-illumination image as a fraction of
        the camera's range; it sets the overall scale, unknown to an
        analysis. Above 1 the camera saturates.
    bits : {8, 16, 32}
        Integer TIFFs of 8 or 16 bits (quantised, clipped), or float32 (neither).
    full_well : float
        Electrons at the camera's full range; sets the gain (DN per electron).
    shot_noise : bool
        Poisson noise on the electrons.
    read_noise : float
        Gaussian read noise, electrons rms.
    camera_black : float, optional
        Raw value of a black pixel (DN; ``camera.black_level``). By default
        a camera's pedestal: four read-noise deviations, in whole DN (0 for
        float images or without read noise). At 0 the read noise of dark
        pixels is clipped at zero, which brightens them on average: 0.005
        of albedo and 0.005 of ``g`` on a 40 x 30 milk (docs/capture.md).
    seed : int
    """

    projector_black: float = 0.01
    blur_px: float = 0.5
    peak: float = 0.8
    bits: int = 16
    full_well: float = 20000.0
    shot_noise: bool = True
    read_noise: float = 5.0
    camera_black: float | None = None
    seed: int = 0

    def __post_init__(self):
        if self.camera_black is None:
            pedestal = 0.0 if self.bits == 32 else math.ceil(4.0 * self.read_noise * self.gain)
            object.__setattr__(self, "camera_black", float(min(pedestal, 0.5 * self.range)))
        checks = {
            "projector_black": 0 <= self.projector_black < 1,
            "blur_px": self.blur_px >= 0,
            "peak": self.peak > 0,
            "bits": self.bits in (8, 16, 32),
            "full_well": self.full_well > 0,
            "read_noise": self.read_noise >= 0,
            "camera_black": 0 <= self.camera_black < self.range,
        }
        for name, ok in checks.items():
            if not (ok and math.isfinite(float(getattr(self, name)))):
                raise ValueError(f"rig {name} out of range: {getattr(self, name)!r}")

    @property
    def range(self):
        """Largest raw value: ``2^bits - 1``, or 1.0 for float32."""
        return 1.0 if self.bits == 32 else float(2**self.bits - 1)

    @property
    def dtype(self):
        return {8: np.uint8, 16: np.uint16, 32: np.float32}[self.bits]

    @property
    def gain(self):
        """DN per electron."""
        return self.range / self.full_well

    def noiseless(self):
        """The same rig without shot and read noise."""
        return replace(self, shot_noise=False, read_noise=0.0)

    def expose(self, light, rng):
        """Raw camera values for ``light`` already in DN above black (noise, offset, quantisation, clipping).

        Parameters
        ----------
        light : ndarray
            The expected signal, DN above the black level.
        rng : numpy.random.Generator
            The noise's stream.
        """
        electrons = np.maximum(light, 0.0) / self.gain
        if self.shot_noise:
            electrons = rng.poisson(electrons).astype(float)
        if self.read_noise:
            electrons = electrons + rng.normal(0.0, self.read_noise, electrons.shape)
        raw = self.camera_black + self.gain * electrons
        if self.bits == 32:
            return raw.astype(np.float32)
        return np.clip(np.rint(raw), 0, self.range).astype(self.dtype)


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated capture and its truth (images in the camera frame).

    Attributes
    ----------
    geometry : Geometry
    patterns : list of Pattern
        What each pattern image lit (blur included).
    frames : list of ndarray
        Raw pattern images, as the camera wrote them.
    full : ndarray
        Raw full-illumination image.
    clean : ndarray of shape (N, rows, cols)
        The pattern images in DN above black before noise, quantisation and clipping.
    bounces : ndarray of shape (K, rows, cols)
        True per-bounce images under full illumination, DN above black.
    scale : float
        DN per unit of the model's light (the capture's unknown scale).
    rig : Rig
    """

    geometry: Geometry
    patterns: list
    frames: list
    full: np.ndarray
    clean: np.ndarray
    bounces: np.ndarray
    scale: float
    rig: Rig

    def images(self):
        """The pattern images as ``Capture.frames`` would give them: float, black level off, NaN where clipped."""
        for raw in self.frames:
            image = raw.astype(np.float64)
            image = image[..., None] if image.ndim == 2 else image
            if self.rig.bits != 32:
                image[image >= self.rig.range] = np.nan
            yield image - self.rig.camera_black

    @property
    def single(self):
        return self.bounces[0]

    @property
    def multiple(self):
        return self.bounces[1:].sum(axis=0)


def default_geometry(size, direction_deg=0.0):
    """A tank filling a ``(cols, rows)`` frame, lit through the wall the light comes from.

    The entry covers the middle two thirds of that wall (for 80 x 60 and 0
    degrees: rows 10 to 50 at x = 0, as in the Mitsuba captures).
    """
    w, h = size
    a = (direction_deg + 180.0) % 360.0 - 180.0
    if -45.0 <= a <= 45.0:
        entry = ((0.0, round(h / 6)), (0.0, round(5 * h / 6)))
    elif 45.0 < a <= 135.0:
        entry = ((round(w / 6), 0.0), (round(5 * w / 6), 0.0))
    elif -135.0 <= a < -45.0:
        entry = ((round(w / 6), float(h)), (round(5 * w / 6), float(h)))
    else:
        entry = ((float(w), round(h / 6)), (float(w), round(5 * h / 6)))
    return Geometry((0, 0, w, h), entry, direction_deg)


def simulate(medium, geometry, *, width, shifts, kind="stripes", rig=Rig(), tol=1e-5, max_bounces=200,
             n_angles=64, supersample=2, slab=None, photons=4_000_000):
    """Simulate a capture of ``medium`` with the plane model (model.md), or the tank ``slab``, and ``rig``.

    Parameters
    ----------
    medium : Medium
        Coefficients in 1/px.
    geometry : Geometry
    width : float
        Lit stripe width along the entry, px.
    shifts : int
        Pattern images over one period (``2 width / shifts`` apart).
    kind : {"stripes", "sine"}
    rig : Rig
    tol : float
        Bounces are rendered until one holds at most ``tol`` of the light.
    max_bounces, n_angles, supersample
        Passed to ``render_bounces``.
    slab : Slab, optional
        Render the finite-height tank (px) with ``photons`` instead of the plane.
    photons : int
        The slab's Monte Carlo photons.

    Returns
    -------
    Simulation
    """
    return simulate_sweep([medium], geometry, width=width, shifts=shifts, kind=kind, rig=rig, tol=tol,
                          max_bounces=max_bounces, n_angles=n_angles, supersample=supersample, slab=slab,
                          photons=photons)[0]


def simulate_sweep(media, geometry, *, width, shifts, kind="stripes", rig=Rig(), slab=None, photons=4_000_000,
                   **solver):
    """Simulate a capture swept across an object: one stripe set per cross-section (paper Sec. 4.2).

    Cross-section ``i`` is a plane-model slab of ``media[i]``, or the tank
    ``slab`` (``transport.slab.Slab``, px) rendered with ``photons``; all are
    exposed alike (one scale, set by the brightest), with one noise stream.
    ``solver`` takes ``simulate``'s ``tol``, ``max_bounces``, ``n_angles``, ``supersample``.

    Returns
    -------
    list of Simulation
    """
    patterns = [Pattern(width, k * 2.0 * width / shifts, kind, rig.blur_px) for k in range(shifts)]
    if slab is not None:
        lights = [_slab_light(m, geometry, patterns, rig.projector_black, slab, photons, rig.seed,
                              solver.get("tol", 1e-5)) for m in media]
    else:
        lights = [_light(m, geometry, patterns, rig.projector_black, **solver) for m in media]
    brightest = max(full.sum(axis=0).max() for _, full in lights)
    scale = rig.peak * (rig.range - rig.camera_black) / max(brightest, 1e-300)
    rng = np.random.default_rng(rig.seed)
    sims = []
    for stripes, full in lights:
        clean = geometry.embed(scale * stripes)
        frames = [rig.expose(image, rng) for image in clean]
        sims.append(Simulation(geometry, patterns, frames, rig.expose(geometry.embed(scale * full.sum(axis=0)), rng),
                               clean.astype(np.float32), geometry.embed(scale * full).astype(np.float32), scale, rig))
    return sims


def simulate_colour(media, geometry, **options):
    """An RGB capture: ``media`` holds the R, G and B channels' ``Medium`` (1/px).

    The channels are exposed alike (one scale, set by the brightest), as one
    camera sees them; ``options`` are ``simulate_sweep``'s. The returned
    ``Simulation`` holds ``frames``, ``full``, ``clean`` and ``bounces`` with a
    last axis of 3 channels; ``bounces`` runs to the longest channel's count,
    zero beyond a channel's own.
    """
    sims = simulate_sweep(list(media), geometry, **options)
    most = max(sim.bounces.shape[0] for sim in sims)
    bounces = np.zeros((most,) + sims[0].bounces.shape[1:] + (len(sims),), np.float32)
    for c, sim in enumerate(sims):
        bounces[: sim.bounces.shape[0], ..., c] = sim.bounces
    first = sims[0]
    return Simulation(geometry, first.patterns, [np.stack(f, axis=-1) for f in zip(*(s.frames for s in sims))],
                      np.stack([s.full for s in sims], axis=-1), np.stack([s.clean for s in sims], axis=-1), bounces,
                      first.scale, first.rig)


def _light(medium, geometry, patterns, black, *, tol=1e-5, max_bounces=200, n_angles=64, supersample=2):
    """The pattern images (projector black level mixed in) and the full-illumination bounces, model units."""
    full = render_bounces(medium, geometry, bounces=max_bounces, tol=tol, n_angles=n_angles,
                          supersample=supersample).images(medium.sigma_s)
    energy = full.sum(axis=(1, 2))
    if not (np.isfinite(energy).all() and energy[-1] <= 1e-3 * energy.sum()):  # stopped far from converging
        gain = medium.albedo * PlanePhase(medium.g).share
        raise ValueError(f"the plane model's bounces do not converge for this medium (albedo {medium.albedo:.4g} times "
                         f"the in-plane share {PlanePhase(medium.g).share:.3g} of g = {medium.g:g} is {gain:.3g}: above about "
                         "0.68 the paper's phase function gains light at every bounce, docs/model.md); use --model slab")
    lit = np.stack([render_bounces(medium, geometry, bounces=full.shape[0], pattern=p, n_angles=n_angles,
                                   supersample=supersample).total(medium.sigma_s) for p in patterns])
    return (1.0 - black) * lit + black * full.sum(axis=0), full


_TALLY_BYTES = 2**30


def _slab_light(medium, geometry, patterns, black, slab, photons, seed, tol):
    """``_light`` for the tank: one Monte Carlo run tallies every pattern and the full illumination."""
    orders = slab_orders(medium, geometry, slab=slab, tol=tol, most=200)
    # the images need no noise estimate: fewer batches (of 16) where their tallies would pass _TALLY_BYTES
    batch = 8 * geometry.nx * geometry.ny * (len(patterns) + 1) * orders
    runs = render_slab(medium, geometry, slab=slab, bounces=orders, pattern=list(patterns) + [None],
                       photons=photons, seed=_SIMULATION_STREAM + int(seed), batches=int(np.clip(_TALLY_BYTES // batch, 2, 16)))
    full = runs[-1].images(medium.sigma_s)
    lit = np.stack([r.total(medium.sigma_s) for r in runs[:-1]])
    return (1.0 - black) * lit + black * full.sum(axis=0), full


_SIMULATION_STREAM = 1_000_003  # far from the seeds the analysis's models use (0 and 1)
