"""The ``scatterscope`` command line: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np

from . import __version__
from .capture import Capture, CaptureError, read_capture, survey, write_capture
from .medium import Medium
from .patterns import PatternSet
from .simulate import Rig, default_geometry, simulate
from .store import OutputExistsError, output_folder, write_lightfield, write_png, write_tiff, write_toml
from .transport import render_bounces, render_mc

EXAMPLE = "milk"
DEMO_MEDIUM = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3}


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return w, h


def _float(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _parser():
    p = argparse.ArgumentParser(prog="scatterscope", description="Bounce-by-bounce analysis of light scattering in translucent media.")
    p.add_argument("--version", action="version", version=f"scatterscope {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render per-bounce images and light fields of the plane model for a capture's geometry")
    r.add_argument("capture", help="capture folder (with capture.toml)")
    _medium_args(r)
    r.add_argument("--bounces", type=_positive_int, default=8, help="number of bounce images K (default 8)")
    r.add_argument("--method", choices=("solver", "mc"), default="solver", help="deterministic solver (default) or Monte Carlo")
    r.add_argument("--phase", choices=("paper", "flatland"), default="paper", help="in-plane phase function (default: the paper's)")
    r.add_argument("--angles", type=_positive_int, default=64, help="solver: direction bins (default 64)")
    r.add_argument("--supersample", type=_positive_int, default=2, help="solver: grid cells per pixel side (default 2)")
    r.add_argument("--photons", type=_positive_int, default=4_000_000, help="mc: photons (default 4e6)")
    r.add_argument("--seed", type=int, default=0, help="mc: random seed (default 0)")
    r.add_argument("--out", type=Path, help="output folder (default: render-<capture name>)")
    r.add_argument("--force", action="store_true", help="replace an existing output folder")

    pt = sub.add_parser("patterns", help="write the projector's shifted stripe (or sine) patterns as 8-bit PNG")
    pt.add_argument("--width", type=_positive_int, required=True, help="lit stripe width W in projector pixels (period 2W)")
    pt.add_argument("--shifts", type=_positive_int, required=True, help="number of shifted images over one period")
    pt.add_argument("--size", type=_size, default=(1280, 720), help="projector resolution WIDTHxHEIGHT (default 1280x720)")
    pt.add_argument("--orientation", choices=("vertical", "horizontal"), default="vertical")
    pt.add_argument("--kind", choices=("stripes", "sine"), default="stripes")
    pt.add_argument("--out", type=Path, required=True, help="output folder")
    pt.add_argument("--force", action="store_true", help="replace an existing output folder")

    i = sub.add_parser("info", help="check a capture folder and summarise what it holds")
    i.add_argument("capture", help="capture folder (with capture.toml)")

    sm = sub.add_parser("simulate", help="simulate a capture folder (and its truth/) with the plane model and a realistic rig")
    _medium_args(sm)
    _simulate_args(sm)
    sm.add_argument("--out", type=Path, required=True, help="output capture folder")
    sm.add_argument("--force", action="store_true", help="replace an existing output folder")

    d = sub.add_parser("demo", help="render the built-in example and check the solver against the Monte Carlo")
    d.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (default demo-out)")
    d.add_argument("--force", action="store_true", help="replace an existing output folder")
    return p


def _medium_args(p):
    p.add_argument("--sigma-t", type=_float, required=True, help="extinction coefficient (1/mm with camera.pixel_size_mm, else 1/px)")
    p.add_argument("--albedo", type=_float, required=True, help="single-scattering albedo sigma_s / sigma_t, in [0, 1]")
    p.add_argument("--g", type=_float, required=True, help="Henyey-Greenstein mean cosine, in (-1, 1)")


def _simulate_args(p):
    g = p.add_argument_group("capture geometry (default: an 80x60 tank of 0.5 mm pixels lit from the left, like the Mitsuba captures)")
    g.add_argument("--like", type=Path, help="copy geometry, pixel size and patterns from this capture (its capture.toml)")
    g.add_argument("--size", type=_size, default=(80, 60), help="frame WIDTHxHEIGHT in pixels (default 80x60)")
    g.add_argument("--pixel-size", type=_float, default=0.5, help="mm per pixel (default 0.5); 0 for coefficients per pixel")
    g.add_argument("--direction", type=_float, help="ray direction, degrees (0 = +x, 90 = +y; default 0)")
    g.add_argument("--width", type=_float, help="lit stripe width along the entry, px (default 4)")
    g.add_argument("--shifts", type=_positive_int, help="pattern images over one period (default 8)")
    g.add_argument("--kind", choices=("stripes", "sine"), help="pattern kind (default stripes)")
    r = p.add_argument_group("rig (each effect switchable)")
    r.add_argument("--projector-black", type=_float, default=Rig.projector_black, help="light in black stripes, fraction of white (default 0.01)")
    r.add_argument("--blur", type=_float, default=Rig.blur_px, help="projector defocus, Gaussian sigma across the stripes, px (default 0.5)")
    r.add_argument("--peak", type=_float, default=Rig.peak, help="brightest full-illumination pixel, fraction of the camera range (default 0.8; > 1 saturates)")
    r.add_argument("--bits", type=int, choices=(8, 16, 32), default=Rig.bits, help="8- or 16-bit integer, or 32-bit float TIFF (default 16)")
    r.add_argument("--full-well", type=_float, default=Rig.full_well, help="electrons at full range (default 20000)")
    r.add_argument("--read-noise", type=_float, default=Rig.read_noise, help="read noise, electrons rms (default 5)")
    r.add_argument("--camera-black", type=_float, default=Rig.camera_black, help="raw value of a black pixel, DN (default 0)")
    r.add_argument("--no-noise", action="store_true", help="no shot or read noise")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _medium(info, sigma_t, albedo, g):
    try:
        return Medium(sigma_t, albedo, g).scaled(info.to_px(1.0))
    except ValueError as exc:
        raise UsageError(f"bad medium: {exc}") from None


def _render(info, medium, args, out):
    """Render into the folder ``out``; returns a summary dict."""
    geo = info.geometry
    start = time.perf_counter()
    if args.method == "solver":
        b = render_bounces(medium, geo, bounces=args.bounces, phase=args.phase, n_angles=args.angles,
                           supersample=args.supersample, lightfields=True)
        images, noise = b.images(medium.sigma_s), None
        write_lightfield(out / "lightfield.h5", b, medium.sigma_s, unit_scale=info.to_px(1.0),
                         attrs={"unit": info.unit, "method": "solver"})
    else:
        mc = render_mc(medium, geo, bounces=args.bounces, phase=args.phase, photons=args.photons, seed=args.seed)
        images, noise = mc.images, mc.noise()
        for k, err in enumerate(mc.stderr, start=1):
            write_tiff(out / f"bounce_{k}_stderr.tiff", geo.embed(err))
    for k, img in enumerate(images, start=1):
        write_tiff(out / f"bounce_{k}.tiff", geo.embed(img))
    summary = {
        "format": "scatterscope-render/1",
        "capture": str(info.folder),
        "unit": info.unit,
        "medium": {"sigma_t": medium.sigma_t / info.to_px(1.0), "albedo": medium.albedo, "g": medium.g,
                   "sigma_t_per_px": medium.sigma_t, "sigma_s_per_px": medium.sigma_s},
        "method": args.method,
        "phase": args.phase,
        "bounce_sums": [float(v) for v in images.sum(axis=(1, 2))],
        "seconds": round(time.perf_counter() - start, 3),
    }
    if noise is not None:
        summary["mc_relative_noise"] = [float(v) for v in noise]
    (out / "render.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary, images


def cmd_render(args):
    info = read_capture(args.capture, images=False)
    medium = _medium(info, args.sigma_t, args.albedo, args.g)
    out = args.out or Path(f"render-{Path(args.capture).resolve().name}")
    with output_folder(out, force=args.force) as tmp:
        summary, _ = _render(info, medium, args, tmp)
    sums = ", ".join(f"{v:.4g}" for v in summary["bounce_sums"])
    print(f"rendered {args.bounces} bounces ({args.method}, {summary['seconds']} s) into {out}\nbounce sums: {sums}")


def cmd_patterns(args):
    try:
        ps = PatternSet(args.width, args.shifts, args.size, args.orientation, args.kind)
    except ValueError as exc:
        raise UsageError(f"patterns: {exc}") from None
    with output_folder(args.out, force=args.force) as tmp:
        for k, name in enumerate(ps.names()):
            write_png(tmp / name, ps.image(k))
        w, h = ps.size
        write_png(tmp / "white.png", np.full((h, w), 255, np.uint8))
        write_png(tmp / "black.png", np.zeros((h, w), np.uint8))
        write_toml(tmp / "patterns.toml", ps.manifest())
    print(f"wrote {ps.shifts} {ps.kind} patterns (width {ps.width} px, period {ps.period} px, step {ps.step:g} px), "
          f"white.png, black.png and patterns.toml to {args.out}")


def _rig(args):
    try:
        return Rig(args.projector_black, args.blur, args.peak, args.bits, args.full_well, not args.no_noise,
                   0.0 if args.no_noise else args.read_noise, args.camera_black, args.seed)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None


def lab_plan(args, rig):
    """The capture ``simulate`` will write: geometry from ``--like`` or ``--size``, the rig's camera."""
    like = read_capture(args.like, images=False) if args.like else None
    if like is not None and args.direction is not None:
        raise UsageError("simulate: --direction conflicts with --like (the capture fixes the geometry)")
    if args.pixel_size < 0:
        raise UsageError(f"simulate: --pixel-size must be >= 0 mm, got {args.pixel_size}")
    try:
        geometry = like.geometry if like else default_geometry(args.size, args.direction or 0.0)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None
    kind = args.kind or (like.kind if like else "stripes")
    shifts = args.shifts or (len(like.images) if like else 8)
    stem = "stripe" if kind == "stripes" else "sine"
    return Capture(
        args.out, geometry, like.pixel_size_mm if like else (args.pixel_size or None),
        camera_black=rig.camera_black, saturation=None if rig.bits == 32 else rig.range,
        projector_black=rig.projector_black, height_mm=like.height_mm if like else None,
        sheet_mm=like.sheet_mm if like else None, kind=kind,
        width_px=args.width or (like.width_px if like else 4.0),
        images=tuple(args.out / f"{stem}_{k:02d}.tiff" for k in range(shifts)), full=args.out / "full.tiff")


def write_simulation(folder, plan, sim, medium, rig, seconds):
    """The capture folder and its ``truth/``: parameters and true images in DN above black."""
    write_capture(folder, plan, sim.frames, sim.full)
    truth = folder / "truth"
    truth.mkdir()
    for k, image in enumerate(sim.bounces[:6], start=1):
        write_tiff(truth / f"bounce_{k}.tiff", image)
    for name, image in (("single", sim.single), ("multiple", sim.multiple), ("all", sim.bounces.sum(axis=0))):
        write_tiff(truth / f"{name}.tiff", image)
    per_unit = plan.to_px(1.0)
    energy = sim.bounces.sum(axis=(1, 2))
    record = {
        "format": "scatterscope-truth/1", "model": "plane", "phase": "paper", "unit": plan.unit,
        **{name: getattr(medium, name) / per_unit for name in ("sigma_t", "sigma_s", "sigma_a")},
        "albedo": medium.albedo, "g": medium.g,
        **{f"{name}_per_px": getattr(medium, name) for name in ("sigma_t", "sigma_s", "sigma_a")},
        "scale_dn_per_unit_light": sim.scale, "bounces_rendered": int(sim.bounces.shape[0]),
        "energy_per_bounce": [float(e) for e in energy / energy.sum()],
        "rig": {**rig.__dict__},
        "patterns": {"kind": plan.kind, "width_px": plan.width_px, "shift_px": plan.shift_px,
                     "shifts": [p.shift for p in sim.patterns]},
        "truth_files": {"bounce_k.tiff": "light scattered exactly k times (k <= 6), full illumination, noise-free",
                        "single.tiff": "= bounce_1", "multiple.tiff": "all orders >= 2", "all.tiff": "all orders"},
        "seconds": round(seconds, 3),
    }
    (truth / "truth.json").write_text(json.dumps(record, indent=1) + "\n")


def survey_text(cap, sv):
    """The summary ``info`` prints: what the capture holds and what to do about it."""
    geo = cap.geometry
    channels = {1: "grey", 3: "RGB"}[cap.channels]
    lines = [
        f"capture {cap.folder}: {len(cap.images)} {cap.kind} images (width {cap.width_px:g} px, step {cap.shift_px:g} px)"
        + (", full image" if cap.full else ", no full image"),
        f"  frames {cap.shape[1]} x {cap.shape[0]} px, {cap.bit_depth}-bit {cap.dtype.name}, {channels}"
        + (f", {cap.pixel_size_mm:g} mm per pixel" if cap.pixel_size_mm else ", no pixel size (coefficients per pixel)"),
        f"  region {list(geo.region)}, entry {[list(p) for p in geo.entry]}, direction {geo.direction_deg:g} deg, "
        f"beam {geo.beam_width:.4g} px wide over {sv.beam_pixels} pixels",
        f"  camera black level {cap.camera_black:g}, saturation {cap.saturation}, projector black level {cap.projector_black:g}",
    ]
    if cap.height_mm is not None:
        lines.append(f"  medium height {cap.height_mm:g} mm" + (f", light sheet {list(cap.sheet_mm)} mm" if cap.sheet_mm else ""))
    warn = []
    for c in range(cap.channels):
        name = ("", " (R)", " (G)", " (B)")[c + 1 if cap.channels == 3 else 0]
        ratio = "" if sv.mean_over_full is None else f", pattern mean / full {sv.mean_over_full[c]:.3f} (expected {(1 + cap.projector_black) / 2:.3f})"
        lines.append(f"  channel {c}{name}: peak {sv.peak[c]:g}, {sv.dark[c]} dark and {sv.saturated[c]} saturated pixels, "
                     f"stripe contrast {sv.contrast[c]:.3f}{ratio}")
        if sv.saturated[c]:
            warn.append(f"channel {c}: {sv.saturated[c]} pixels saturated; they are masked; lower the exposure to use them")
        if not sv.contrast[c] > 0.1:
            warn.append(f"channel {c}: stripe contrast {sv.contrast[c]:.3f} is low; widen the stripes or refocus the projector")
        if sv.mean_over_full is not None and abs(sv.mean_over_full[c] - (1 + cap.projector_black) / 2) > 0.05:
            warn.append(f"channel {c}: pattern images do not average to half the full image; check the order, exposure or light.black_level")
    return "\n".join(lines + [f"  warning: {w}" for w in warn] + (["  ok: no problems found"] if not warn else []))


def cmd_info(args):
    cap = read_capture(args.capture)
    print(survey_text(cap, survey(cap)))


def cmd_simulate(args):
    rig = _rig(args)
    plan = lab_plan(args, rig)
    medium = _medium(plan, args.sigma_t, args.albedo, args.g)
    try:
        start = time.perf_counter()
        sim = simulate(medium, plan.geometry, width=plan.width_px, shifts=len(plan.images), kind=plan.kind, rig=rig)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None
    with output_folder(args.out, force=args.force) as tmp:
        write_simulation(tmp, plan, sim, medium, rig, seconds=time.perf_counter() - start)
    print(f"simulated {len(sim.frames)} {plan.kind} images ({sim.bounces.shape[0]} bounces, "
          f"scale {sim.scale:.4g} DN per unit light) into {args.out}; truth in {args.out / 'truth'}")


def cmd_demo(args):
    with resources.as_file(resources.files("scatterscope") / "examples" / EXAMPLE) as folder:
        info = read_capture(folder, images=False)
    medium = _medium(info, **DEMO_MEDIUM)
    ns = argparse.Namespace(method="solver", bounces=6, phase="paper", angles=64, supersample=2)
    print(f"scatterscope demo: plane model of a milk-like medium, sigma_t {DEMO_MEDIUM['sigma_t']}/mm, "
          f"albedo {medium.albedo}, g {medium.g}, {info.geometry.nx} x {info.geometry.ny} px")
    with output_folder(args.out, force=args.force) as tmp:
        summary, images = _render(info, medium, ns, tmp)
        mc = render_mc(medium, info.geometry, bounces=6, photons=2_000_000, seed=1)
    total = images.sum()
    print(f"solver: {summary['seconds']} s for 6 bounces (a fresh install compiles first); Monte Carlo check: {mc.seconds:.1f} s, {mc.photons:.0e} photons")
    print(" k   share of I   solver vs MC (rel. L2)   MC noise")
    for k in range(6):
        err = np.linalg.norm(images[k] - mc.images[k]) / np.linalg.norm(mc.images[k])
        print(f" {k + 1}   {images[k].sum() / total:10.3f}   {err:22.4f}   {mc.noise()[k]:8.4f}")
    print(f"wrote bounce_1..6.tiff, lightfield.h5 and render.json to {args.out}")


def main(argv=None):
    args = _parser().parse_args(argv)
    try:
        {"render": cmd_render, "patterns": cmd_patterns, "info": cmd_info, "simulate": cmd_simulate,
         "demo": cmd_demo}[args.command](args)
    except (UsageError, CaptureError, OutputExistsError) as exc:
        print(f"scatterscope: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
