"""``scatterscope calibrate``: the rectification of a real rig from a checkerboard image."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..calibrate import MAX_RMS_PX, CalibrationError, find_rectification
from ..capture._corrections import Rectify
from ..capture._images import decode
from ..store import check_output_file, toml_text, write_file, write_png
from ..viz import preview
from ._args import UsageError, number

SIGNATURE = "scatterscope calibrate"  # the first line of every file calibrate writes: what --force may replace


def _board(text):
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS squares such as 9x6, got {text!r}") from None
    if cols < 3 or rows < 3 or cols > 100 or rows > 100:
        raise argparse.ArgumentTypeError(f"a board of 3 to 100 squares each way, got {text!r}")
    return cols, rows


def add_parsers(sub):
    c = sub.add_parser("calibrate", help="rectification from a checkerboard image: [camera.rectify] for capture.toml")
    c.add_argument("image", type=Path, help="the raw camera image of a checkerboard lying at the light sheet's height")
    c.add_argument("--board", type=_board, required=True, metavar="COLSxROWS", help="squares across and down, as counted")
    c.add_argument("--square-mm", type=number, required=True, help="side of one square, mm")
    c.add_argument("--pixel-size", type=number, required=True, help="side of one pixel of the medium grid, mm")
    c.add_argument("--margin-mm", type=number, default=0.0, help="grid beyond the board's outline on every side, mm (default 0)")
    c.add_argument("--out", type=Path, required=True, help="the TOML file to write (a preview PNG goes beside it)")
    c.add_argument("--force", action="store_true", help="replace files calibrate wrote")


def _preview(image, cal):
    """The raw image with the detected corners, beside the rectified board, as one 8-bit RGB picture."""
    grey = np.asarray(image, np.float64)
    grey = grey.mean(axis=2) if grey.ndim == 3 else grey
    raw = np.repeat(preview(grey, min_side=1)[..., None], 3, axis=2)
    for x, y in cal.corners:
        raw[max(int(y) - 1, 0):int(y) + 2, max(int(x) - 1, 0):int(x) + 2] = (230, 60, 0)
    grid, _ = Rectify(tuple(map(tuple, cal.matrix)), cal.size).resample(grey[..., None].astype(np.float32),
                                                                        np.zeros(grey.shape + (1,), bool))
    board = np.repeat(preview(grid[..., 0], min_side=1)[..., None], 3, axis=2)
    rows = max(raw.shape[0], board.shape[0])
    pad = [np.pad(a, ((0, rows - a.shape[0]), (0, 8), (0, 0))) for a in (raw, board)]
    return np.concatenate(pad, axis=1)


def run_calibrate(args):
    for name in ("square_mm", "pixel_size"):
        if not getattr(args, name) > 0:
            raise UsageError(f"calibrate: --{name.replace('_', '-')} must be > 0 mm, got {getattr(args, name):g}")
    if args.margin_mm < 0:
        raise UsageError(f"calibrate: --margin-mm must be >= 0, got {args.margin_mm:g}")
    figure = args.out.with_suffix(".png")
    if args.out.suffix != ".toml":
        raise UsageError(f"calibrate: {args.out}: --out is a .toml file")
    check_output_file(args.out, force=args.force, signature=SIGNATURE, inputs=[args.image])
    if figure.exists() and not (args.force and args.out.exists()):  # --force replaces a preview beside its own file
        raise UsageError(f"calibrate: {figure}: the preview's name is taken; choose another --out")
    image = decode(args.image, "the checkerboard image")
    try:
        cal = find_rectification(image, args.board, args.square_mm, args.pixel_size, args.margin_mm)
    except CalibrationError as exc:
        raise UsageError(f"calibrate: {args.image}: {exc}") from None
    comment = [f"{SIGNATURE}: {args.image.name}, a {args.board[0]}x{args.board[1]} board of {args.square_mm:g} mm squares",
               f"reprojection error {cal.rms_px:.3f} px RMS, worst {cal.worst_px:.3f} px (raw pixels; refused above {MAX_RMS_PX:g})",
               "paste these tables into capture.toml: region, entry and width_px are then on this grid"]
    write_file(args.out, toml_text(cal.table(), comment))
    write_png(figure, _preview(image, cal))
    print(f"found {len(cal.corners)} inner corners; reprojection error {cal.rms_px:.3f} px RMS, worst {cal.worst_px:.3f} px")
    print(f"grid {cal.size[0]} x {cal.size[1]} px of {cal.pixel_mm:g} mm; wrote {args.out} and the preview {figure}")
