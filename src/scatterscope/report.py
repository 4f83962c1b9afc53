"""What an analysis says: ``result.json`` (format ``scatterscope-result/1``) and the terminal summary."""

from __future__ import annotations

RESULT_FORMAT = "scatterscope-result/1"
PARAMETERS = ("sigma_t", "sigma_s", "sigma_a", "albedo", "g")
_COEFFICIENTS = {"sigma_t", "sigma_s", "sigma_a"}

__all__ = ["RESULT_FORMAT", "result_record", "summary_text"]


def _in_unit(name, value, px_per_unit):
    """A coefficient from 1/px to the result's unit; other parameters unchanged."""
    return value / px_per_unit if name in _COEFFICIENTS else value


def _estimate_record(estimate, px_per_unit, intervals=True):
    out = {name: _in_unit(name, getattr(estimate, name), px_per_unit) for name in PARAMETERS}
    out["c"] = estimate.c
    if intervals:
        out["intervals_95"] = {name: [_in_unit(name, v, px_per_unit) for v in estimate.interval(name)]
                               for name in PARAMETERS + ("c",)}
    out["residual"] = estimate.residual
    return out


def result_record(result, capture_path):
    """The ``result.json`` mapping of a ``Result``."""
    channels = []
    for k, ch in enumerate(result.channels):
        att = ch.attenuation
        channels.append({
            "channel": k,
            **_estimate_record(ch.estimate, result.px_per_unit),
            "bounces": ch.estimate.bounces,
            "projector_blur_px": ch.estimate.blur, "projector_blur_px_interval_95": list(ch.estimate.interval("blur")),
            "residuals": {"fit": ch.estimate.residual, "attenuation": att.residual, "naive": ch.naive.residual},
            "attenuation": {"sigma_t": att.sigma_t / result.px_per_unit,
                            "interval_95": [v / result.px_per_unit for v in att.sigma_t_ci],
                            "c": att.c, "residual": att.residual, "pixels": int(len(att.pixels))},
            "naive": _estimate_record(ch.naive, result.px_per_unit, intervals=False),
            "diagnostics": list(ch.diagnostics),
        })
    return {"format": RESULT_FORMAT, "unit": result.unit, "capture": str(capture_path), "model": "plane",
            "estimator": result.estimator, "channels": channels,
            "seconds": {k: round(v, 3) for k, v in result.seconds.items()}}


def summary_text(record, truth=None):
    """One screen: each channel's corrected and naive estimates, with intervals; ``truth`` adds a column."""
    unit = record["unit"]
    lines = [f"scatterscope analyze: {record['capture']} ({record['estimator']} separation, plane model), "
             f"{sum(record['seconds'].values()):.1f} s"]
    for ch in record["channels"]:
        head = f" channel {ch['channel']}   {'corrected [95 % interval]':34s}  {'naive (paper)':>13s}"
        lines += ["", head + ("   truth" if truth else "")]
        for name in PARAMETERS:
            lo, hi = ch["intervals_95"][name]
            label = f"{name} ({unit})" if name in _COEFFICIENTS else name
            row = f"  {label:14s} {ch[name]:9.4f} [{lo:8.4f}, {hi:8.4f}]        {ch['naive'][name]:9.4f}"
            if truth:
                row += f"   {truth[name]:7.4f}"
            lines.append(row)
        lines.append(f"  projector blur {ch['projector_blur_px']:.2f} px; bounces summed: {ch['bounces']}; residuals: fit {ch['residuals']['fit']:.3g}, "
                     f"Eq. 9 {ch['residuals']['attenuation']:.3g}, naive {ch['residuals']['naive']:.3g}")
        lines += [f"  check: {d}" for d in ch["diagnostics"]]
    return "\n".join(lines)
