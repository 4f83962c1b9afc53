"""``scatterscope analyze``: the whole flow, from a capture to its medium and its bounces."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..analysis import analyze
from ..capture import read_capture
from ..limits import LIMITS
from ..report import build_report, result_record, summary_text
from ..separate import Separation
from ..store import output_folder, write_lightfield, write_tiff
from ..viewer import viewer_arrays, write_viewer_data
from ._args import UsageError, blur, index_arg
from .separation import write_separation


def add_parsers(sub):
    a = sub.add_parser("analyze", help="estimate sigma_t, sigma_s and g of a capture and decompose it bounce by bounce")
    a.add_argument("capture", help="capture folder (with capture.toml)")
    a.add_argument("--model", choices=("auto", "plane", "slab"), default="auto",
                   help="forward model: the slab when capture.toml gives medium.height_mm (default), else the paper's plane")
    a.add_argument("--estimator", choices=("fit", "minmax"), default="fit",
                   help="separation estimator (default fit: no noise bias; minmax is the paper's)")
    a.add_argument("--blur", type=blur, help=f"the projector's blur across the stripes, px, if known (default: fitted; 0 to {LIMITS['blur']:g})")
    index_arg(a)
    a.add_argument("--no-compare", dest="compare", action="store_false",
                   help="with the slab model, skip the plane model's fit beside it (saves its time)")
    a.add_argument("--out", type=Path, help="output folder (default: analysis-<capture name>)")
    a.add_argument("--json", action="store_true", help="print result.json to stdout instead of the summary")
    a.add_argument("--force", action="store_true",
                   help="replace an existing output folder, and go on when a check fails (listed in result.json)")


def add_report_parser(sub):
    r = sub.add_parser("report", help="rebuild report.html and figures/ of a saved analysis, without re-analysing")
    r.add_argument("result", type=Path, help="an analysis folder (with result.json)")


def run_report(args):
    if not (args.result / "result.json").is_file():
        raise UsageError(f"{args.result}: no result.json: not an analysis folder")
    build_report(args.result)
    print(f"wrote {args.result / 'report.html'} and {args.result / 'figures'}")


class Progress:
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


def _stacked(arrays):
    """Per-channel frames to one image: (rows, cols) for grey, (rows, cols, 3) for RGB."""
    return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)


def write_analysis(folder, result, record, captured):
    """``result.json``, the first captured image, the separation, ``bounce_k.tiff``, the light fields and the viewer's data."""
    (folder / "result.json").write_text(json.dumps(record, indent=1) + "\n")
    write_tiff(folder / "capture_image.tiff", _stacked([captured[..., c] for c in range(captured.shape[-1])]))
    channels = result.channels
    single = np.stack([ch.single for ch in channels], axis=-1)
    multiple = np.stack([ch.multiple for ch in channels], axis=-1)
    write_separation(folder, Separation(single, multiple, ~np.isfinite(single) | ~np.isfinite(multiple), result.estimator))
    images = [ch.bounce_images() for ch in channels]
    for k in range(min(len(i) for i in images)):
        write_tiff(folder / f"bounce_{k + 1}.tiff", _stacked([i[k] for i in images]))
    for c, ch in enumerate(channels):
        if getattr(ch.bounces, "unit_lightfields", None) is None:
            continue
        name = "lightfield.h5" if len(channels) == 1 else f"lightfield_{'RGB'[c]}.h5"
        write_lightfield(folder / name, ch.bounces, ch.estimate.sigma_s, unit_scale=result.px_per_unit,
                         attrs={"unit": result.unit, "method": "solver" if result.model == "plane" else "Monte Carlo", "scale_c": ch.estimate.c,
                                "note": "multiply L and images by scale_c for the capture's units"})
    write_viewer_data(folder / "viewer.h5", [viewer_arrays(ch, ch.bounces.geometry) for ch in channels])


def run_analyze(args):
    cap = read_capture(args.capture)
    out = args.out or Path(f"analysis-{Path(args.capture).resolve().name}")
    with output_folder(out, force=args.force, inputs=[cap.folder]) as tmp:
        result = analyze(cap, model=args.model, estimator=args.estimator, blur=args.blur, strict=not args.force,
                         progress=Progress(), compare=args.compare,
                         refractive_index=args.refractive_index)
        record = result_record(result, cap)
        write_analysis(tmp, result, record, cap.read(cap.images[0])[0])
        build_report(tmp)
    if args.json:
        print(json.dumps(record, indent=1))
    else:
        print(summary_text(record))
        fields = ", lightfield.h5"
        print(f"\nwrote result.json, single.tiff, multiple.tiff, bounce_1..{result.channels[0].estimate.bounces}.tiff"
              f"{fields}, report.html and figures/ to {out}")
    return record
