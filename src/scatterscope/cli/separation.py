"""``scatterscope separate``: single and multiple scattering of a capture, or direct and global volumes of a swept one."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..capture import read_capture
from ..separate import ESTIMATORS, separate
from ..store import output_folder
from ..writers import write_separation, write_volume


def add_parsers(sub):
    s = sub.add_parser("separate", help="separate single and multiple scattering (paper Eqs. 7-8) of a capture")
    s.add_argument("capture", help="capture folder (with capture.toml)")
    s.add_argument("--estimator", choices=ESTIMATORS, default="minmax",
                   help="stripes: the paper's max/min (default) or a least-squares fit over the shifts (no noise bias)")
    s.add_argument("--out", type=Path, help="output folder (default: separate-<capture name>)")
    s.add_argument("--force", action="store_true", help="replace an existing output folder")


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
