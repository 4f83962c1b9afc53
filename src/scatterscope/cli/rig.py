"""``scatterscope calibrate``: the rectification of a real rig from a checkerboard image."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..calibrate import MAX_RMS_PX, CalibrationError, find_rectification
from ..capture._corrections import Rectify
from ..capture._images import decode
from ..store import check_output_file, toml_text, write_file, write_png
from ..viz import preview
from ._args import UsageError, number, pair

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
    c.add_argument("--focal-px", type=number, help="the lens' focal length in raw pixels (focal length over the "
                   "pixel pitch), for the camera's pose; fitted from the board when not given")
    c.add_argument("--out", type=Path, required=True, help="the TOML file to write (a preview PNG goes beside it)")
    c.add_argument("--force", action="store_true", help="replace files calibrate wrote")
    _add_init_parser(sub)


def _preview(image, cal):
    """The raw image with the detected corners, beside the rectified board, as one 8-bit RGB picture."""
    grey = np.asarray(image, np.float64)
    grey = grey.mean(axis=2) if grey.ndim == 3 else grey
    raw = np.repeat(preview(grey, min_side=1)[..., None], 3, axis=2)
    for x, y in cal.corners:
        raw[max(int(y) - 1, 0):int(y) + 2, max(int(x) - 1, 0):int(x) + 2] = (230, 60, 0)
    grid, _ = Rectify(tuple(map(tuple, cal.matrix)), cal.size).resample(grey[..., None].astype(np.float32))
    board = np.repeat(preview(grid[..., 0], min_side=1)[..., None], 3, axis=2)
    rows = max(raw.shape[0], board.shape[0])
    pad = [np.pad(a, ((0, rows - a.shape[0]), (0, 8), (0, 0))) for a in (raw, board)]
    return np.concatenate(pad, axis=1)


def run_calibrate(args):
    for name, unit in (("square_mm", "mm"), ("pixel_size", "mm")) + ((("focal_px", "px"),) if args.focal_px is not None else ()):
        if not getattr(args, name) > 0:
            raise UsageError(f"calibrate: --{name.replace('_', '-')} must be > 0 {unit}, got {getattr(args, name):g}")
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
        cal = find_rectification(image, args.board, args.square_mm, args.pixel_size, args.margin_mm, args.focal_px)
    except CalibrationError as exc:
        raise UsageError(f"calibrate: {args.image}: {exc}") from None
    comment = [f"{SIGNATURE}: {args.image.name}, a {args.board[0]}x{args.board[1]} board of {args.square_mm:g} mm squares",
               f"reprojection error {cal.rms_px:.3f} px RMS, worst {cal.worst_px:.3f} px (raw pixels; refused above {MAX_RMS_PX:g})",
               "paste these tables into capture.toml (merging [medium] with yours): region, entry and width_px are then "
               "on this grid; the region is the board's outline, the tank's walls"]
    write_file(args.out, toml_text(cal.table(), comment))
    write_png(figure, _preview(image, cal))
    print(f"found {len(cal.corners)} inner corners; reprojection error {cal.rms_px:.3f} px RMS, worst {cal.worst_px:.3f} px")
    if cal.camera_mm is not None:
        fitted = f"the focal length fitted to {100 * cal.focal_spread:.0f} %" if args.focal_px is None else "--focal-px given"
        print("camera's centre (camera_mm) {:.1f}, {:.1f} mm on the grid, {:.1f} mm above the board ({})".format(
            *cal.camera_mm, fitted))
    else:
        print(f"camera's pose not found: the board fixes the focal length to {100 * cal.focal_spread:.0f} % only (the "
              "model views every pixel straight down); give --focal-px for it")
    print(f"grid {cal.size[0]} x {cal.size[1]} px of {cal.pixel_mm:g} mm, the board's outline (medium.region) {list(cal.region)}; "
          f"wrote {args.out} and the preview {figure}")


INIT_SIGNATURE = "scatterscope init"  # the first line of every capture.toml init writes: what --force may replace


def _add_init_parser(sub):
    i = sub.add_parser("init", help="write capture.toml from a folder of images: the beam, its entry and the stripes found")
    i.add_argument("folder", type=Path, help="the capture folder, holding the images")
    i.add_argument("--images", required=True, metavar="GLOB", help='the pattern images, relative to FOLDER (quote it: "cam_*.png")')
    i.add_argument("--full", help="the all-lit image, relative to FOLDER")
    i.add_argument("--dark", nargs="+", help="dark frames (projector black, the room as during the capture)")
    i.add_argument("--black-level", type=number, help="raw value of a black pixel, if no --dark (camera.black_level)")
    i.add_argument("--projector-black", type=number, help="light in the black stripes, a fraction of white (light.black_level)")
    i.add_argument("--flat", help="a flat frame of a white target at the sheet's height")
    i.add_argument("--response", help='"linear" (default), "srgb" (8-bit) or a gamma')
    where = i.add_mutually_exclusive_group()
    where.add_argument("--rectify", type=Path, help="the TOML file scatterscope calibrate wrote")
    where.add_argument("--pixel-size", type=number, help="mm per pixel of images already on the medium grid")
    i.add_argument("--height", type=number, help="depth of the liquid, mm (medium.height_mm)")
    i.add_argument("--sheet", type=pair, metavar="Z0,Z1", help="heights between which the light enters, mm (light.sheet_mm)")
    i.add_argument("--kind", choices=("stripes", "sine"), help="the patterns' kind (default: patterns.toml's, else found)")
    i.add_argument("--force", action="store_true", help="replace a capture.toml that init wrote")


def _calibrated(args):
    """The ``[camera]`` table and the region (the board's outline; None without one) of ``--rectify``'s file, or
    ``({}, None)`` without the option."""
    import tomllib

    if args.rectify is None:
        return {}, None
    try:
        table = tomllib.loads(args.rectify.read_text())
        camera, region = table["camera"], table.get("medium", {}).get("region")
        if region is not None and not (isinstance(region, list) and len(region) == 4 and all(isinstance(v, int) for v in region)):
            raise ValueError(f"medium.region {region!r} is not four whole pixels")
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(f"init: {args.rectify}: --rectify: not a file scatterscope calibrate wrote ({exc})") from None
    return camera, region


def _camera_table(args, calibrated):
    camera = dict(calibrated)
    if args.pixel_size is not None:
        camera["pixel_size_mm"] = args.pixel_size
    response = args.response
    if response is not None and response not in ("linear", "srgb"):
        try:
            response = float(response)
        except ValueError:
            raise UsageError(f"init: --response must be linear, srgb or a gamma, got {args.response!r}") from None
    if args.dark and args.black_level is not None:
        raise UsageError("init: give --dark frames or --black-level, not both")
    return {**camera, "black_level": args.black_level, "dark": args.dark, "flat": args.flat, "response": response}


def _names(args):
    import glob

    names = sorted(Path(p).relative_to(args.folder).as_posix() for p in glob.glob(str(args.folder / args.images)))
    names = [n for n in names if n != args.full and n not in (args.dark or []) and n != args.flat]
    if len(names) < 2:
        raise UsageError(f"init: --images {args.images!r} matches {len(names)} image(s) in {args.folder}; at least 2 are needed")
    made = args.folder / "patterns.toml"  # scatterscope patterns' record: its kind, and its order of the images
    kind, order = args.kind, names
    if made.is_file():
        import tomllib

        record = tomllib.loads(made.read_text())
        kind = kind or record.get("kind")
        stems = [Path(n).stem for n in record.get("images", [])]
        if sorted(Path(n).stem for n in names) == sorted(stems):
            order = sorted(names, key=lambda n: stems.index(Path(n).stem))
    return order, kind


def _region(outline, located, grid):
    """The tank's interior on the ``(rows, cols)`` grid: calibrate's board ``outline``, or the whole grid; widened to
    the entry found where the light's rise lies outside it (the outline is a pixel or so off a wall)."""
    region = outline or [0, 0, grid[1], grid[0]]
    xs, ys = [p[0] for p in located.entry], [p[1] for p in located.entry]
    return [max(0, min(region[0], math.floor(min(xs)))), max(0, min(region[1], math.floor(min(ys)))),
            min(grid[1], max(region[2], math.ceil(max(xs)))), min(grid[0], max(region[3], math.ceil(max(ys))))]


def _description(args, names, camera, outline, located, grid):
    """``capture.toml``'s tables from what ``locate`` found on the ``(rows, cols)`` grid."""
    return {"format": "scatterscope-capture/1", "camera": camera,
            "medium": {"region": _region(outline, located, grid), "height_mm": args.height},
            "light": {"entry": [list(p) for p in located.entry], "direction_deg": round(located.direction_deg, 4),
                      "black_level": args.projector_black, "sheet_mm": None if args.sheet is None else list(args.sheet)},
            "patterns": {"kind": located.kind, "width_px": round(located.width_px, 4),
                         "images": [names[i] for i in located.order], "full": args.full}}


def _read_through(folder, description):
    """``read_capture`` of ``description``, written beside the images under a temporary name and removed after."""
    import tempfile

    from ..capture import read_capture

    fd, tmp = tempfile.mkstemp(prefix=".init-", suffix=".toml", dir=folder)
    try:
        with open(fd, "w") as f:
            f.write(toml_text(description))
        return read_capture(Path(tmp))
    finally:
        Path(tmp).unlink(missing_ok=True)


def _grey(image):
    return np.nansum(image, axis=2)


def run_init(args):
    from ..locate import LocateError, locate
    from ..viz import plot_init

    if not args.folder.is_dir():
        raise UsageError(f"init: {args.folder}: no such folder")
    out = args.folder / "capture.toml"
    check_output_file(out, force=args.force, signature=INIT_SIGNATURE)
    names, kind = _names(args)
    calibrated, outline = _calibrated(args)
    camera = _camera_table(args, calibrated)
    # the images through the camera's corrections, the geometry a stand-in until it is found
    draft = _read_through(args.folder, {"format": "scatterscope-capture/1", "camera": camera,
                                        "medium": {"region": [0, 0, 1, 1]},
                                        "light": {"entry": [[0.0, 0.0], [0.0, 1.0]], "direction_deg": 0.0},
                                        "patterns": {"width_px": 1.0, "images": names, "full": args.full}})
    stack = np.stack([_grey(image) for _, image, _ in draft.frames()])
    full = None if draft.full is None else _grey(draft.read(draft.full)[0])
    try:
        found = locate(stack, full, kind)
    except LocateError as exc:
        raise UsageError(f"init: {args.folder}: {exc}") from None
    description = _description(args, names, camera, outline, found, draft.shape)
    _read_through(args.folder, description)  # every check of the reader, before capture.toml is written
    comment = [f"{INIT_SIGNATURE}: the geometry found in {len(names)} {found.kind} images "
               f"(entry +- {found.entry_sd:.2f} px, direction +- {found.direction_sd:.2f} deg, width +- {found.width_sd:.3f} px)"]
    write_file(out, toml_text(description, comment))
    mean = stack.mean(axis=0)
    plot_init(full if full is not None else 2 * mean, (stack[found.order[0]] > mean) & (stack.max(axis=0) > 0.05 * stack.max()),
              description["medium"]["region"], found.entry, found.direction_deg, args.folder / "init_preview")
    (a, b) = found.entry
    print(f"{len(names)} {found.kind} images on a {draft.shape[1]} x {draft.shape[0]} px grid"
          + (f", shift order {[names[i] for i in found.order]}" if list(found.order) != sorted(found.order) else ""))
    print(f"  light.entry [[{a[0]:.2f}, {a[1]:.2f}], [{b[0]:.2f}, {b[1]:.2f}]] px (+- {found.entry_sd:.2f} px)")
    print(f"  light.direction_deg {found.direction_deg:.2f} (+- {found.direction_sd:.2f} deg)")
    print(f"  patterns.width_px {found.width_px:.3f} (+- {found.width_sd:.3f} px), stripe contrast at the entry {found.contrast:.2f}")
    region = description["medium"]["region"]
    print(f"  medium.region {region}: " + ("the whole grid (no board outline given)" if outline is None else
          "the board's outline, the tank's walls" + ("" if region == outline else f" {outline}, widened to the entry")))
    print(f"wrote {out} and {args.folder / 'init_preview.png'}")
