"""The estimate of one channel: the parameters, their covariance and intervals, and how the fit went."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field, replace

import numpy as np

from .parameters import NAMES, PARAMETERS

__all__ = ["Estimate", "Z95"]

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """Medium parameters fitted to one channel (coefficients per ``unit``: 1/px inside the fit).

    ``cov`` is the covariance of ``(sigma_t, sigma_s, g, c, blur)`` (NaN
    where not estimated; ``blur`` is the projector's, px along the entry).
    ``fit_corrected`` makes it the sandwich covariance of the spatially
    correlated residuals (``spatial_covariance``) plus, for a Monte Carlo
    model, its own noise (``model_noise``).

    As lmfit's ``MinimizerResult``: ``method``, ``success`` and ``message``
    (how the fit ended), ``nfev`` (model evaluations), ``ndata`` (data
    points with weight), ``nvarys`` (free parameters, ``c`` and ``blur``
    included when fitted), ``chisqr`` (the weighted sum of squares; the
    weights are ``fit_weights``', relative, so ``redchi`` is near 1 only
    where they are the noise's), ``redchi``, ``var_names``, ``covar``,
    ``correl``, ``at_bounds``, ``fit_report()`` and ``_repr_html_()``.
    ``rms_misfit`` is the RMS of the weighted residual per data point, ``sqrt(chisqr / ndata)``: a
    relative misfit (``result.json``'s ``residual``). ``noise_share`` is, for a Monte Carlo model, the
    largest share of ``J^T J`` that is the model's own noise in any direction (``fit.uncertainty.noise_share``;
    the intervals are taken without it, ``inverse_curvature``), NaN for a deterministic one.

    Attributes
    ----------
    sigma_t, sigma_s : float
        Extinction and scattering coefficients per ``unit``.
    g : float
        HG mean cosine.
    c : float
        Scale from the model's radiance to the capture's values.
    rms_misfit : float
    bounces : int
        Bounces the forward model summed.
    blur : float
        The projector's blur, px along the entry.
    cov : ndarray of shape (5, 5)
    unit : str
        Of the coefficients: "1/px" from the fit, the capture's in a ``Result``.
    method, success, message, nfev, ndata, nvarys, chisqr, noise_share
        How the fit went, as above.
    """

    sigma_t: float
    sigma_s: float
    g: float
    c: float
    rms_misfit: float
    bounces: int
    blur: float = 0.0
    cov: np.ndarray = field(default_factory=lambda: np.full((len(NAMES),) * 2, np.nan))
    unit: str = "1/px"
    method: str = ""
    success: bool = True
    message: str = ""
    nfev: int = 0
    ndata: int = 0
    nvarys: int = 0
    chisqr: float = math.nan
    noise_share: float = math.nan

    def __repr__(self):
        return (f"Estimate(sigma_t={self.sigma_t:.5g} {self.unit}, albedo={self.albedo:.4f}, g={self.g:.4f}, "
                f"c={self.c:.5g}, blur={self.blur:.3g} px, rms_misfit={self.rms_misfit:.3g})")

    def in_unit(self, pixel_size, unit):
        """The estimate with its coefficients (and their covariance) per ``unit``; the blur stays in px.

        Parameters
        ----------
        pixel_size : float
            A pixel's length in the unit's length (mm for 1/mm).
        unit : str
        """
        scale = np.array([1.0 / pixel_size if name in ("sigma_t", "sigma_s") else 1.0 for name in NAMES])
        return replace(self, sigma_t=self.sigma_t / pixel_size, sigma_s=self.sigma_s / pixel_size,
                       cov=self.cov * np.outer(scale, scale), unit=unit)

    @property
    def albedo(self):
        return self.sigma_s / self.sigma_t

    @property
    def sigma_a(self):
        return self.sigma_t - self.sigma_s

    @property
    def reduced_sigma_s(self):
        """The reduced scattering coefficient ``sigma_s (1 - g)``. Where single scattering toward the camera is
        weak (forward, nearly white media) ``sigma_t``, ``sigma_s`` and ``g`` trade along one valley of the misfit,
        and the capture holds this more tightly than ``sigma_t`` (docs/validation.md)."""
        return self.sigma_s * (1.0 - self.g)

    def bounds(self, name):
        """The physical range of a parameter (``sigma_s`` and ``sigma_a`` within ``[0, sigma_t]``).

        Parameters
        ----------
        name : str
            One of ``NAMES``, ``albedo``, ``sigma_a`` or ``reduced_sigma_s``.
        """
        if name == "albedo":
            return (0.0, 1.0)
        if name in ("sigma_s", "sigma_a"):
            return (0.0, self.sigma_t)
        if name == "reduced_sigma_s":
            return (0.0, self.sigma_t * (1.0 - PARAMETERS[NAMES.index("g")].lower))
        p = PARAMETERS[NAMES.index(name)]
        return (p.lower, p.upper)

    def at_bound(self, name, tol=1e-3):
        """Whether the estimate of ``name`` lies on a bound.

        Parameters
        ----------
        name : str
            As for ``bounds``.
        tol : float
            Within this share of the range (of the value, for an unbounded one).
        """
        lo, hi = self.bounds(name)
        value = getattr(self, name)
        span = hi - lo if math.isfinite(hi) else max(abs(value), 1e-300)
        return bool(value - lo <= tol * span or hi - value <= tol * span)

    def interval(self, name):
        """95 % interval of a parameter of ``NAMES``, ``sigma_a``, ``albedo`` or ``reduced_sigma_s`` (delta method),
        within its ``bounds``.

        Parameters
        ----------
        name : str

        An estimate on a bound (``at_bound``) gets the one-sided part inside the range: the delta method's
        symmetric interval would cross the bound.
        """
        lo, hi = self._symmetric(name)
        bottom, top = self.bounds(name)
        return (max(lo, bottom), min(hi, top))

    def _symmetric(self, name):
        grad = np.zeros(len(NAMES))
        if name in NAMES:
            grad[NAMES.index(name)] = 1.0
        elif name == "sigma_a":
            grad[:2] = 1.0, -1.0
        elif name == "reduced_sigma_s":
            grad[1:3] = 1.0 - self.g, -self.sigma_s
        else:
            grad[:2] = -self.sigma_s / self.sigma_t**2, 1.0 / self.sigma_t
        used = grad != 0.0  # a parameter not estimated (NaN in cov) must not spoil the others
        half = Z95 * math.sqrt(max(float(grad[used] @ self.cov[np.ix_(used, used)] @ grad[used]), 0.0))
        value = getattr(self, name)
        return (value - half, value + half)


    @property
    def redchi(self):
        return self.chisqr / max(self.ndata - self.nvarys, 1)

    @property
    def var_names(self):
        """The parameters with a variance, in ``cov``'s order."""
        return tuple(name for name, v in zip(NAMES, np.diag(self.cov)) if np.isfinite(v))

    @property
    def covar(self):
        """The covariance of ``var_names``."""
        used = [NAMES.index(name) for name in self.var_names]
        return self.cov[np.ix_(used, used)]

    @property
    def correl(self):
        """``{name: {other: correlation}}`` over ``var_names``, as lmfit's ``Parameter.correl``."""
        covar, names = self.covar, self.var_names
        sd = np.sqrt(np.maximum(np.diag(covar), 1e-300))
        r = covar / np.outer(sd, sd)
        r = (r + r.T) / 2  # the sandwich's products leave it symmetric only to rounding
        return {a: {b: float(r[i, j]) for j, b in enumerate(names) if j != i} for i, a in enumerate(names)}

    @property
    def at_bounds(self):
        """The fitted parameters (and ``albedo``) whose estimate lies on a bound of its range."""
        fitted = self.var_names + (("albedo",) if "sigma_s" in self.var_names else ())
        return tuple(name for name in fitted if name != "c" and self.at_bound(name))

    def _rows(self):
        """``(name, value, half-width of the 95 % interval or None, unit)``."""
        units = {"sigma_t": self.unit, "sigma_s": self.unit, "sigma_a": self.unit, "reduced_sigma_s": self.unit,
                 "blur": "px"}
        for name in ("sigma_t", "sigma_s", "sigma_a", "reduced_sigma_s", "albedo", "g", "c", "blur"):
            lo, hi = self._symmetric(name)
            half = (hi - lo) / 2 if math.isfinite(hi - lo) else None
            yield name, getattr(self, name), half, units.get(name, "")

    def fit_report(self, min_correl=0.1):
        """The fit's statistics, each parameter with its 95 % interval, and the correlations, as lmfit prints them.

        Parameters
        ----------
        min_correl : float
            Correlations of a smaller magnitude are left out.
        """
        lines = ["[[Fit Statistics]]", f"    # fitting method   = {self.method or 'not recorded'}",
                 f"    # function evals   = {self.nfev}", f"    # data points      = {self.ndata}",
                 f"    # variables        = {self.nvarys}", f"    chi-square         = {self.chisqr:.6g}",
                 f"    reduced chi-square = {self.redchi:.6g}", f"    RMS misfit         = {self.rms_misfit:.4g}",
                 f"    success            = {self.success}" + (f": {self.message}" if self.message else ""),
                 "[[Variables]] (95 % intervals; derived: sigma_a, reduced_sigma_s, albedo)"]
        for name, value, half, unit in self._rows():
            lo, hi = self.interval(name)
            spread = f"+/- {half:.4g} [{lo:.6g}, {hi:.6g}]" if half is not None else "(not estimated)"
            flag = "  at a bound" if name in self.at_bounds else ""
            lines.append(f"    {name + ':':16s} {value:<12.6g} {spread} {unit}".rstrip() + flag)
        pairs = [(a, b, r) for a, row in self.correl.items() for b, r in row.items()
                 if NAMES.index(a) < NAMES.index(b) and abs(r) >= min_correl]
        lines.append(f"[[Correlations]] (unreported correlations are < {min_correl:.3f})")
        lines += [f"    C({a}, {b}) = {r:+.4f}" for a, b, r in sorted(pairs, key=lambda t: -abs(t[2]))]
        return "\n".join(lines)

    def _repr_html_(self):
        rows = "".join(
            f"<tr><td>{name}</td><td>{value:.6g}</td><td>{'' if half is None else f'{half:.3g}'}</td><td>{unit}</td></tr>"
            for name, value, half, unit in self._rows())
        return (f"<table><caption>{html.escape(self.method or 'fit')}: success {self.success}, {self.nfev} evaluations, "
                f"{self.ndata} data points, reduced chi-square {self.redchi:.4g}</caption>"
                f"<tr><th>name</th><th>value</th><th>95 % half-width</th><th>unit</th></tr>{rows}</table>")
