"""``scatterscope analyze``: the whole flow, from a capture to its medium and its bounces."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..analysis import ANALYSIS_PIXELS, analyze
from ..capture import read_capture
from ..limits import LIMITS
from ..report import build_report, summary_text
from ..store import check_output
from ._args import UsageError, blur, count, index_arg


def add_parsers(sub):
    a = sub.add_parser("analyze", help="estimate sigma_t, sigma_s and g of a capture and decompose it bounce by bounce")
    a.add_argument("capture", help="capture folder (with capture.toml)")
    add_analysis_options(a)
    a.add_argument("--out", type=Path, help="output folder (default: analysis-<capture name>)")
    a.add_argument("--json", action="store_true", help="print result.json to stdout instead of the summary")
    no_report(a)
    a.add_argument("--force", action="store_true",
                   help="replace an existing output folder, and go on when a check fails (listed in result.json)")


def no_report(a):
    a.add_argument("--no-report", dest="report", action="store_false",
                   help="skip report.html, figures/ and viewer.html (seconds of matplotlib each; "
                        "scatterscope report DIR makes them later)")


def add_analysis_options(a):
    """The analysis' own options (``analyze``, ``batch``); ``analysis_options`` reads them back."""
    a.add_argument("--model", choices=("auto", "plane", "slab"), default="auto",
                   help="forward model: the slab when capture.toml gives medium.height_mm (default), else the paper's plane")
    a.add_argument("--estimator", choices=("fit", "minmax"), default="fit",
                   help="separation estimator (default fit: no noise bias; minmax is the paper's)")
    a.add_argument("--blur", type=blur,
                   help=f"the projector's blur across the stripes, px, if known (default: fitted; 0 to {LIMITS['blur']:g})")
    index_arg(a)
    a.add_argument("--compare", action=argparse.BooleanOptionalAction, default=False,
                   help="with the slab model, fit the paper's plane model beside it too (default: not; it costs 1-4 s)")
    a.add_argument("--overhead", action="store_true",
                   help="with the slab model, view every pixel straight down even where camera.rectify.camera_mm gives "
                        "the camera's centre (default: each pixel seen along its line toward it)")
    a.add_argument("--binning", type=count("binning"), metavar="N",
                   help=f"average N x N pixel blocks before the analysis (default: a region over "
                        f"{ANALYSIS_PIXELS} px is binned to that many or fewer; 1: never)")


def add_report_parser(sub):
    r = sub.add_parser("report", help="rebuild report.html and figures/ of a saved analysis, without re-analysing")
    r.add_argument("result", type=Path, help="an analysis folder (with result.json)")


def run_report(args):
    if not (args.result / "result.json").is_file():
        raise UsageError(f"{args.result}: no result.json: not an analysis folder")
    build_report(args.result)
    print(f"wrote {args.result / 'report.html'} and {args.result / 'figures'}")


class _Progress:
    """A progress bar on stderr (a line per stage when stderr is not a terminal)."""

    def __init__(self, stream=None, width=30):
        # sys.stderr looked up now, not at import: it may have been replaced since (a test's capture)
        self.stream, self.width, self.last = stream or sys.stderr, width, None

    def __call__(self, fraction, message):
        if self.stream.isatty():
            filled = int(round(self.width * fraction))
            self.stream.write(f"\ranalyze [{'#' * filled}{'.' * (self.width - filled)}] {100 * fraction:3.0f}% {message:50.50s}")
            if fraction >= 1.0:
                self.stream.write("\n")
        elif message != self.last:
            self.stream.write(f"analyze: {100 * fraction:3.0f}% {message}\n")
        self.stream.flush()
        self.last = message


def analysis_options(args):
    """The options of ``analysis.analyze`` that the command line sets (``analyze``, ``batch``)."""
    return {"model": args.model, "estimator": args.estimator, "blur": args.blur, "compare": args.compare,
            "refractive_index": args.refractive_index, "binning": args.binning, "overhead": args.overhead}


def run_analyze(args):
    cap = read_capture(args.capture)
    out = args.out or Path(f"analysis-{Path(args.capture).resolve().name}")
    check_output(out, force=args.force, inputs=[cap.folder])  # before the analysis' time is spent
    result = analyze(cap, progress=_Progress(), **analysis_options(args), strict=not args.force)
    record = result.save(out, report=args.report, force=args.force)
    if args.json:
        print(json.dumps(record, indent=1))
    else:
        print(summary_text(record))
        bounces = max(ch.estimate.bounces for ch in result.channels)
        report = ", report.html and figures/" if args.report else ""
        print(f"\nwrote result.json, single.tiff, multiple.tiff, bounce_1..{bounces}.tiff, lightfield.h5{report} to {out}")
    return record
