"""A camera that is not overhead, end to end: Mitsuba 3 renders through a tilted pinhole, then calibrate, init, analyze.

The milk-a tank (40 x 30 x 4 mm, sigma_t 0.5/mm, albedo 0.8, g 0.3, a 1 mm
sheet at mid-depth, 4-px stripes of 0.5 mm shifted by 1 px, light along +x
through a slit of black plates, as ``bench_peer.py`` builds it) seen by a
pinhole camera ``--distance`` mm from the tank's centre, tilted ``--tilt``
degrees about the x axis (toward -y), and a checkerboard of 8 x 6 squares
of 5 mm lying at the sheet's height in the empty tank, rendered by the same
camera. The raw images go through ``scatterscope calibrate`` (the board,
with the lens' focal length in raw pixels, so that it gives the camera's
centre), ``init --rectify`` and ``analyze``, as a user's would, once with
the camera's pose in the slab model and once viewing every pixel straight
down (``--overhead``); the estimates are compared with the truth (issue 18).
Mitsuba is a benchmark extra (``bench_mitsuba.py`` says which libLLVM).

    python benchmarks/tilted_camera.py [--tilt 10] [--spp 1024] [--size 200x150] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tifffile
from bench_mitsuba import load_mitsuba
from bench_peer import lit_spans, plate

from scatterscope import Pattern

TANK = (40.0, 30.0, 4.0)  # mm
SHEET = (1.5, 2.5)
ENTRY = (5.0, 25.0)  # mm along y, at x = 0
PIXEL = 0.5
MEDIUM = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3}
BOARD = (8, 6)  # squares of 5 mm: the tank's outline


def camera(mi, tilt, distance, size, spp, orthographic=False):
    """A pinhole (or an orthographic camera) whose image spans 1.24 times the tank's width at the sheet."""
    t = mi.ScalarTransform4f
    cx, cy, z = TANK[0] / 2, TANK[1] / 2, SHEET[0] / 2 + SHEET[1] / 2
    a = math.radians(tilt)
    origin = [cx, cy - distance * math.sin(a), z + distance * math.cos(a)]
    view = t().look_at(origin=origin, target=[cx, cy, z], up=[0, 1, 0])
    lens = ({"type": "orthographic", "to_world": view @ t().scale([0.62 * TANK[0], 0.62 * TANK[0], 1])} if orthographic else
            {"type": "perspective", "fov": 2 * math.degrees(math.atan(0.62 * TANK[0] / distance)), "fov_axis": "x",
             "to_world": view})
    return {**lens,
            "film": {"type": "hdrfilm", "width": size[0], "height": size[1], "rfilter": {"type": "box"},
                     "pixel_format": "luminance"},
            "sampler": {"type": "independent", "sample_count": spp}}


def tank(mi, sensor, pattern):
    """The medium under ``pattern`` (``None``: every entry ray lit)."""
    t = mi.ScalarTransform4f
    far = 400.0
    spans = lit_spans(pattern, (ENTRY[1] - ENTRY[0]) / PIXEL)
    edges = [-far] + [ENTRY[0] + u * PIXEL for span in spans for u in span] + [far]
    dark = {f"dark_{k}": plate(t, 0.0, a, b, *SHEET) for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])) if b > a}
    w, h, d = TANK
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "volpath", "max_depth": -1, "rr_depth": 5}, "sensor": sensor,
        "tank": {"type": "cube", "to_world": t().translate([w / 2, h / 2, d / 2]) @ t().scale([w / 2, h / 2, d / 2]),
                 "bsdf": {"type": "null"},
                 "interior": {"type": "homogeneous", "sigma_t": MEDIUM["sigma_t"], "albedo": MEDIUM["albedo"],
                              "phase": {"type": "hg", "g": MEDIUM["g"]}}},
        "sun": {"type": "directional", "direction": [1, 0, 0], "irradiance": 1.0},
        "below": plate(t, 0.0, -far, far, -far, SHEET[0]), "above": plate(t, 0.0, -far, far, SHEET[1], far), **dark})


def board(mi, sensor):
    """The empty tank with the checkerboard at the sheet's height, lit evenly."""
    t = mi.ScalarTransform4f
    w, h = TANK[:2]
    check = {"type": "checkerboard", "color0": 0.05, "color1": 0.9,
             "to_uv": t().scale([BOARD[0] / 2, BOARD[1] / 2, 1])}
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2}, "sensor": sensor,
        "board": {"type": "rectangle", "to_world": t().translate([w / 2, h / 2, sum(SHEET) / 2]) @ t().scale([w / 2, h / 2, 1]),
                  "bsdf": {"type": "diffuse", "reflectance": check}},
        "sky": {"type": "constant", "radiance": 1.0}})


def render(mi, scene, spp, seed):
    return np.array(mi.render(scene, spp=spp, seed=seed))[..., 0].astype(np.float32)


def cli(*args):
    done = subprocess.run([sys.executable, "-m", "scatterscope", *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"tilted_camera: scatterscope {args[0]} failed: {done.stderr.strip() or done.stdout.strip()}")
    return done.stdout


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tilt", type=float, default=10.0, help="degrees from overhead")
    p.add_argument("--distance", type=float, default=150.0, help="mm from the camera to the tank's centre")
    p.add_argument("--spp", type=int, default=1024)
    p.add_argument("--size", default="200x150", help="the raw images, px")
    p.add_argument("--orthographic", action="store_true", help="a telecentric camera instead of the pinhole")
    p.add_argument("--out", help="keep the capture folder here (default: a temporary one)")
    args = p.parse_args(argv)
    mi = load_mitsuba("tilted_camera")
    size = tuple(int(v) for v in args.size.split("x"))
    sensor = camera(mi, args.tilt, args.distance, size, args.spp, args.orthographic)
    patterns = [Pattern(4.0, float(k), "stripes") for k in range(8)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.out or tmp) / f"{'orthographic' if args.orthographic else 'pinhole'}-{args.tilt:g}"
        folder.mkdir(parents=True, exist_ok=False)
        start = time.perf_counter()
        shot = render(mi, board(mi, sensor), 64, 1)
        tifffile.imwrite(folder / "board.tiff", shot)
        for k, pattern in enumerate([None] + patterns):
            name = "full.tiff" if pattern is None else f"stripe_{k - 1:02d}.tiff"
            tifffile.imwrite(folder / name, render(mi, tank(mi, sensor, pattern), args.spp, 100 + k))
        rendered = time.perf_counter() - start
        focal = [] if args.orthographic else ["--focal-px", size[0] / 2 * args.distance / (0.62 * TANK[0])]
        print(cli("calibrate", folder / "board.tiff", "--board", f"{BOARD[0]}x{BOARD[1]}", "--square-mm", 5,
                  "--pixel-size", PIXEL, *focal, "--out", folder / "rectify.toml"))
        print(cli("init", folder, "--images", "stripe_*.tiff", "--full", "full.tiff", "--rectify", folder / "rectify.toml",
                  "--height", TANK[2], "--sheet", f"{SHEET[0]},{SHEET[1]}"))
        channels = {}
        for views in (["--overhead"], []) if focal else (["--overhead"],):
            result = folder.parent / f"{folder.name}-analysis{''.join(views)}"
            cli("analyze", folder, "--no-report", "--out", result, *views)
            record = json.loads((result / "result.json").read_text())
            channels[record["camera"]["model_views"]] = record["channels"][0]
    lens = "orthographic" if args.orthographic else f"pinhole {args.distance:g} mm away"
    print(f"tilt {args.tilt:g} deg, {lens}, {size[0]} x {size[1]} raw px, {args.spp} spp "
          f"({rendered:.0f} s to render); truth {MEDIUM}")
    for views, channel in channels.items():
        print(f" the model viewing every pixel {views}:")
        for name in ("sigma_t", "albedo", "g"):
            lo, hi = channel["intervals_95"][name]
            held = "holds" if lo <= MEDIUM[name] <= hi else "MISSES"
            print(f"  {name:8s} {channel[name]:.4f} [{lo:.4f}, {hi:.4f}]  truth {MEDIUM[name]:.4f}: the interval {held} it")


if __name__ == "__main__":
    main()
