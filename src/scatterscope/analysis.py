"""The whole analysis of a capture (paper Fig. 13): separate, fit, decompose, per channel.

``analyze`` takes a ``Capture`` and returns a ``Result``: for each colour
channel the corrected estimate (the forward model of the separation fitted
to it), the paper's naive estimate beside it, the attenuation fit of
Eq. (9), and the decomposition of Eq. (11) into bounce images and light
fields for the fitted medium. Coefficients are 1/px inside the fit; every
coefficient of a ``Result`` is in the capture's unit (1/mm when it gives a
pixel size, else 1/px), which ``Result.unit`` names.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .capture import Capture, read_capture
from .fit import (
    AnalysisError,
    CaptureModel,
    SlabCaptureModel,
    attenuation,
    entry_pixels,
    estimate_blur,
    fit_corrected,
    fit_naive,
    fit_weights,
    landscape,
    separated_components,
)
from .limits import LIMITS, check
from .medium import Medium
from .separate import separate
from .transport import render_bounces
from .transport.slab import Slab, render_slab, slab_orders

__all__ = ["ChannelResult", "Result", "analyze"]


@dataclass(frozen=True, eq=False)
class ChannelResult:
    """One colour channel: estimates, the separation they were fitted to, and the decomposition.

    Attributes
    ----------
    estimate, naive : Estimate
        Corrected (main) and the paper's Eqs. (9)-(10) on the separated images, in the capture's unit.
    attenuation : Attenuation
        Eq. (9) on ``I1``, in the capture's unit.
    single, multiple : ndarray
        The separated ``I1`` and ``IM`` (camera frame, NaN where masked).
    bounces : Bounces or SlabBounces
        The fitted medium rendered under full illumination (the plane model's with light fields).
    diagnostics : list of str
        What was doubtful (empty when all checks passed).
    landscape : (g, sigma_s, misfit)
        The corrected misfit around the estimate (``fit.landscape``), ``sigma_s`` in the capture's unit.
    candidates : (g, S, M)
        For the viewer: candidate ``g`` around the estimate and, for each,
        every bounce's share of the modelled separation
        (``fit.separated_components``), float32 ``(n_g, K, rows, cols)``.
    compared : dict
        ``{model: Estimate}``: the same corrected fit with another forward
        model, for comparison (the plane beside the slab), in the capture's unit.
    weights : (ndarray, ndarray)
        The fit's weights of ``single`` and ``multiple`` (``fit.fit_weights``, with the separation's noise).
    pixel_size : float
        A pixel's length in the unit's length (mm for 1/mm; 1 for 1/px): ``bounces`` and ``candidates``
        are the models', in px.
    """

    estimate: object
    naive: object
    attenuation: object
    single: np.ndarray
    multiple: np.ndarray
    bounces: object
    diagnostics: list
    landscape: tuple
    candidates: tuple = ()
    compared: dict = field(default_factory=dict)
    weights: tuple = ()
    pixel_size: float = 1.0

    def bounce_images(self):
        """Per-bounce images ``c sigma_s^k I_k^(g)`` in the capture's units, (K, rows, cols) (Eq. 11)."""
        e = self.estimate
        return e.c * self.bounces.geometry.embed(self.bounces.images(self.sigma_s_px))

    @property
    def sigma_s_px(self):
        """The estimate's ``sigma_s`` in 1/px, the models' unit."""
        return self.estimate.sigma_s * self.pixel_size

    def in_unit(self, pixel_size, unit):
        """This channel (fitted in 1/px) with its coefficients per ``unit``.

        Parameters
        ----------
        pixel_size, unit
            As ``Estimate.in_unit``'s.
        """
        g, sigma_s, misfit = self.landscape
        return replace(self, estimate=self.estimate.in_unit(pixel_size, unit), naive=self.naive.in_unit(pixel_size, unit),
                       attenuation=self.attenuation.in_unit(pixel_size, unit), landscape=(g, sigma_s / pixel_size, misfit),
                       compared={k: e.in_unit(pixel_size, unit) for k, e in self.compared.items()},
                       pixel_size=float(pixel_size))

    def __repr__(self):
        return f"ChannelResult(estimate={self.estimate!r}, diagnostics={len(self.diagnostics)})"


@dataclass(frozen=True, eq=False)
class Result:
    """The analysis of a capture.

    Attributes
    ----------
    channels : list of ChannelResult
        Coefficients in ``unit``.
    unit : {"1/mm", "1/px"}
        The capture's: 1/mm when it gives a pixel size.
    pixel_size : float
        A pixel's length in the unit's length, mm (camera px for 1/px; more than 1 when binned):
        ``coefficient [1/px] = coefficient [unit] * pixel_size``.
    estimator : str
        The separation estimator used.
    seconds : dict
        Time per stage, s (summed over the channels).
    model : {"plane", "slab"}
    capture : Capture
        What was analysed, on the grid of the result (``Capture.binned`` when binned).
    options : dict
        ``analyze``'s options, its defaults filled in (``result.json``'s ``inputs``).
    """

    channels: list
    unit: str
    pixel_size: float
    estimator: str
    seconds: dict
    model: str = "plane"
    capture: object = None
    options: dict = field(default_factory=dict)

    def save(self, folder, *, report=True, force=False):
        """Write the analysis folder ``scatterscope analyze`` writes, atomically; returns the ``result.json`` mapping.

        Parameters
        ----------
        folder : path-like
            The folder to make: ``result.json``, the separation, the bounce images, the light fields, the viewer's
            data and, with ``report``, ``report.html``, ``viewer.html`` and ``figures/`` (docs/analysis.md).
        report : bool
        force : bool
            Replace ``folder`` if scatterscope wrote it (never anything else, never the capture).
        """
        from .store import output_folder
        from .writers import inputs_record, write_analysis

        with output_folder(folder, force=force, inputs=[self.capture.folder]) as tmp:
            return write_analysis(tmp, self, self.capture, inputs_record(self.capture, self.options), report=report)

    def __repr__(self):
        def channel(e):
            return f"sigma_t={e.sigma_t:.4g} {self.unit}, albedo={e.albedo:.4f}, g={e.g:.4f}"
        return (f"Result({self.model} model, {self.estimator} separation: "
                + "; ".join(channel(ch.estimate) for ch in self.channels) + ")")

    def _names(self):
        return "RGB" if len(self.channels) == 3 else [str(c) for c in range(len(self.channels))]

    def fit_report(self, min_correl=0.1):
        """lmfit's report of each channel's corrected fit (``Estimate.fit_report``), coefficients in ``unit``.

        Parameters
        ----------
        min_correl : float
            Correlations of a smaller magnitude are left out.
        """
        return "\n\n".join(f"[[Channel {name}]] {self.model} model, {self.estimator} separation, {self.unit}\n"
                             + ch.estimate.fit_report(min_correl) for name, ch in zip(self._names(), self.channels))

    def _repr_html_(self):
        head = "".join(f"<th>{name}</th>" for name in self._names())
        rows = ""
        for label, get in ((f"sigma_t ({self.unit})", lambda e: e.sigma_t), ("albedo", lambda e: e.albedo),
                           ("g", lambda e: e.g)):
            cells = ""
            for ch in self.channels:
                name = label.split()[0]
                lo, hi = ch.estimate.interval(name)
                cells += f"<td>{get(ch.estimate):.4g} [{lo:.4g}, {hi:.4g}]</td>"
            rows += f"<tr><td>{label}</td>{cells}</tr>"
        return (f"<table><caption>scatterscope: {self.model} model, {self.estimator} separation, 95 % intervals"
                f"</caption><tr><th></th>{head}</tr>{rows}</table>")


# the corrected fit compares means over blocks of this many px a side (fit.objective.Objective): a render's or a
# camera's noise is heavy-tailed in the dim pixels, and per-pixel weights then favour the low ones
FIT_BLOCK = 4
NOISY_MODEL = 0.75  # the final model's noise share (Estimate.noise_share) past which the analysis says so
SLAB_PHOTONS = (2_000_000, 200_000)  # the slab's final and search models (their Monte Carlo noise: docs/analysis.md)


def _bounce_count(medium, geometry, tol=1e-4):
    """Bounces until one holds at most ``tol`` of the light, for a generous guess of the medium."""
    return render_bounces(medium, geometry, bounces=200, tol=tol, supersample=1, n_angles=32).n_bounces + 2


def _models(model, att, geometry, patterns, estimator, slab):
    """The final and the search model; their ``bounces`` are decided by convergence."""
    if model == "slab":
        count = slab_orders(Medium(att.sigma_t, 0.95, 0.5), geometry, slab=slab)
        return (SlabCaptureModel(geometry, patterns, estimator, count, slab, photons=SLAB_PHOTONS[0]),
                SlabCaptureModel(geometry, patterns, estimator, count, slab, photons=SLAB_PHOTONS[1]))
    count = _bounce_count(Medium(att.sigma_t, 0.95, 0.5), geometry)
    return (CaptureModel(geometry, patterns, estimator, count),
            CaptureModel(geometry, patterns, estimator, count, supersample=1, n_angles=32))


def _decomposition(forward, estimate, geometry, slab):
    """The fitted medium under full illumination: plane ``Bounces`` with light fields, or ``SlabBounces``.

    The slab's images are the final model's paths reweighted to the
    estimate; its light fields (orders 1-4, for the figures) come from a
    smaller run of their own.
    """
    if isinstance(forward, SlabCaptureModel):
        fields = render_slab(Medium(estimate.sigma_t, 1.0, estimate.g), geometry, slab=slab, bounces=5,
                             photons=SLAB_PHOTONS[0] // 2, seed=1, lightfields=4)
        return replace(forward.paths.full_illumination(estimate.sigma_t, estimate.g), unit_lightfields=fields.unit_lightfields,
                       angles=fields.angles)
    return render_bounces(Medium(estimate.sigma_t, estimate.albedo, estimate.g), geometry, bounces=forward.bounces,
                          lightfields=True)


def _quantum(capture):
    """The camera's step in an image of ``capture``: 1 DN for integers, shared by a binned block's pixels."""
    if capture.dtype.kind == "f":
        return 0.0
    return 1.0 if capture.binning is None else 1.0 / capture.binning[0] ** 2


def _channel(single, multiple, variances, samples, geometry, patterns, estimator, blur, quantum, strict, progress,
             model, slab, seconds, compare):
    """One channel's analysis; ``seconds`` gets the time of each stage."""
    diagnostics = []
    clock = [time.perf_counter()]

    def stage(name):
        now = time.perf_counter()
        seconds[name] = seconds.get(name, 0.0) + now - clock[0]
        clock[0] = now

    fit_blur = blur is None
    search_blur = False
    if fit_blur:
        blur = estimate_blur(samples, patterns, geometry, entry_pixels(geometry))
        search_blur = blur is None  # too few shifts per period to see it at the entry: search it with the rest
        blur = blur or 0.0
    att = attenuation(single, geometry, quantum=quantum, strict=strict, diagnostics=diagnostics)
    full, search = _models(model, att, geometry, patterns, estimator, slab)
    stage("attenuation (Eq. 9)")
    progress(0.1, "naive fit (paper Eqs. 9-10)")
    weights = (fit_weights(single, variances[0]), fit_weights(multiple, variances[1]))
    # the slab's naive fit only starts the search: its fewer photons suffice
    naive = fit_naive(single, multiple, att.sigma_t, search if model == "slab" else full, weights)
    stage("naive fit (Eq. 10)")
    progress(0.2, "fitting the modelled separation")
    blocks = dict(weights=weights, variances=variances, block=FIT_BLOCK)
    estimate = fit_corrected(single, multiple, full, naive, blur=blur, fit_blur=fit_blur, search_blur=search_blur,
                             search=search, progress=progress, **blocks)
    if estimate.sigma_s >= 0.999 * estimate.sigma_t:
        diagnostics.append(f"sigma_s reached its bound sigma_t (albedo {estimate.albedo:.4f}): the fit wants a medium that absorbs nothing")
    if estimate.at_bound("g"):
        diagnostics.append(f"g reached its bound ({estimate.g:.3f})")
    if not estimate.success:  # docs/validation.md: such fits' intervals held the truth 68 times in 84
        diagnostics.append(f"the corrected fit did not converge ({estimate.message}): in the coverage studies of "
                           "simulated slab captures the 95 % intervals of such fits held the truth about four times in five")
    if estimate.noise_share > NOISY_MODEL:
        diagnostics.append(f"the slab model's Monte Carlo noise is {estimate.noise_share:.0%} of the fit's curvature in "
                           "one direction: the intervals are widened for it, most along that direction (docs/analysis.md)")
    stage("corrected fit")
    progress(0.85, "mapping the fit landscape")
    grid = landscape(single, multiple, search, estimate, **blocks)
    stage("landscape")
    progress(0.9, "rendering the decomposition")
    bounces = _decomposition(full, estimate, geometry, slab)
    stage("decomposition (Eq. 11)")
    candidates = _candidates(full, search, estimate, grid[0])
    stage("viewer candidates")
    compared = {}
    if model == "slab" and compare:
        progress(0.95, "the plane model's fit, for comparison")
        plane = _models("plane", att, geometry, patterns, estimator, None)[1]  # at the search resolution
        compared["plane"] = fit_corrected(single, multiple, plane, estimate, blur=estimate.blur, fit_blur=False,
                                          **blocks)
        stage("plane model, for comparison")
    return ChannelResult(estimate, naive, att, single, multiple, bounces, diagnostics, grid, candidates, compared,
                         weights)


def _candidates(forward, search, estimate, g_grid, count=5):
    """Every other ``g`` of the landscape with each bounce's separated share: the estimate's on the final model (the
    viewer's fit is the analysis'), the others on the search model, as in the landscape (a tenth of the cost)."""
    g = g_grid[::max(1, (len(g_grid) - 1) // (count - 1))]
    fitted = np.argmin(np.abs(g - estimate.g))
    parts = [separated_components(forward if i == fitted else search, estimate.sigma_t, gi, estimate.blur)
             for i, gi in enumerate(g)]
    return (np.asarray(g, float), np.stack([p[0] for p in parts]).astype(np.float32),
            np.stack([p[1] for p in parts]).astype(np.float32))


def capture_slab(capture, index=1.0, overhead=False):
    """The capture's tank as a ``Slab`` in pixels (surface of refractive ``index``), or ``None`` without
    ``medium.height_mm`` and a pixel size; seen from the camera's centre where ``camera.rectify`` gives it (the board
    at the sheet's middle, the rectified plane), unless ``overhead``."""
    if capture.height_mm is None or capture.pixel_size_mm is None:
        return None
    px = capture.pixel_size_mm
    slab = Slab(capture.height_mm / px, None if capture.sheet_mm is None else tuple(v / px for v in capture.sheet_mm),
                float(index))
    centre = None if capture.rectify is None else capture.rectify.camera_mm
    if centre is None or overhead:
        return slab
    factor, ox, oy = capture.binning or (1, *capture.geometry.region[:2])  # the region's origin on the medium grid
    x, y, above = centre
    camera = ((x / px * factor - ox) / factor, (y / px * factor - oy) / factor, sum(slab.band) / 2 + above / px)
    return replace(slab, camera=camera)


ANALYSIS_PIXELS = 6400  # the fit's cost grows faster than its pixels: a larger region is binned to this many or fewer


def analysis_binning(capture, pixels=ANALYSIS_PIXELS):
    """The binning ``analyze`` chooses for ``capture``: the smallest factor that brings its region to ``pixels`` or
    fewer, as long as the stripes stay 2 px wide or more (the separation resolves them per pixel), and at least the
    factor that keeps it within ``LIMITS["analysis_pixels"]``; 1 when it fits.

    Parameters
    ----------
    capture : Capture
    pixels : int
        The most pixels of the region the fit is given.
    """
    def smallest(most):
        factor = 1
        while (capture.geometry.nx // factor) * (capture.geometry.ny // factor) > most:
            factor += 1
        return factor

    return max(1, min(smallest(pixels), int(capture.width_px // 2)), smallest(LIMITS["analysis_pixels"]))


def options_with_defaults(given):
    """``analyze``'s keyword options with its defaults filled in, so that the same analysis is recorded alike
    (``result.json``'s ``inputs``).

    Raises
    ------
    ValueError
        An option ``analyze`` does not take.
    """
    import inspect

    defaults = {name: p.default for name, p in inspect.signature(analyze).parameters.items()
                if p.kind is p.KEYWORD_ONLY and name != "progress"}
    unknown = set(given) - set(defaults)
    if unknown:
        raise ValueError(f"unknown analysis options {sorted(unknown)}; analyze takes {sorted(defaults)}")
    return {**defaults, **given}


def analyze(capture, *, model="auto", estimator="fit", blur=None, strict=True, progress=None, compare=False,
            refractive_index=1.0, binning=None, overhead=False):
    """Analyse every channel of ``capture`` (paper Sec. 5, with the separation modelled).

    Parameters
    ----------
    capture : Capture or path-like
        A capture, or its folder (read with ``read_capture``).
    model : {"auto", "plane", "slab"}
        The forward model; ``auto`` is the slab when the capture gives
        ``medium.height_mm`` and a pixel size, else the paper's plane.
    estimator : {"fit", "minmax"}
        Separation estimator; ``fit`` has no noise bias, ``minmax`` is the paper's.
    blur : float, optional
        The projector's blur across the stripes (px along the entry), if
        known; by default it is estimated from the capture and fitted.
    strict : bool
        Raise ``AnalysisError`` on a failed check (paper Sec. 7); with
        ``False`` the check is recorded in ``diagnostics`` and the fit goes on.
    progress : callable(fraction, message), optional
    compare : bool
        With the slab model, also fit the paper's plane model (at the
        search resolution) and keep it in ``ChannelResult.compared``; off by
        default (it costs a tenth of the analysis' time or more).
    refractive_index : float
        The slab's liquid under an air surface (``transport.slab.Slab``);
        1, index-matched, by default.
    binning : int, optional
        Average blocks of ``binning`` x ``binning`` pixels before the
        analysis (``Capture.binned``); by default ``analysis_binning``'s
        choice, 1 for a region of ``ANALYSIS_PIXELS`` or fewer. The result is
        on the binned grid (``Result.capture``); its coefficients stay in the
        capture's unit.
    overhead : bool
        With the slab model, view every pixel straight down even where
        ``camera.rectify.camera_mm`` gives the camera's centre (by default
        each pixel is seen along its line toward it: ``capture_slab``).

    Returns
    -------
    Result
    """
    options = options_with_defaults({"model": model, "estimator": estimator, "blur": blur, "strict": strict,
                                     "compare": compare, "refractive_index": refractive_index, "binning": binning,
                                     "overhead": overhead})
    if binning is not None and (isinstance(binning, bool) or not isinstance(binning, int) or binning < 1):
        raise ValueError(f"binning must be a whole number of pixels, 1 or more, got {binning!r}")
    if not isinstance(capture, Capture):
        capture = read_capture(capture)
    if capture.sweep is not None:
        raise AnalysisError("a swept capture holds an inhomogeneous object: separate it (scatterscope separate); "
                            "the analysis fits one homogeneous medium")
    factor = analysis_binning(capture) if binning is None else binning
    try:
        capture = capture.binned(factor)
    except ValueError as exc:
        raise AnalysisError(f"{capture.folder}: {exc}") from None
    check("analysis_pixels", capture.geometry.nx * capture.geometry.ny,
          f"{capture.folder}: the region's pixels after binning by {factor} (--binning)")
    progress = progress or (lambda fraction, message: None)
    slab = capture_slab(capture, refractive_index, overhead)
    if model == "auto":
        model = "plane" if slab is None else "slab"
    if model == "slab" and slab is None:
        raise AnalysisError("the slab model needs medium.height_mm and camera.pixel_size_mm in capture.toml")
    patterns = capture.patterns()
    start = time.perf_counter()
    progress(0.0, "separating")
    near = entry_pixels(capture.geometry)
    samples = []

    def frames():
        for _, image, _ in capture.frames():
            samples.append(image[near])  # (pixels, channels), kept for the blur estimate
            yield image

    sep = separate(frames(), patterns, capture.geometry, projector_black=capture.projector_black, estimator=estimator)
    samples = np.stack(samples)
    seconds = {"separate": time.perf_counter() - start}
    channels = []
    for c in range(capture.channels):

        def report(fraction, message, c=c):
            progress((c + fraction) / capture.channels, f"channel {c}: {message}")

        variances = [None if v is None else v[..., c].astype(float) for v in (sep.single_var, sep.multiple_var)]
        channels.append(_channel(sep.single[..., c].astype(float), sep.multiple[..., c].astype(float), variances,
                                 samples[..., c], capture.geometry, patterns, estimator, blur,
                                 _quantum(capture), strict, report, model, slab, seconds,
                                 compare))
    if capture.binning is not None and capture.width_px < 2.0:
        for ch in channels:  # docs/analysis.md: 1-px binned stripes biased sigma_t and g by 0.4 % and 0.02
            ch.diagnostics.insert(0, f"binned by {factor}, the stripes are {capture.width_px:.2g} px wide: under 2 px the "
                                     "separation blurs them and the estimates may be biased")
    progress(1.0, "done")
    pixel_size = capture.to_px(1.0)
    return Result([ch.in_unit(pixel_size, capture.unit) for ch in channels], capture.unit, pixel_size, estimator, seconds,
                  model, capture, options)
