"""The ``scatterscope`` command line: a thin layer over the library; errors are one line, exit code 2."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from .. import __version__
from ..analysis import capture_slab
from ..batch import BatchError
from ..capture import CaptureError, read_capture
from ..fit import AnalysisError
from ..limits import LIMITS, LimitError
from ..patterns import PatternSet
from ..report import summary_text
from ..store import OutputError, check_output, completed, output_folder, write_lightfield, write_png, write_tiff, write_toml
from ..transport import render_bounces, render_mc
from ..transport.slab import render_slab
from . import analysis, batch, dilution, info, lab, media, rig, separation
from ._args import UsageError, count, index_arg, medium_args, medium_in_px, size

DEMO_MEDIUM = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3}


class _Parser(argparse.ArgumentParser):
    """Argument errors as one line naming the option (``UsageError``), not a usage block."""

    def error(self, message):
        raise UsageError(f"{self.prog.removeprefix('scatterscope').strip() or 'scatterscope'}: {message}")


def _parser():
    p = _Parser(prog="scatterscope", description="Bounce-by-bounce analysis of light scattering in translucent media.")
    p.add_argument("--version", action="version", version=f"scatterscope {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render per-bounce images and light fields of the plane model for a capture's geometry")
    r.add_argument("capture", help="capture folder (with capture.toml)")
    medium_args(r)
    r.add_argument("--bounces", type=count("bounces"), default=8,
                   help=f"number of bounce images K (default 8, at most {LIMITS['bounces']})")
    r.add_argument("--model", choices=("plane", "slab"), default="plane",
                   help="the paper's plane model (default) or the finite-height slab (needs medium.height_mm; Monte Carlo)")
    r.add_argument("--method", choices=("solver", "mc"), default="solver",
                   help="plane model: deterministic solver (default) or Monte Carlo")
    index_arg(r)
    r.add_argument("--phase", choices=("paper", "flatland"), default="paper", help="in-plane phase function (default: the paper's)")
    r.add_argument("--angles", type=count("angles"), default=64, help=f"solver: direction bins (default 64, at most {LIMITS['angles']})")
    r.add_argument("--supersample", type=count("supersample"), default=2,
                   help=f"solver: grid cells per pixel side (default 2, at most {LIMITS['supersample']})")
    r.add_argument("--photons", type=count("photons"), default=4_000_000,
                   help=f"mc and slab: photons (default 4e6, at most {LIMITS['photons']:g})")
    r.add_argument("--seed", type=int, default=0, help="mc: random seed (default 0)")
    r.add_argument("--out", type=Path, help="output folder (default: render-<capture name>)")
    r.add_argument("--force", action="store_true", help="replace an existing output folder")

    pt = sub.add_parser("patterns", help="write the projector's shifted stripe (or sine) patterns as 8-bit PNG")
    pt.add_argument("--width", type=count("size_pixels"), required=True, help="lit stripe width W in projector pixels (period 2W)")
    pt.add_argument("--shifts", type=count("shifts"), required=True,
                    help=f"number of shifted images over one period (at most {LIMITS['shifts']})")
    pt.add_argument("--size", type=size("size_pixels"), default=(1280, 720),
                    help=f"projector resolution WIDTHxHEIGHT (default 1280x720, at most {LIMITS['size_pixels']:g} px)")
    pt.add_argument("--orientation", choices=("vertical", "horizontal"), default="vertical")
    pt.add_argument("--kind", choices=("stripes", "sine"), default="stripes")
    pt.add_argument("--out", type=Path, required=True, help="output folder")
    pt.add_argument("--force", action="store_true", help="replace an existing output folder")

    info.add_parsers(sub)
    lab.add_parsers(sub)
    separation.add_parsers(sub)
    analysis.add_parsers(sub)
    analysis.add_report_parser(sub)
    batch.add_parsers(sub)
    media.add_parsers(sub)
    dilution.add_parsers(sub)
    rig.add_parsers(sub)

    d = sub.add_parser("demo", help="simulate the built-in milk-like capture, analyse it, and compare with the truth")
    d.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (default demo-out)")
    d.add_argument("--force", action="store_true", help="replace an existing output folder")
    return p


def _render(info, medium, args, out):
    """Render into the folder ``out``; returns a summary dict."""
    geo = info.geometry
    start = time.perf_counter()
    if args.model == "slab":
        b = render_slab(medium, geo, slab=_slab(info, args.refractive_index), bounces=args.bounces, photons=args.photons,
                        seed=args.seed)
        images, stderr = b.images(medium.sigma_s), b.stderr(medium.sigma_s)
        noise = np.linalg.norm(stderr, axis=(1, 2)) / np.maximum(np.linalg.norm(images, axis=(1, 2)), 1e-300)
        for k, err in enumerate(stderr, start=1):
            write_tiff(out / f"bounce_{k}_stderr.tiff", geo.embed(err))
    elif args.method == "solver":
        b = render_bounces(medium, geo, bounces=args.bounces, phase=args.phase, n_angles=args.angles,
                           supersample=args.supersample, lightfields=True)
        images, noise = b.images(medium.sigma_s), None
        write_lightfield(out / "lightfield.h5", b, medium.sigma_s, pixel_size=info.to_px(1.0),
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
        "model": args.model,
        "method": "mc" if args.model == "slab" else args.method,
        "phase": "hg-3d" if args.model == "slab" else args.phase,
        "bounce_sums": [float(v) for v in images.sum(axis=(1, 2))],
        "seconds": round(time.perf_counter() - start, 3),
    }
    if noise is not None:
        summary["mc_relative_noise"] = [float(v) for v in noise]
    (out / "render.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary, images


def _slab(info, index):
    """The capture's tank depth and light sheet in pixels, for the slab model."""
    if info.height_mm is None:
        raise UsageError(f"{info.folder / 'capture.toml'}: medium.height_mm: the slab model needs the depth of the liquid")
    if info.pixel_size_mm is None:
        raise UsageError(f"{info.folder / 'capture.toml'}: camera.pixel_size_mm: the slab model needs it to put "
                         "medium.height_mm in pixels")
    return capture_slab(info, index)


def _cmd_render(args):
    info = read_capture(args.capture, images=False)
    medium = medium_in_px(info, args.sigma_t, args.albedo, args.g)
    out = args.out or Path(f"render-{Path(args.capture).resolve().name}")
    with output_folder(out, force=args.force, inputs=[info.folder]) as tmp:
        summary, _ = _render(info, medium, args, tmp)
    sums = ", ".join(f"{v:.4g}" for v in summary["bounce_sums"])
    print(f"rendered {args.bounces} bounces ({summary['model']} model, {summary['method']}, {summary['seconds']} s) "
          f"into {out}\nbounce sums: {sums}")


def _cmd_patterns(args):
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


def _cmd_demo(args):
    """Simulate the built-in milk-like capture, analyse it, and compare with the truth."""
    out = args.out
    check_output(out, force=args.force)
    print(f"scatterscope demo: a simulated capture of a milk-like medium (sigma_t {DEMO_MEDIUM['sigma_t']}/mm, "
          f"albedo {DEMO_MEDIUM['albedo']}, g {DEMO_MEDIUM['g']}; 80 x 60 px of 0.5 mm, 4-px stripes, 8 shifts, "
          "projector blur and black level, camera noise), analysed as a capture from the lab (a fresh install compiles first)")
    medium = [f"--{k.replace('_', '-')}={v}" for k, v in DEMO_MEDIUM.items()]
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        # the capture becomes the folder itself, atomically; the analysis then goes beside it, atomically
        lab.simulate_capture(_parser().parse_args(["simulate", *medium, "--out", str(out), "--force"]), inner="capture")
        record = analysis.run_analyze(_parser().parse_args(["analyze", str(out / "capture"), "--out", str(out / "analysis"), "--force"]))
    truth = json.loads((out / "capture" / "truth" / "truth.json").read_text())
    print(summary_text(record, truth=truth))
    print(f"\nthe capture: {out / 'capture'} (its truth in truth/); the analysis: {out / 'analysis'} "
          "(result.json, single/multiple.tiff, bounce_k.tiff, lightfield.h5)")


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like SIGINT's ``KeyboardInterrupt`` so that every output folder cleans up on the way out."""


def _terminate(signum, frame):
    raise _Terminated()


def _left(done):
    """What a command stopped by an error or an interrupt leaves: the outputs it completed before, or nothing."""
    return f"{', '.join(map(str, done))} {'was' if len(done) == 1 else 'were'} written in full before it" if done \
        else "nothing was written"


def main(argv=None):
    try:
        args = _parser().parse_args(argv)
    except UsageError as exc:
        print(f"scatterscope: error: {exc}", file=sys.stderr)
        return 2
    handles = threading.current_thread() is threading.main_thread()  # signal handlers live in the main thread
    before = len(completed())
    if handles:
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        with warnings.catch_warnings():
            # the inputs are bounded (limits.py) and every refusal is the tool's own line: what NumPy
            # still says of an overflow or an empty mean is about a value the checks already handle
            warnings.simplefilter("ignore", RuntimeWarning)
            done = {"render": _cmd_render, "patterns": _cmd_patterns, "info": info.info, "simulate": lab.simulate_capture,
                    "plan": lab.plan_widths, "separate": separation.run_separate, "analyze": analysis.run_analyze,
                    "report": analysis.run_report, "demo": _cmd_demo, "batch": batch.run_batch,
                    "media": media.run_media, "export": media.run_export, "dilution": dilution.run_dilution,
                    "calibrate": rig.run_calibrate, "init": rig.run_init}[args.command](args)
    except (UsageError, CaptureError, OutputError, LimitError, BatchError) as exc:
        print(f"scatterscope: error: {exc}", file=sys.stderr)
        return 2
    except AnalysisError as exc:
        print(f"scatterscope: cannot analyse: {exc} (--force writes the results anyway)", file=sys.stderr)
        return 3
    except OSError as exc:  # the system's, not the input's: a full disk, a folder without write permission
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"scatterscope: error: {where}{exc.strerror or exc}; {_left(completed()[before:])}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        name = "SIGTERM" if isinstance(exc, _Terminated) else "SIGINT"
        kept = "each finished capture is kept: run it again to go on" if args.command == "batch" else \
            _left(completed()[before:])
        print(f"scatterscope: interrupted ({name}); {kept}", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        if handles:
            signal.signal(signal.SIGTERM, previous)
    return done if args.command == "batch" else 0  # a batch's exit code: how many captures failed


if __name__ == "__main__":
    sys.exit(main())
