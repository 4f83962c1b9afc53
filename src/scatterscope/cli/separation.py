"""``scatterscope separate``: single and multiple scattering of a capture, or direct and global volumes of a swept one."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..capture import read_capture
from ..separate import ESTIMATORS, separate
from ..store import output_folder, write_png, write_tiff
from ..viz import preview


def add_parsers(sub):
    s = sub.add_parser("separate", help="separate single and multiple scattering (paper Eqs. 7-8) of a capture")
    s.add_argument("capture", help="capture folder (with capture.toml)")
    s.add_argument("--estimator", choices=ESTIMATORS, default="minmax",
                   help="stripes: the paper's max/min (default) or a least-squares fit over the shifts (no noise bias)")
    s.add_argument("--out", type=Path, help="output folder (default: separate-<capture name>)")
    s.add_argument("--force", action="store_true", help="replace an existing output folder")


def _image(array):
    """(rows, cols, 1) to (rows, cols) for grey; RGB stays (rows, cols, 3)."""
    return array[..., 0] if array.shape[-1] == 1 else array


def write_separation(folder, sep, stem=""):
    """``single``, ``multiple`` (float32 TIFF), their PNG previews and ``mask.tiff`` (1 = masked)."""
    for name, array in (("single", sep.single), ("multiple", sep.multiple)):
        write_tiff(folder / f"{stem}{name}.tiff", _image(array))
        write_png(folder / f"{stem}{name}.png", preview(_image(array)))
    write_tiff(folder / f"{stem}mask.tiff", _image(sep.mask).astype(np.float32))


def write_volume(folder, seps):
    """A swept capture: ``direct.tiff``, ``global.tiff`` and ``mask.tiff`` with one page per cross-section.

    The previews put the cross-sections side by side on one common scale.
    """
    for name, part in (("direct", "single"), ("global", "multiple")):
        pages = np.stack([_image(getattr(sep, part)) for sep in seps])
        write_tiff(folder / f"{name}.tiff", pages)
        write_png(folder / f"{name}.png", preview(np.concatenate(list(pages), axis=1)))
    write_tiff(folder / "mask.tiff", np.stack([_image(sep.mask) for sep in seps]).astype(np.float32))


def run_separate(args):
    cap = read_capture(args.capture)
    out = args.out or Path(f"separate-{Path(args.capture).resolve().name}")
    start = time.perf_counter()
    with output_folder(out, force=args.force, inputs=[cap.folder]) as tmp:
        seps = [separate((image for _, image, _ in part.frames()), part.patterns(), part.geometry,
                         projector_black=cap.projector_black, estimator=args.estimator) for _, part in cap.slices()]
        if cap.sweep is None:
            write_separation(tmp, seps[0])
            written = "single.tiff, multiple.tiff"
        else:
            write_volume(tmp, seps)
            written = f"direct.tiff, global.tiff ({len(seps)} cross-sections)"
        record = {
            "format": "scatterscope-separation/1", "capture": str(cap.folder), "estimator": seps[0].estimator,
            "kind": cap.kind, "width_px": cap.width_px, "shifts": len(cap.images),
            "projector_black": cap.projector_black, "channels": cap.channels,
            "masked_pixels": int(sum(sep.mask.any(axis=-1).sum() for sep in seps)),
            "seconds": round(time.perf_counter() - start, 3),
        }
        if cap.sweep is not None:
            record["positions_mm"] = [pos for pos, _, _ in cap.sweep]
        (tmp / "separation.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"separated {len(cap.images)} {cap.kind} images ({seps[0].estimator}) into {out}: {written}, "
          f"previews and mask.tiff ({record['masked_pixels']} masked pixels)")
