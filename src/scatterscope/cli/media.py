"""``scatterscope media list|show NAME`` (the presets) and ``scatterscope export`` (a result for a renderer)."""

from __future__ import annotations

import json
from pathlib import Path

from ..export import FORMATS, UNITS, export_text, medium_of
from ..media import CHANNELS, PRESETS, preset
from ..store import check_output_file, write_file
from ._args import UsageError

SIGNATURE = "the medium measured from the capture"  # in every file export writes: what --force may replace


def add_parsers(sub):
    m = sub.add_parser("media", help="published media (Narasimhan et al. 2006, Jensen et al. 2001): list them or show one")
    what = m.add_subparsers(dest="action", required=True)
    what.add_parser("list", help="every preset with its source")
    show = what.add_parser("show", help="one preset's coefficients, 1/mm, undiluted, per channel")
    show.add_argument("name", help='preset name, e.g. "Lowfat Milk" (case and punctuation ignored)')

    e = sub.add_parser("export", help="write an analysis' medium for Mitsuba 3 or pbrt-v4")
    e.add_argument("result", type=Path, help="analysis folder (with result.json)")
    e.add_argument("--format", choices=FORMATS, required=True, help="mitsuba3 (.xml, .py or .json) or pbrt-v4")
    e.add_argument("--unit", choices=tuple(UNITS), default="mm", help="the scene's length unit (default mm)")
    e.add_argument("--out", type=Path, required=True, help="the file to write")
    e.add_argument("--force", action="store_true", help="replace a file that scatterscope export wrote")


def _triple(values, digits=5):
    return "  ".join(f"{v:.{digits}g}" for v in values)


def run_media(args):
    if args.action == "list":
        print(f"{len(PRESETS)} presets, coefficients in 1/mm (`scatterscope media show NAME`):")
        for p in PRESETS.values():
            print(f"  {p.name:28s} {p.source.split(',')[0]} {'(g known)' if p.g is not None else '(reduced scattering only)'}")
        return
    try:
        p = preset(args.name)
    except KeyError as exc:
        raise UsageError(f"media show: {exc.args[0]}") from None
    print(f"{p.name}: {p.source}")
    print(f"  undiluted, 1/mm, channels {' '.join(CHANNELS)}")
    if p.sigma_s is not None:
        print(f"  sigma_t {_triple(p.sigma_t)}\n  sigma_s {_triple(p.sigma_s)}")
        print(f"  albedo  {_triple(p.albedo, 4)}\n  g       {_triple(p.g, 3)}")
    print(f"  sigma_a {_triple(p.sigma_a)}\n  sigma_s (1 - g) {_triple(p.reduced_sigma_s)}")
    if p.g is None:
        print("  g is not published; give it (simulate --g, Preset.medium(g=...)) to make a medium")
    if p.measured_at is not None:
        print(f"  measured diluted, at concentration {p.measured_at:.4g} ({p.measured_at * 23000:.4g} ml in 23 l of water)")


def run_export(args):
    path = args.result / "result.json"
    if not path.is_file():
        raise UsageError(f"export: {args.result}: no result.json; give the folder `scatterscope analyze --out` wrote")
    check_output_file(args.out, force=args.force, signature=SIGNATURE, inputs=[args.result])
    try:
        record = json.loads(path.read_text())
        medium = medium_of(record, args.unit)
        text = export_text(medium, args.format, args.out.suffix)
    except KeyError as exc:
        raise UsageError(f"export: {path}: no key {exc.args[0]!r}; is it a scatterscope result?") from None
    except (ValueError, TypeError) as exc:
        raise UsageError(f"export: {path}: {exc}") from None
    write_file(args.out, text)
    if medium.note:
        print(f"note: {medium.note}")
    print(f"wrote the {args.format} medium (coefficients in 1/mm, scale {medium.scale:g} for a scene in {args.unit}) to {args.out}")
