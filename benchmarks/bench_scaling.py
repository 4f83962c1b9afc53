"""How ``scatterscope analyze`` grows with the capture: wall time and peak memory from 80 x 60 to 1280 x 960 px.

One plane-model capture of 80 x 60 px (0.5 mm, 8-px stripes, camera noise)
is simulated, then enlarged ``k`` times by repeating each pixel (the same
medium on a finer camera: pixel size / k, stripes k times wider), written as
16-bit TIFF. Each size is analysed ``--runs`` times by the command line in a
process of its own, as a user runs it (``--no-report`` unless ``--report``),
its peak resident memory read by the process itself. Prints the median wall
time, the peak, the binning ``analyze`` chose, the estimates, and the
exponent of time and memory against the pixel count between consecutive
sizes. ``--baseline K ...`` also analyses those sizes with ``--binning 1``
(every pixel, as before the analysis binned), in the same run.

    python benchmarks/bench_scaling.py [--runs 3] [--factors 1 2 4 8 16] [--baseline 2] [--report]

A camera-sized capture, 20 images of 4000 x 3000 px in 16-bit PNG (``--slab``: a capture of the slab model
instead, a tank 4 mm deep lit between 1.5 and 2.5 mm, by its Monte Carlo):

    python benchmarks/bench_scaling.py --runs 1 --factors 50 --shifts 19 --png --report [--slab]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from scatterscope.capture import read_capture, write_capture
from scatterscope.cli import main as cli
from scatterscope.geometry import Geometry
from scatterscope.store import write_png, write_toml

# runs the command and reports its own peak resident memory (kB on Linux) on its last line of stderr
CHILD = ("import resource, sys\nfrom scatterscope.cli import main\ncode = main(sys.argv[1:])\n"
         "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\nsys.exit(code)")


def enlarged(base, k, folder, png=False):
    """``base`` seen by a camera with ``k`` x ``k`` pixels for each of its own (each pixel repeated), in TIFF or PNG."""
    if k == 1 and not png:
        return base.folder
    folder.mkdir()
    suffix = "png" if png else "tiff"
    geo = base.geometry
    (ax, ay), (bx, by) = geo.entry
    x0, y0, x1, y1 = geo.region
    big = Geometry((k * x0, k * y0, k * x1, k * y1), ((k * ax, k * ay), (k * bx, k * by)), geo.direction_deg,
                   (k * geo.shape[0], k * geo.shape[1]))
    paths = base.named_images()
    plan = replace(base, folder=folder, geometry=big, shape=big.shape, raw_shape=None, width_px=k * base.width_px,
                   pixel_size_mm=base.pixel_size_mm / k, images=tuple(folder / f"{p.stem}.{suffix}" for p in base.images),
                   full=folder / f"{base.full.stem}.{suffix}")
    raw = {}
    for path, new in zip(paths, plan.named_images()):
        image = base._decoded(path, "images")
        raw[new] = np.repeat(np.repeat(image, k, axis=0), k, axis=1)[..., 0]
    if not png:
        write_capture(folder, plan, raw)
        return folder
    for new, image in raw.items():
        write_png(new, image)
    write_toml(folder / "capture.toml", {"format": "scatterscope-capture/1", **plan.description()})
    return folder


def measured(argv, src=None):
    """``scatterscope ARGV`` in a process of its own (with ``src`` first on its path: another commit's tree):
    wall seconds and peak resident MB."""
    start = time.perf_counter()
    env = None if src is None else {**os.environ, "PYTHONPATH": str(src)}
    done = subprocess.run([sys.executable, "-c", CHILD, *map(str, argv)], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"scatterscope {' '.join(map(str, argv))} failed: {done.stderr.strip().splitlines()[-1]}")
    return wall, int(done.stderr.strip().splitlines()[-1].split()[1]) / 1024


def analyse(capture, out, report, extra=()):
    wall, peak_mb = measured(["analyze", capture, "--out", out, "--force", *extra] + ([] if report else ["--no-report"]))
    return wall, peak_mb, json.loads((out / "result.json").read_text())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--factors", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    p.add_argument("--baseline", type=int, nargs="*", default=[], help="factors also analysed with --binning 1")
    p.add_argument("--report", action="store_true", help="write the report and figures too")
    p.add_argument("--shifts", type=int, default=8, help="pattern images of the capture (a full image besides)")
    p.add_argument("--png", action="store_true", help="16-bit PNG images (default TIFF)")
    p.add_argument("--slab", action="store_true", help="simulate the slab model (a 4 mm tank) instead of the plane")
    args = p.parse_args()
    tank = ["--model", "slab", "--height", "4", "--sheet", "1.5,2.5"] if args.slab else []
    print("| capture (px) | binning | analysed grid | wall s (median) | peak MB (median) | sigma_t 1/mm [95 %] | albedo | g |"
          " time exponent | memory exponent |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        assert cli(["simulate", "--sigma-t", "0.3", "--albedo", "0.8", "--g", "0.3", "--size", "80x60", "--width", "8",
                    "--shifts", str(args.shifts), "--seed", "1", "--out", str(root / "base"), *tank]) == 0
        base = read_capture(root / "base")
        previous = None
        for k in args.factors:
            folder = enlarged(base, k, root / f"x{k}", args.png)
            runs = [analyse(folder, root / f"an{k}", args.report) for _ in range(args.runs)]
            wall, peak = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
            record = runs[-1][2]
            ch, grid = record["channels"][0], record["grid"]
            pixels = (80 * k) * (60 * k)
            slopes = "| |"
            if previous is not None:
                step = math.log(pixels / previous[0])
                slopes = f"{math.log(wall / previous[1]) / step:.2f} | {math.log(peak / previous[2]) / step:.2f} |"
            lo, hi = ch["intervals_95"]["sigma_t"]
            print(f"| {80 * k} x {60 * k} | {grid['binning']} | {record['geometry']['shape'][1]} x {record['geometry']['shape'][0]} "
                  f"| {wall:.1f} | {peak:.0f} | {ch['sigma_t']:.4f} [{lo:.4f}, {hi:.4f}] | {ch['albedo']:.4f} | {ch['g']:.4f} | {slopes}",
                  flush=True)
            previous = (pixels, wall, peak)
            if k in args.baseline:
                runs = [analyse(folder, root / f"an{k}-1", args.report, ["--binning", "1"]) for _ in range(args.runs)]
                ch = runs[-1][2]["channels"][0]
                lo, hi = ch["intervals_95"]["sigma_t"]
                full_wall, full_peak = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
                print(f"| {80 * k} x {60 * k}, --binning 1 | 1 | {80 * k} x {60 * k} | {full_wall:.1f} "
                      f"(binned: {wall / full_wall:.2f} of it) | {full_peak:.0f} (binned: {peak / full_peak:.2f}) "
                      f"| {ch['sigma_t']:.4f} [{lo:.4f}, {hi:.4f}] | {ch['albedo']:.4f} | {ch['g']:.4f} | | |", flush=True)


if __name__ == "__main__":
    main()
