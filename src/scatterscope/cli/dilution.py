"""``scatterscope dilution``: captures of one medium at several concentrations, analysed, then fitted as a series."""

from __future__ import annotations

import json
from pathlib import Path

from ..analysis import analyze, options_with_defaults
from ..capture import read_capture
from ..dilution import fit_series
from ..fit import AnalysisError
from ..report import build_dilution_report, dilution_record, dilution_text
from ..store import check_output, output_folder
from ..writers import inputs_record, write_analysis
from ._args import UsageError, number


def add_parsers(sub):
    d = sub.add_parser("dilution", help="a dilution series (Narasimhan et al. 2006): analyse each concentration, "
                                        "fit sigma_s and sigma_a against it, extrapolate the undiluted medium")
    d.add_argument("captures", nargs="+", type=Path, help="capture folders, one per concentration")
    d.add_argument("--concentrations", type=number, nargs="+", required=True,
                   help="the volume fraction of the medium in each capture, in the captures' order")
    d.add_argument("--estimator", choices=("fit", "minmax"), default="fit", help="separation estimator (default fit)")
    d.add_argument("--model", choices=("auto", "plane", "slab"), default="auto", help="forward model (default auto)")
    d.add_argument("--no-report", dest="report", action="store_false",
                   help="no report.html or figure (each analysis' own report: `scatterscope report` its folder)")
    d.add_argument("--out", type=Path, required=True,
                   help="output folder: dilution.json, report.html, one analysis per capture (without its report)")
    d.add_argument("--force", action="store_true", help="replace an output folder scatterscope wrote")


def _check(args):
    if len(args.captures) != len(args.concentrations):
        raise UsageError(f"dilution: {len(args.captures)} captures but {len(args.concentrations)} --concentrations; "
                         "give one per capture")
    if min(args.concentrations) <= 0:
        raise UsageError(f"dilution: --concentrations must be > 0, got {min(args.concentrations):g}")
    if len(args.captures) < 3:
        raise UsageError(f"dilution: {len(args.captures)} captures; a series needs at least 3 concentrations")
    names = [c.resolve().name for c in args.captures]
    if len(set(names)) != len(names):
        raise UsageError("dilution: two captures named alike; their analyses would share a folder under --out")


def run_dilution(args):
    _check(args)
    check_output(args.out, force=args.force, inputs=args.captures)
    captures = [read_capture(c) for c in args.captures]  # every refusal before any analysis
    options = options_with_defaults({"model": args.model, "estimator": args.estimator, "compare": False})
    analysed, listing = [], []
    for cap, c in zip(captures, args.concentrations):
        try:
            analysed.append(analyze(cap, **options))
            listing.append({"name": cap.folder.name, "concentration": c, "status": "analysed", "message": None})
        except AnalysisError as exc:  # too dense (paper Fig. 21) or otherwise unanalysable: flagged, left out
            analysed.append(None)
            listing.append({"name": cap.folder.name, "concentration": c, "status": "refused", "message": str(exc)})
    with output_folder(args.out, force=args.force, inputs=args.captures) as tmp:
        records = []
        for cap, result in zip(captures, analysed):
            if result is None:
                records.append(None)
                continue
            (tmp / cap.folder.name).mkdir()
            records.append(write_analysis(tmp / cap.folder.name, result, cap, inputs_record(cap, options), report=False))
        try:
            series = fit_series(records, args.concentrations)
        except ValueError as exc:
            raise UsageError(f"dilution: {exc}") from None
        record = dilution_record(series, listing)
        (tmp / "dilution.json").write_text(json.dumps(record, indent=1) + "\n")
        if args.report:
            build_dilution_report(tmp, series)
    print(dilution_text(record))
    print(f"wrote dilution.json{', report.html' if args.report else ''} and one analysis per capture to {args.out}")
    return record
