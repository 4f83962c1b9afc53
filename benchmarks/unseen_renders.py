"""Mitsuba 3 captures of media and patterns the tests never hold, through ``scatterscope analyze``, against their truth.

Each case is rendered as ``../shared/data/mitsuba`` was (``truth/truth.json``
there): the 40 x 30 mm tank seen straight down by an 80 x 60 px camera of
0.5 mm, index-matched, light along +x entering at x = 0 over y = 5-25 mm in a
1 mm sheet at mid-depth (``bench_peer.scene``: black plates pass the sheet and
each pattern's lit stripes), ``volpath`` with every order; each image at
``--spp`` over the frame and ``--crop-spp`` over the near-entry window
(columns 0-15, rows 8-51), the two averaged there by their samples; a black
level ``b`` mixed in as ``(1 - b) I(pattern) + b I(full)``. The cases are
the kinds of issue 14's table that the shared captures lack: a forward,
nearly white medium and a whiter, more forward one, an isotropic one under
a black level, 1-px stripes of 2 shifts and a deeper tank with 2-px
stripes; and ``milk-a``'s medium and pattern, a control of this scene
against the shared render. Then ``scatterscope analyze``
(every output but the report) and, per parameter, the error, the 95 %
interval and whether it holds the truth, against the targets of the shared
captures' tests (``sigma_t`` 1 %, albedo 0.01, ``g`` 0.02). Each case
renders in 2-10 minutes on 2 cores.

Mitsuba is a benchmark extra (``bench_mitsuba.py`` says which libLLVM). A
case already in ``--out`` (an earlier run's) is analysed again, not rendered.

    python benchmarks/unseen_renders.py [--cases forward fine] [--spp 2048] [--crop-spp 65536] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tifffile
from bench_mitsuba import load_mitsuba
from bench_peer import scene

from scatterscope import read_capture

CASES = {  # sigma_t 1/mm, albedo, g; tank height mm; stripe width px, images; projector black level
    "forward": dict(sigma_t=0.30, albedo=0.90, g=0.7, height=4.0, width=4, images=8, black=0.0),
    "whiter": dict(sigma_t=0.40, albedo=0.95, g=0.8, height=4.0, width=4, images=8, black=0.0),
    "isotropic": dict(sigma_t=0.60, albedo=0.70, g=0.0, height=4.0, width=4, images=8, black=0.05),
    "fine": dict(sigma_t=0.41, albedo=0.82, g=0.4, height=4.0, width=1, images=2, black=0.0),
    "deep": dict(sigma_t=0.40, albedo=0.85, g=0.5, height=5.0, width=2, images=4, black=0.0),
    "milk-a": dict(sigma_t=0.50, albedo=0.80, g=0.3, height=4.0, width=4, images=8, black=0.0),  # the control
}
CROP = (0, 8, 16, 44)  # x, y, width, height (px): the near-entry window


def capture_toml(case):
    """The capture's ``capture.toml``, as the shared Mitsuba captures write it."""
    names = ", ".join(f'"stripe_{k:02d}.tiff"' for k in range(case["images"]))
    mid = case["height"] / 2
    return f"""format = "scatterscope-capture/1"

[camera]
pixel_size_mm = 0.5
black_level = 0.0

[medium]
region = [0, 0, 80, 60]
height_mm = {case["height"]}

[light]
entry = [[0.0, 10.0], [0.0, 50.0]]
direction_deg = 0.0
sheet_mm = [{mid - 0.5}, {mid + 0.5}]
black_level = {case["black"]}

[patterns]
kind = "stripes"
width_px = {case["width"]}
images = [{names}]
full = "full.tiff"
"""


def render(mi, cap, pattern, medium, spp, crop_spp, seed):
    """One image: the frame at ``spp``, the near-entry window at ``spp + crop_spp`` samples."""
    frame = np.array(mi.render(scene(mi, cap, pattern, spp, medium, "volpath"), seed=seed))[..., 0].astype(np.float64)
    if crop_spp:
        x, y, w, h = CROP
        near = scene(mi, cap, pattern, crop_spp, medium, "volpath", crop=CROP)
        window = np.array(mi.render(near, seed=seed + 100))[..., 0]
        frame[y:y + h, x:x + w] = (spp * frame[y:y + h, x:x + w] + crop_spp * window) / (spp + crop_spp)
    return frame


def make(mi, folder, case, spp, crop_spp, seed=0):
    """Render ``case`` into ``folder``: the capture and ``truth/truth.json``; image ``k`` on Mitsuba's seed
    ``seed + 1000 k`` (``seed + 8000`` the full image), ``+ 100`` over the window."""
    (folder / "truth").mkdir(parents=True)
    (folder / "capture.toml").write_text(capture_toml(case))
    medium = {k: case[k] for k in ("sigma_t", "albedo", "g")}
    # read_capture wants the images: placeholders, overwritten below
    blank = np.zeros((60, 80), np.float32)
    for name in ["full.tiff"] + [f"stripe_{k:02d}.tiff" for k in range(case["images"])]:
        tifffile.imwrite(folder / name, blank)
    cap = read_capture(folder)
    full = render(mi, cap, None, medium, spp, crop_spp, seed + 8000)
    tifffile.imwrite(folder / "full.tiff", full.astype(np.float32))
    for k, pattern in enumerate(cap.patterns()):
        lit = render(mi, cap, pattern, medium, spp, crop_spp, seed + 1000 * k)
        image = (1 - case["black"]) * lit + case["black"] * full
        tifffile.imwrite(folder / f"stripe_{k:02d}.tiff", image.astype(np.float32))
    truth = {"sigma_t_per_mm": medium["sigma_t"], "albedo": medium["albedo"], "g": medium["g"],
             "render": {"renderer": f"Mitsuba {mi.__version__}", "integrator": "volpath", "spp_full_frame": spp,
                        "spp_in_crop": spp + crop_spp, "crop_px": list(CROP), "seed": seed}}
    (folder / "truth" / "truth.json").write_text(json.dumps(truth, indent=1))


def analyze(folder):
    """``scatterscope analyze`` of ``folder``: (seconds, its first channel of result.json)."""
    out = folder.parent / f"{folder.name}-analysis"
    begin = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "scatterscope", "analyze", str(folder), "--no-report", "--out", str(out),
                           "--force"], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"unseen_renders: analyze {folder.name} failed: {done.stderr.strip() or done.stdout.strip()}")
    return time.perf_counter() - begin, json.loads((out / "result.json").read_text())["channels"][0]


def verdict(name, value, interval, truth):
    """A table row: the estimate, its error against the target, the interval and whether it holds the truth."""
    error, target = (value / truth - 1, 0.01) if name == "sigma_t" else (value - truth, {"albedo": 0.01, "g": 0.02}[name])
    shown = f"{100 * error:+.2f} %" if name == "sigma_t" else f"{error:+.4f}"
    lo, hi = interval
    return (f"{name} {value:.4f} ({shown}, {'within' if abs(error) <= target else 'MISSES'} the target) "
            f"[{lo:.4f}, {hi:.4f}] {'holds' if lo <= truth <= hi else 'MISSES'} {truth:g}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    p.add_argument("--spp", type=int, default=2048, help="samples per pixel over the frame")
    p.add_argument("--crop-spp", type=int, default=65536, help="samples per pixel added over the near-entry window")
    p.add_argument("--seed", type=int, default=0, help="Mitsuba's seeds start here (another draw of the renders)")
    p.add_argument("--out", help="keep the captures and analyses here (default: a temporary folder)")
    args = p.parse_args(argv)
    mi = load_mitsuba("unseen_renders")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        for name in args.cases:
            case, folder = CASES[name], root / (name if args.seed == 0 else f"{name}-seed{args.seed}")
            begin = time.perf_counter()
            if not (folder / "capture.toml").exists():
                make(mi, folder, case, args.spp, args.crop_spp, args.seed)
            rendered = time.perf_counter() - begin
            seconds, channel = analyze(folder)
            print(f"{name}: sigma_t {case['sigma_t']} /mm, albedo {case['albedo']}, g {case['g']}, tank {case['height']} mm, "
                  f"{case['width']}-px stripes x {case['images']}, black level {case['black']} "
                  f"(seed {args.seed}, rendered in {rendered:.0f} s, analysed in {seconds:.1f} s)", flush=True)
            for key in ("sigma_t", "albedo", "g"):
                print("  " + verdict(key, channel[key], channel["intervals_95"][key], case[key]), flush=True)


if __name__ == "__main__":
    main()
