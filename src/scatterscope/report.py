"""What an analysis says: ``result.json`` (format ``scatterscope-result/1``) and the terminal summary."""

from __future__ import annotations

import time

import numpy as np

RESULT_FORMAT = "scatterscope-result/1"
INTERVAL_METHOD = ("95 %: delta method on the final Gauss-Newton linearisation (for the slab, at its last anchor, "
                   "its steps from two independent halves of the photons, and its curvature their cross product, "
                   "without the model's noise); covariance the spatial sandwich "
                   "(Bartlett HAC over 4 x 4-px blocks, Newey-West lag, I1 and IM together; for the slab the "
                   "halves' residuals crossed, so the model's noise is not in it), never below the "
                   "independent-residual one, plus the slab model's Monte Carlo noise (jackknife over its batches, "
                   "which also weigh the blocks); clipped at the parameters' bounds, which at_bound lists")
NO_COMPARISON = "the plane model's fit beside the slab's was not asked for (analyze --compare)"
PARAMETERS = ("sigma_t", "sigma_s", "sigma_a", "reduced_sigma_s", "albedo", "g")
_COEFFICIENTS = {"sigma_t", "sigma_s", "sigma_a", "reduced_sigma_s"}

__all__ = ["RESULT_FORMAT", "result_record", "presets_record", "summary_text", "build_report"]


def recorded(channel):
    """The ``PARAMETERS`` a channel of ``result.json`` holds (one written before ``reduced_sigma_s`` lacks it)."""
    return [name for name in PARAMETERS if name in channel]


def _estimate_record(estimate, intervals=True):
    out = {name: getattr(estimate, name) for name in PARAMETERS}
    out["c"] = estimate.c
    if intervals:
        out["intervals_95"] = {name: list(estimate.interval(name)) for name in PARAMETERS + ("c",)}
        out["at_bound"] = [name for name in PARAMETERS if estimate.at_bound(name)]
        out["fit"] = {"method": estimate.method, "success": estimate.success, "message": estimate.message,
                      "nfev": estimate.nfev, "ndata": estimate.ndata, "nvarys": estimate.nvarys,
                      "chisqr": estimate.chisqr, "redchi": estimate.redchi, "noise_share": _finite(estimate.noise_share),
                      "correlation": estimate.correl}
    out["residual"] = estimate.rms_misfit
    return out


def _finite(value):
    """``value``, or ``None`` (JSON's null) where it is NaN."""
    return None if np.isnan(value) else value


def presets_record(channels, unit):
    """The presets nearest the measured medium (``media.nearest``), ``None`` unless the unit is 1/mm."""
    from .media import JENSEN, NEAR, SCALES, nearest

    if unit != "1/mm":
        return None
    found = nearest([ch["sigma_t"] for ch in channels], [ch["albedo"] for ch in channels], [ch["g"] for ch in channels])
    near = [m for m in found if m.distance <= NEAR]
    weak = " (reduced scattering only: matched on the reduced albedo and colour, not g)" if near and near[0].source == JENSEN else ""
    verdict = (f"nearest: {near[0].name} at concentration {near[0].concentration:.3g} (distance {near[0].distance:.2f}){weak}"
               if near else f"no preset is near (the nearest, {found[0].name}, is at distance {found[0].distance:.2f} > {NEAR:g})")
    return {"method": (f"RMS of the differences in albedo (over {SCALES['albedo']:g}) and g (over {SCALES['g']:g}) per channel "
                       f"and in the log ratios of sigma_t of R and B to G (over {SCALES['ratio']:g}); reduced-only presets "
                       f"compare the reduced albedo; a grey capture is compared with the G channel; near: <= {NEAR:g}; "
                       "concentration: the geometric mean of the ratios of sigma_t"),
            "nearest": [{"name": m.name, "source": m.source, "distance": m.distance, "concentration": m.concentration,
                         "near": m.distance <= NEAR} for m in found],
            "verdict": verdict}


def _single_share(channel, geometry):
    """Single scattering's share of the separated light over the beam, ``I1 / (I1 + IM)`` (paper Fig. 21: small when dense)."""
    beam = geometry.beam_mask()
    single, multiple = np.nansum(channel.single[beam]), np.nansum(channel.multiple[beam])
    return float(single / (single + multiple)) if single + multiple > 0 else 0.0


def result_record(result, capture):
    """The ``result.json`` mapping of a ``Result`` of ``capture``."""
    geo = capture.geometry
    channels = []
    for k, ch in enumerate(result.channels):
        att = ch.attenuation
        channels.append({
            "channel": k,
            **_estimate_record(ch.estimate),
            "bounces": ch.estimate.bounces,
            "projector_blur_px": ch.estimate.blur, "projector_blur_px_interval_95": list(ch.estimate.interval("blur")),
            "residuals": {"fit": ch.estimate.rms_misfit, "attenuation": att.relative_misfit, "naive": ch.naive.rms_misfit},
            "attenuation": {"sigma_t": att.sigma_t, "interval_95": list(att.sigma_t_ci),
                            "c": att.c, "residual": att.relative_misfit, "pixels": int(len(att.pixels)),
                            "profile": {"distance_px": att.distance.tolist(), "mean_single": att.profile.tolist(),
                                        "pixels": att.count.tolist()}},
            "landscape": {"g": ch.landscape[0].tolist(),
                          "sigma_s": ch.landscape[1].tolist(),
                          "relative_misfit": ch.landscape[2].tolist()},
            "naive": _estimate_record(ch.naive, intervals=False),
            "compared": {name: _estimate_record(e) for name, e in ch.compared.items()},
            "single_share": _single_share(ch, geo),
            "diagnostics": list(ch.diagnostics),
        })
    return {"format": RESULT_FORMAT, "unit": result.unit, "capture": str(capture.folder), "model": result.model,
            "estimator": result.estimator, "pixel_size_mm": capture.pixel_size_mm, "interval_method": INTERVAL_METHOD,
            "geometry": {"region": list(geo.region), "entry": [list(p) for p in geo.entry],
                         "direction_deg": geo.direction_deg, "shape": list(geo.shape)},
            "grid": grid_record(capture), "camera": camera_record(result, capture),
            "channels": channels, "presets": presets_record(channels, result.unit),
            "seconds": {k: round(v, 3) for k, v in result.seconds.items()}}


def centre_text(centre_mm):
    """The camera's centre ``(x, y, height)`` (mm) as the summaries print it."""
    return "the camera's centre at {:g}, {:g} mm on the grid, {:g} mm above the board".format(*centre_mm)


def camera_record(result, capture):
    """``result.json``'s ``camera``: its centre from ``camera.rectify.camera_mm`` (mm from the medium grid's origin,
    and above the board; ``None`` where the capture gives none) and whether the model saw each pixel along its line
    toward it (the slab model, unless ``overhead``) or straight down."""
    centre = None if capture.rectify is None else capture.rectify.camera_mm
    seen = result.model == "slab" and centre is not None and not result.options.get("overhead", False)
    return {"centre_mm": None if centre is None else list(centre),
            "model_views": "along its line toward the centre" if seen else "straight down"}


def grid_record(capture):
    """The grid the result is on (``result.json``'s ``grid``): ``geometry`` and every image, blur and distance in px
    are on it. It is the capture's medium grid (``medium_shape``) binned by ``binning`` over ``window`` (in the medium
    grid's px), each pixel ``pixel_size`` long (mm, or camera px without a pixel size); the stripes are
    ``stripe_width_px`` of its px wide."""
    if capture.binning is None:
        factor, medium = 1, capture.shape
    else:
        factor, medium = capture.binning[0], capture.rectify.shape if capture.rectify is not None else capture.raw_shape
    return {"binning": factor, "pixel_size": capture.pixel_length, "window": list(capture.window),
            "medium_shape": list(medium), "stripe_width_px": capture.width_px}


def summary_text(record, truth=None):
    """One screen: each channel's corrected and naive estimates, with intervals; ``truth`` adds a column."""
    unit = record["unit"]
    lines = [f"scatterscope analyze: {record['capture']} ({record['estimator']} separation, {record['model']} model), "
             f"{sum(record['seconds'].values()):.1f} s"]
    grid = record["grid"]
    if grid["binning"] > 1:
        size = f"{grid['pixel_size']:g} mm" if record["pixel_size_mm"] else f"{grid['pixel_size']} camera px"
        lines.append(f"binned {grid['binning']} x {grid['binning']} before the analysis: {record['geometry']['shape'][1]} x "
                     f"{record['geometry']['shape'][0]} px of {size} (--binning 1 keeps every pixel)")
    camera = record.get("camera", {})
    if camera.get("centre_mm"):
        lines.append(f"{centre_text(camera['centre_mm'])}: the model viewed every pixel {camera['model_views']}")
    for ch in record["channels"]:
        compared = ch.get("compared", {})
        head = f" channel {ch['channel']}{'':11s}{'corrected [95 % interval]':34s}  {'naive (paper)':>13s}"
        head += "".join(f"  {name + ' model':>11s}" for name in compared)
        lines += ["", head + ("   truth" if truth else "")]
        for name in recorded(ch):
            lo, hi = ch["intervals_95"][name]
            label = f"{name} ({unit})" if name in _COEFFICIENTS else name
            row = f"  {label:22s} {ch[name]:9.4f} [{lo:8.4f}, {hi:8.4f}]        {ch['naive'][name]:9.4f}"
            row += "".join(f"  {other[name]:11.4f}" for other in compared.values())
            if truth:
                row += f"   {truth[name]:7.4f}"
            lines.append(row)
        res = ch["residuals"]
        if record["model"] == "slab" and not compared:
            lines.append(f"  {NO_COMPARISON}")
        lines.append(f"  projector blur {ch['projector_blur_px']:.2f} px; bounces summed: {ch['bounces']}; residuals: "
                     f"fit {res['fit']:.3g}, Eq. 9 {res['attenuation']:.3g}, naive {res['naive']:.3g}")
        lines += [f"  check: {d}" for d in ch["diagnostics"]]
    if record.get("presets"):
        lines += ["", f"media presets: {record['presets']['verdict']}"]
    return "\n".join(lines)


def _figures(folder, record, draw=None):
    """Every figure of the report for each channel, into ``folder/figures``; returns ``{channel: [(title, stem)]}``.

    ``draw(jobs)`` runs the figures, each a callable; by default one after another, here.
    """
    import functools

    import h5py
    import tifffile

    from . import viz
    from .geometry import Geometry

    geo = Geometry(**{k: (tuple(map(tuple, v)) if k == "entry" else v) for k, v in record["geometry"].items()})
    px = record["grid"]["pixel_size"]
    length = "mm" if record["pixel_size_mm"] else "px"
    out = folder / "figures"
    out.mkdir(exist_ok=True)
    read = lambda name: np.atleast_3d(tifffile.imread(folder / name))  # noqa: E731 (rows, cols, channels)
    captured, single, multiple = read("capture_image.tiff"), read("single.tiff"), read("multiple.tiff")
    made, jobs = {}, []

    def add(title, stem, plot, *before, after=()):  # the plot's arguments before its stem and after it
        stems.append((title, stem))
        jobs.append(functools.partial(plot, *before, out / stem, *after))

    for c, ch in enumerate(record["channels"]):
        tag = "" if len(record["channels"]) == 1 else f"_{'RGB'[c]}"
        bounces = np.stack([read(f"bounce_{k}.tiff")[..., c] for k in range(1, ch["bounces"] + 1)])
        stems = made[c] = []
        add("Separation (Fig. 16)", f"separation{tag}", viz.plot_separation, captured[..., c], single[..., c],
            multiple[..., c])
        att, prof = ch["attenuation"], ch["attenuation"]["profile"]
        add("Attenuation along the rays (Fig. 17)", f"attenuation{tag}", viz.plot_attenuation,
            np.array(prof["distance_px"]) * px, prof["mean_single"], att["sigma_t"], att["c"], att["interval_95"],
            after=(length,))
        d, profiles = viz.bounce_profiles(bounces, geo)
        add("Per-bounce profiles (Fig. 18)", f"bounce_profiles{tag}", viz.plot_bounce_profiles, d * px, profiles,
            after=(length,))
        name = folder / ("lightfield.h5" if len(record["channels"]) == 1 else f"lightfield{tag}.h5")
        if name.is_file():
            with h5py.File(name) as f:
                fields = f["images"][:], f["L"][:], f["theta"][:]
            add("Per-bounce light fields (Figs. 19-20)", f"lightfields{tag}", viz.plot_lightfields, *fields)
        land = ch["landscape"]
        add("Fit landscape of Eq. (10)", f"landscape{tag}", viz.plot_landscape, land["g"], land["sigma_s"],
            np.array(land["relative_misfit"]), (ch["g"], ch["sigma_s"]), after=(record["unit"],))
    (draw or _one_by_one)(jobs)
    return made


def _one_by_one(jobs):
    for job in jobs:
        job()


def _beside_a_fork(jobs, beside=()):
    """Run ``jobs``, every other one in a forked process while this one runs the rest and then ``beside``; one by one
    where there is no ``fork`` (not Linux).

    Matplotlib holds the GIL while it draws, so threads gain nothing; the output stage runs on one core (milk-a:
    1.0 of 2 cores over its 3.5-3.8 s, the figures 2.4-3.2 s of it). The child inherits pyplot, imported first,
    and the data; it only draws and leaves by ``os._exit``, so it never unwinds this process's stack (its clean-up
    of the output folder). Should it fail, or draw on ``CHILD_PATIENCE`` (at least; ten times this process's share)
    after this one is done, its figures are drawn again here, where the error, if any, is raised; should this
    process fail or be interrupted, the child is killed first. (Python 3.12 and later warn, as a
    ``DeprecationWarning``, of a fork beside threads: here the compiled kernels' idle workers, which the child
    never calls.)
    """
    import os
    import signal
    import sys

    child = _forked() if len(jobs) > 1 and sys.platform.startswith("linux") else None
    if child is None:
        _one_by_one([*jobs, *beside])
        return
    if child == 0:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        code = 1
        try:
            _one_by_one(jobs[0::2])
            code = 0
        finally:
            os._exit(code)
    try:
        start = time.perf_counter()
        _one_by_one([*jobs[1::2], *beside])
        done = _waited(child, time.perf_counter() + max(CHILD_PATIENCE, 10.0 * (time.perf_counter() - start)))
    except BaseException:
        _reap(child)
        raise
    if not done:
        _one_by_one(jobs[0::2])


def _forked():
    """``os.fork()`` with pyplot imported first (the child inherits it); ``None`` where it is refused (no memory or
    processes to spare, as under strict overcommit)."""
    import os

    from .viz import _pyplot

    _pyplot()
    try:
        return os.fork()
    except OSError:
        return None


CHILD_PATIENCE = 30.0  # s past this process's own share: a child still drawing then is ended and its figures drawn here


def _waited(child, deadline):
    """Whether ``child`` ended well by ``deadline`` (``time.perf_counter``); one still running then is killed."""
    import os

    while time.perf_counter() < deadline:
        pid, status = os.waitpid(child, os.WNOHANG)
        if pid:
            return status == 0
        time.sleep(0.005)
    _reap(child)
    return False


def _reap(child):
    import contextlib
    import os
    import signal

    with contextlib.suppress(ProcessLookupError, ChildProcessError):
        os.kill(child, signal.SIGKILL)
        os.waitpid(child, 0)


def build_report(folder):
    """Write ``report.html`` (self-contained: figures embedded, no network), ``figures/`` and, from
    ``viewer.h5``, ``viewer.html`` for a result folder."""
    import base64
    import html
    import json

    from .viewer import build_viewer

    record = json.loads((folder / "result.json").read_text())
    sizes = []
    beside = [lambda: sizes.append(build_viewer(folder))] if (folder / "viewer.h5").is_file() else []
    made = _figures(folder, record, draw=lambda jobs: _beside_a_fork(jobs, beside))
    viewer = ""
    if sizes:
        viewer = (f" The interactive <a href='viewer.html'>viewer</a> ({sizes[0] / 1e6:.1f} MB) recombines the bounces "
                  "for any sigma_s and shows their angular distributions.")
    parts = [f"<h1>scatterscope analysis</h1><p>{html.escape(record['capture'])} &mdash; {record['estimator']} "
             f"separation, {record['model']} model, coefficients in {record['unit']}.{viewer}</p>"
             + (f"<p>Intervals: {html.escape(record['interval_method'])}.</p>" if "interval_method" in record else "")]
    for c, ch in enumerate(record["channels"]):
        compared = ch.get("compared", {})
        others = "".join(f"<th>{html.escape(m)} model [95 % interval]</th>" for m in compared)
        rows = "".join(
            f"<tr><td>{name}</td><td>{ch[name]:.4f}</td><td>[{ch['intervals_95'][name][0]:.4f}, "
            f"{ch['intervals_95'][name][1]:.4f}]</td><td>{ch['naive'][name]:.4f}</td>"
            + "".join(f"<td>{o[name]:.4f} [{o['intervals_95'][name][0]:.4f}, {o['intervals_95'][name][1]:.4f}]</td>"
                      for o in compared.values()) + "</tr>" for name in recorded(ch))
        checks = "".join(f"<li>{html.escape(d)}</li>" for d in ch["diagnostics"]) or "<li>all checks passed</li>"
        if record["model"] == "slab" and not compared:
            checks += f"<li>{NO_COMPARISON}</li>"
        parts.append(f"<h2>Channel {c}</h2><table><tr><th>parameter</th><th>{record['model']} model</th><th>95 % interval</th>"
                     f"<th>naive (paper)</th>{others}</tr>{rows}</table><p>projector blur {ch['projector_blur_px']:.2f} px; "
                     f"{ch['bounces']} bounces summed; residuals: fit {ch['residuals']['fit']:.3g}, Eq. 9 "
                     f"{ch['residuals']['attenuation']:.3g}.</p><h3>Diagnostics</h3><ul>{checks}</ul>")
        for title, stem in made[c]:
            data = base64.b64encode((folder / "figures" / f"{stem}.png").read_bytes()).decode()
            parts.append(f"<figure><img alt='{html.escape(title)}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{html.escape(title)}</figcaption></figure>")
    if record.get("presets"):
        rows = "".join(f"<tr><td>{html.escape(m['name'])}</td><td>{m['distance']:.2f}</td><td>{m['concentration']:.3g}</td>"
                       f"<td>{html.escape(m['source'].split(',')[0])}</td></tr>" for m in record["presets"]["nearest"])
        parts.append(f"<h2>Nearest published media</h2><p>{html.escape(record['presets']['verdict'])}. Distance: "
                     f"{html.escape(record['presets']['method'])}.</p><table><tr><th>preset</th><th>distance</th>"
                     f"<th>concentration</th><th>source</th></tr>{rows}</table>")
    timing = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.2f} s</td></tr>" for k, v in record["seconds"].items())
    parts.append(f"<h2>Time per stage</h2><table>{timing}</table>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:4px 10px;text-align:right}img{max-width:100%}"
             "figcaption{font-size:90%;color:#555}")
    (folder / "report.html").write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>scatterscope report"
                                        f"</title><style>{style}</style></head><body>{''.join(parts)}</body></html>\n")


DILUTION_FORMAT = "scatterscope-dilution/1"


def _line_record(line, name, intercept=None):
    out = {name: line.slope, f"{name}_interval_95": list(line.slope_interval), "chi2": line.chi2, "dof": line.dof}
    if intercept:
        out.update({intercept: line.intercept, f"{intercept}_interval_95": list(line.intercept_interval)})
    return out


def dilution_record(series, captures):
    """The ``dilution.json`` mapping of ``dilution.fit_series``'s ``series``; ``captures`` lists each capture given
    (``name``, ``concentration``, ``status``, ``message``)."""
    from . import dilution

    names = ["R", "G", "B"] if len(series) == 3 else ["grey"]
    channels = []
    for name, s in zip(names, series):
        channels.append({
            "channel": name,
            "scattering": _line_record(s.scattering, "sigma_s0"),
            "absorption": _line_record(s.absorption, "sigma_a0", intercept="sigma_a_water"),
            "g": {"mean": s.g_mean, "interval_95": list(s.g_interval), "p_value": s.g_p_value, "constant": s.g_constant},
            "undiluted": {k: list(v) if isinstance(v, tuple) else v for k, v in s.undiluted.items()},
            "points": {"concentration": s.concentrations.tolist(), "sigma_s": s.sigma_s.tolist(),
                       "sigma_a": s.sigma_a.tolist(), "g": s.g.tolist(), "single_share": s.single_share.tolist()},
            "single_not_dominant_at": s.dominated.tolist(),
        })
    return {"format": DILUTION_FORMAT, "unit": "1/mm", "method": " ".join(dilution.__doc__.split("\n\n", 1)[1].split()),
            "single_dominates_above": dilution.DOMINANT, "captures": captures, "channels": channels}


def dilution_text(record):
    """The terminal summary of a dilution series."""
    lines = [f"scatterscope dilution: {len(record['captures'])} captures, coefficients in 1/mm (95 % intervals)"]
    for cap in record["captures"]:
        if cap["status"] != "analysed":
            lines.append(f"  c = {cap['concentration']:g}: {cap['name']} left out: {cap['message']}")
    for ch in record["channels"]:
        sc, ab, g, un = ch["scattering"], ch["absorption"], ch["g"], ch["undiluted"]
        lines += [f" channel {ch['channel']}",
                  f"  sigma_s0 {sc['sigma_s0']:.5g} [{sc['sigma_s0_interval_95'][0]:.5g}, {sc['sigma_s0_interval_95'][1]:.5g}]"
                  f"  sigma_a0 {ab['sigma_a0']:.5g} [{ab['sigma_a0_interval_95'][0]:.5g}, {ab['sigma_a0_interval_95'][1]:.5g}]"
                  f"  water sigma_a {ab['sigma_a_water']:.3g} [{ab['sigma_a_water_interval_95'][0]:.3g}, "
                  f"{ab['sigma_a_water_interval_95'][1]:.3g}]",
                  f"  g {g['mean']:.4f} [{g['interval_95'][0]:.4f}, {g['interval_95'][1]:.4f}], "
                  + ("constant" if g["constant"] else "NOT constant") + f" (p = {g['p_value']:.2g})",
                  f"  undiluted: sigma_t {un['sigma_t']:.5g}, albedo {un['albedo']:.4f}, g {un['g']:.4f}"]
        if ch["single_not_dominant_at"]:
            lines.append(f"  single scattering no longer dominates at c = {', '.join(f'{c:g}' for c in ch['single_not_dominant_at'])}")
    return "\n".join(lines)


def build_dilution_report(folder, series):
    """``report.html`` and ``figures/dilution.png/.svg`` of a dilution folder (its ``dilution.json`` written)."""
    import base64
    import html
    import json

    from . import viz

    record = json.loads((folder / "dilution.json").read_text())
    (folder / "figures").mkdir(exist_ok=True)
    viz.plot_dilution(series, [ch["channel"] for ch in record["channels"]], folder / "figures" / "dilution")
    data = base64.b64encode((folder / "figures" / "dilution.png").read_bytes()).decode()
    rows = "".join(f"<tr><td>{html.escape(c['name'])}</td><td>{c['concentration']:g}</td><td>{html.escape(c['status'])}</td>"
                   f"<td>{html.escape(c.get('message') or '')}</td></tr>" for c in record["captures"])
    body = (f"<h1>scatterscope dilution series</h1><p>{html.escape(record['method'])}</p>"
            f"<table><tr><th>capture</th><th>concentration</th><th>status</th><th>note</th></tr>{rows}</table>"
            f"<pre>{html.escape(dilution_text(record))}</pre>"
            f"<figure><img alt='coefficients against concentration' src='data:image/png;base64,{data}'>"
            "<figcaption>Each coefficient against the concentration, with the fitted lines; open points: single "
            "scattering no longer dominates there.</figcaption></figure>")
    (folder / "report.html").write_text("<!DOCTYPE html><html><head><meta charset='utf-8'><title>scatterscope dilution"
                                        f"</title></head><body>{body}</body></html>\n")
