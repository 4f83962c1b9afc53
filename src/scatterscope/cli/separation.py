"""``scatterscope separate``: single and multiple scattering of a capture."""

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


def run_separate(args):
    cap = read_capture(args.capture)
    out = args.out or Path(f"separate-{Path(args.capture).resolve().name}")
    start = time.perf_counter()
    with output_folder(out, force=args.force) as tmp:
        sep = separate((image for _, image, _ in cap.frames()), cap.patterns(), cap.geometry,
                       projector_black=cap.projector_black, estimator=args.estimator)
        write_separation(tmp, sep)
        record = {
            "format": "scatterscope-separation/1", "capture": str(cap.folder), "estimator": sep.estimator,
            "kind": cap.kind, "width_px": cap.width_px, "shifts": len(cap.images),
            "projector_black": cap.projector_black, "channels": cap.channels,
            "masked_pixels": int(sep.mask.any(axis=-1).sum()), "seconds": round(time.perf_counter() - start, 3),
        }
        (tmp / "separation.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"separated {len(cap.images)} {cap.kind} images ({sep.estimator}) into {out}: single.tiff, multiple.tiff, "
          f"previews and mask.tiff ({record['masked_pixels']} masked pixels)")
