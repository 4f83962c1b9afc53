"""What an analysis says: ``result.json`` (format ``scatterscope-result/1``) and the terminal summary."""

from __future__ import annotations

import numpy as np

RESULT_FORMAT = "scatterscope-result/1"
INTERVAL_METHOD = ("95 %: delta method on the final Gauss-Newton linearisation; covariance the spatial sandwich "
                   "(Bartlett HAC over 4 x 4-px blocks, Newey-West lag, I1 and IM together), never below the "
                   "independent-residual one, plus the slab model's Monte Carlo noise (jackknife over its batches); "
                   "clipped at the parameters' bounds, which at_bound lists")
PARAMETERS = ("sigma_t", "sigma_s", "sigma_a", "albedo", "g")
_COEFFICIENTS = {"sigma_t", "sigma_s", "sigma_a"}

__all__ = ["RESULT_FORMAT", "result_record", "summary_text", "build_report"]


def _in_unit(name, value, px_per_unit):
    """A coefficient from 1/px to the result's unit; other parameters unchanged."""
    return value / px_per_unit if name in _COEFFICIENTS else value


def _estimate_record(estimate, px_per_unit, intervals=True):
    out = {name: _in_unit(name, getattr(estimate, name), px_per_unit) for name in PARAMETERS}
    out["c"] = estimate.c
    if intervals:
        out["intervals_95"] = {name: [_in_unit(name, v, px_per_unit) for v in estimate.interval(name)]
                               for name in PARAMETERS + ("c",)}
        out["at_bound"] = [name for name in PARAMETERS if estimate.at_bound(name)]
    out["residual"] = estimate.residual
    return out


def result_record(result, capture):
    """The ``result.json`` mapping of a ``Result`` of ``capture``."""
    geo = capture.geometry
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
                            "c": att.c, "residual": att.residual, "pixels": int(len(att.pixels)),
                            "profile": {"distance_px": att.distance.tolist(), "mean_single": att.profile.tolist(),
                                        "pixels": att.count.tolist()}},
            "landscape": {"g": ch.landscape[0].tolist(),
                          "sigma_s": (ch.landscape[1] / result.px_per_unit).tolist(),
                          "relative_misfit": ch.landscape[2].tolist()},
            "naive": _estimate_record(ch.naive, result.px_per_unit, intervals=False),
            "compared": {name: _estimate_record(e, result.px_per_unit) for name, e in ch.compared.items()},
            "diagnostics": list(ch.diagnostics),
        })
    return {"format": RESULT_FORMAT, "unit": result.unit, "capture": str(capture.folder), "model": result.model,
            "estimator": result.estimator, "pixel_size_mm": capture.pixel_size_mm, "interval_method": INTERVAL_METHOD,
            "geometry": {"region": list(geo.region), "entry": [list(p) for p in geo.entry],
                         "direction_deg": geo.direction_deg, "shape": list(geo.shape)},
            "channels": channels,
            "seconds": {k: round(v, 3) for k, v in result.seconds.items()}}


def summary_text(record, truth=None):
    """One screen: each channel's corrected and naive estimates, with intervals; ``truth`` adds a column."""
    unit = record["unit"]
    lines = [f"scatterscope analyze: {record['capture']} ({record['estimator']} separation, {record['model']} model), "
             f"{sum(record['seconds'].values()):.1f} s"]
    for ch in record["channels"]:
        compared = ch.get("compared", {})
        head = f" channel {ch['channel']}   {'corrected [95 % interval]':34s}  {'naive (paper)':>13s}"
        head += "".join(f"  {name + ' model':>11s}" for name in compared)
        lines += ["", head + ("   truth" if truth else "")]
        for name in PARAMETERS:
            lo, hi = ch["intervals_95"][name]
            label = f"{name} ({unit})" if name in _COEFFICIENTS else name
            row = f"  {label:14s} {ch[name]:9.4f} [{lo:8.4f}, {hi:8.4f}]        {ch['naive'][name]:9.4f}"
            row += "".join(f"  {other[name]:11.4f}" for other in compared.values())
            if truth:
                row += f"   {truth[name]:7.4f}"
            lines.append(row)
        res = ch["residuals"]
        lines.append(f"  projector blur {ch['projector_blur_px']:.2f} px; bounces summed: {ch['bounces']}; residuals: "
                     f"fit {res['fit']:.3g}, Eq. 9 {res['attenuation']:.3g}, naive {res['naive']:.3g}")
        lines += [f"  check: {d}" for d in ch["diagnostics"]]
    return "\n".join(lines)


def _figures(folder, record):
    """Every figure of the report for each channel, into ``folder/figures``; returns ``{channel: [(title, stem)]}``."""
    import h5py
    import tifffile

    from . import viz
    from .geometry import Geometry

    geo = Geometry(**{k: (tuple(map(tuple, v)) if k == "entry" else v) for k, v in record["geometry"].items()})
    px = record["pixel_size_mm"] or 1.0
    length = "mm" if record["pixel_size_mm"] else "px"
    out = folder / "figures"
    out.mkdir(exist_ok=True)
    read = lambda name: np.atleast_3d(tifffile.imread(folder / name))  # noqa: E731 (rows, cols, channels)
    captured, single, multiple = read("capture_image.tiff"), read("single.tiff"), read("multiple.tiff")
    made = {}
    for c, ch in enumerate(record["channels"]):
        tag = "" if len(record["channels"]) == 1 else f"_{'RGB'[c]}"
        bounces = np.stack([read(f"bounce_{k}.tiff")[..., c] for k in range(1, ch["bounces"] + 1)])
        stems = []
        viz.plot_separation(captured[..., c], single[..., c], multiple[..., c], out / f"separation{tag}")
        stems.append(("Separation (Fig. 16)", f"separation{tag}"))
        att, prof = ch["attenuation"], ch["attenuation"]["profile"]
        viz.plot_attenuation(np.array(prof["distance_px"]) * px, prof["mean_single"], att["sigma_t"],
                             att["c"], att["interval_95"], out / f"attenuation{tag}", length)
        stems.append(("Attenuation along the rays (Fig. 17)", f"attenuation{tag}"))
        d, profiles = viz.bounce_profiles(bounces, geo)
        viz.plot_bounce_profiles(d * px, profiles, out / f"bounce_profiles{tag}", length)
        stems.append(("Per-bounce profiles (Fig. 18)", f"bounce_profiles{tag}"))
        name = folder / ("lightfield.h5" if len(record["channels"]) == 1 else f"lightfield{tag}.h5")
        if name.is_file():
            with h5py.File(name) as f:
                viz.plot_lightfields(f["images"][:], f["L"][:], f["theta"][:], out / f"lightfields{tag}")
            stems.append(("Per-bounce light fields (Figs. 19-20)", f"lightfields{tag}"))
        land = ch["landscape"]
        viz.plot_landscape(land["g"], land["sigma_s"], np.array(land["relative_misfit"]), (ch["g"], ch["sigma_s"]),
                           out / f"landscape{tag}", record["unit"])
        stems.append(("Fit landscape of Eq. (10)", f"landscape{tag}"))
        made[c] = stems
    return made


def build_report(folder):
    """Write ``report.html`` (self-contained: figures embedded, no network), ``figures/`` and, from
    ``viewer.h5``, ``viewer.html`` for a result folder."""
    import base64
    import html
    import json

    from .viewer import build_viewer

    record = json.loads((folder / "result.json").read_text())
    made = _figures(folder, record)
    viewer = ""
    if (folder / "viewer.h5").is_file():
        size = build_viewer(folder)
        viewer = (f" The interactive <a href='viewer.html'>viewer</a> ({size / 1e6:.1f} MB) recombines the bounces "
                  "for any sigma_s and shows their angular distributions.")
    parts = [f"<h1>scatterscope analysis</h1><p>{html.escape(record['capture'])} &mdash; {record['estimator']} "
             f"separation, {record['model']} model, coefficients in {record['unit']}.{viewer}</p>"]
    for c, ch in enumerate(record["channels"]):
        compared = ch.get("compared", {})
        others = "".join(f"<th>{html.escape(m)} model [95 % interval]</th>" for m in compared)
        rows = "".join(
            f"<tr><td>{name}</td><td>{ch[name]:.4f}</td><td>[{ch['intervals_95'][name][0]:.4f}, "
            f"{ch['intervals_95'][name][1]:.4f}]</td><td>{ch['naive'][name]:.4f}</td>"
            + "".join(f"<td>{o[name]:.4f} [{o['intervals_95'][name][0]:.4f}, {o['intervals_95'][name][1]:.4f}]</td>"
                      for o in compared.values()) + "</tr>" for name in PARAMETERS)
        checks = "".join(f"<li>{html.escape(d)}</li>" for d in ch["diagnostics"]) or "<li>all checks passed</li>"
        parts.append(f"<h2>Channel {c}</h2><table><tr><th>parameter</th><th>{record['model']} model</th><th>95 % interval</th>"
                     f"<th>naive (paper)</th>{others}</tr>{rows}</table><p>projector blur {ch['projector_blur_px']:.2f} px; "
                     f"{ch['bounces']} bounces summed; residuals: fit {ch['residuals']['fit']:.3g}, Eq. 9 "
                     f"{ch['residuals']['attenuation']:.3g}.</p><h3>Diagnostics</h3><ul>{checks}</ul>")
        for title, stem in made[c]:
            data = base64.b64encode((folder / "figures" / f"{stem}.png").read_bytes()).decode()
            parts.append(f"<figure><img alt='{html.escape(title)}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{html.escape(title)}</figcaption></figure>")
    timing = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.2f} s</td></tr>" for k, v in record["seconds"].items())
    parts.append(f"<h2>Time per stage</h2><table>{timing}</table>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:4px 10px;text-align:right}img{max-width:100%}"
             "figcaption{font-size:90%;color:#555}")
    (folder / "report.html").write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>scatterscope report"
                                        f"</title><style>{style}</style></head><body>{''.join(parts)}</body></html>\n")
