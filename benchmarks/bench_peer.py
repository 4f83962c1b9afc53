"""Time to the medium: ``scatterscope analyze`` against Mitsuba 3 inverse rendering of the same capture.

The peer a researcher would reach for: the capture's tank rebuilt in
Mitsuba 3 from its ``capture.toml`` (the medium's box, index-matched, an
orthographic camera looking down, light travelling +x through a slit of
black plates that passes the light sheet and each pattern's lit stripes of
the entry), and ``sigma_t``, ``albedo`` and ``g`` fitted by gradient
descent (Adam, its rate falling tenfold over the run) through ``prbvolpath``
to the full image and a few stripe images, at a few samples per pixel a
step. Each step's values are kept with the time since the start; a method's
time to the medium is the time after which every later value stays within
1 % in ``sigma_t``, 0.01 in albedo and 0.02 in ``g`` of the truth
(``truth/truth.json``). scatterscope is timed as a user runs it: ``scatterscope
analyze CAPTURE`` in a process of its own, every output written. Both on
this machine's CPU, one after the other.

Mitsuba is a benchmark extra only (``pip install mitsuba``); its LLVM
variants need a recent libLLVM (``bench_mitsuba.py`` says which). Stripe captures
lit along their region's left wall at 0 degrees (the Mitsuba captures'
layout) only.

    python benchmarks/bench_peer.py [CAPTURE] [--steps 300] [--spp 32] [--shifts 0,2,4,6]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_mitsuba import load_mitsuba

from scatterscope import read_capture

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitsuba" / "milk-a"
KEYS = {"sigma_t": "tank.interior_medium.sigma_t.value.value", "albedo": "tank.interior_medium.albedo.value.value",
        "g": "tank.interior_medium.phase_function.g"}
BOUNDS = {"sigma_t": (1e-3, 10.0), "albedo": (0.0, 0.999), "g": (-0.95, 0.95)}


def lit_spans(pattern, length):
    """The entry's lit intervals ``[(u0, u1), ...]`` (px from its start) of a stripe ``pattern`` (``None``: all)."""
    if pattern is None:
        return [(0.0, length)]
    period, w, s = 2 * pattern.width, pattern.width, pattern.shift
    starts = s + period * np.arange(-1, int(length // period) + 2)
    return [(max(a, 0.0), min(a + w, length)) for a in starts if min(a + w, length) > max(a, 0.0)]


def plate(t, wall, ya, yb, za, zb):
    """A black rectangle 1 mm outside the entry wall at x = ``wall`` (mm), over ``[ya, yb] x [za, zb]``, normal along x."""
    return {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 0.0},
            "to_world": t().translate([wall - 1.0, (ya + yb) / 2, (za + zb) / 2]) @ t().rotate([0, 1, 0], 90)
            @ t().scale([(zb - za) / 2, (yb - ya) / 2, 1])}


def scene(mi, cap, pattern, spp, medium, integrator="prbvolpath", crop=None):
    """The capture's tank in Mitsuba, lengths in mm, under ``pattern`` (``None``: the full image); ``crop``
    ``(x, y, width, height)`` px renders that window of the frame only."""
    t = mi.ScalarTransform4f
    px, geo = cap.pixel_size_mm, cap.geometry
    x0, y0, x1, y1 = (v * px for v in geo.region)
    (ex, ey0), (_, ey1) = geo.entry
    z0, z1 = cap.sheet_mm or (0.0, cap.height_mm)
    width, depth = x1 - x0, cap.height_mm
    far = 10 * max(width, y1 - y0)

    edges = [y0 - far] + [ey0 * px + u * px for span in lit_spans(pattern, ey1 - ey0) for u in span] + [y1 + far]
    plates = {f"dark_{k}": plate(t, x0, a, b, z0, z1) for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])) if b > a}
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    window = {} if crop is None else dict(zip(("crop_offset_x", "crop_offset_y", "crop_width", "crop_height"), crop))
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": -1, "rr_depth": 5},
        # up = -y and x mirrored back: row i is y in [y0 + i px, y0 + (i + 1) px), column j x likewise (truth.json)
        "sensor": {"type": "orthographic",
                   "to_world": t().look_at(origin=[cx, cy, depth + 10], target=[cx, cy, 0], up=[0, -1, 0])
                   @ t().scale([-width / 2, width / 2, 1]),
                   "film": {"type": "hdrfilm", "width": geo.nx, "height": geo.ny, "rfilter": {"type": "box"},
                            "pixel_format": "luminance", **window},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "tank": {"type": "cube", "to_world": t().translate([cx, cy, depth / 2]) @ t().scale([width / 2, (y1 - y0) / 2, depth / 2]),
                 "bsdf": {"type": "null"},
                 "interior": {"type": "homogeneous", "sigma_t": medium["sigma_t"], "albedo": medium["albedo"],
                              "phase": {"type": "hg", "g": medium["g"]}}},
        "sun": {"type": "directional", "direction": [1, 0, 0], "irradiance": 1.0},
        "below": plate(t, x0, y0 - far, y1 + far, -far, z0), "above": plate(t, x0, y0 - far, y1 + far, z1, far),
        **plates})


def within(values, truth):
    return (abs(values["sigma_t"] / truth["sigma_t"] - 1) <= 0.01 and abs(values["albedo"] - truth["albedo"]) <= 0.01
            and abs(values["g"] - truth["g"]) <= 0.02)


def time_to(history, truth):
    """The time after which every value of ``history`` ``[(seconds, values), ...]`` is within (``None``: the last is
    not), and the time it first was (``None``: never)."""
    stays = first = None
    for seconds, values in history:
        if not within(values, truth):
            stays = None
        elif stays is None:
            stays = seconds
            first = seconds if first is None else first
    return stays, first


def peer(cap, truth, steps, spp, shifts, start, lr):
    """Mitsuba's gradient descent: ``[(seconds, values)]`` after each step."""
    mi = load_mitsuba("bench_peer")
    import drjit as dr

    patterns = cap.patterns()
    targets = [None] + list(shifts)
    images = [cap.full_image()[..., 0]] + [cap.read(cap.images[k])[0][..., 0] for k in shifts]
    black = cap.projector_black
    scenes = [scene(mi, cap, None if k is None else patterns[k], spp, start) for k in targets]
    opt = mi.ad.Adam(lr=lr)
    for name, key in KEYS.items():
        opt[key] = mi.Float(start[name])
    history, begin = [], time.perf_counter()
    for step in range(steps):
        opt.set_learning_rate(lr * 0.1 ** (step / max(steps - 1, 1)))
        rendered = []
        for k, sc in enumerate(scenes):
            params = mi.traverse(sc)
            for key in KEYS.values():
                params[key] = opt[key]
            params.update()
            rendered.append(mi.render(sc, params, spp=spp, seed=step * len(scenes) + k)[..., 0])
        loss = 0.0
        for k, (image, target) in enumerate(zip(rendered, images)):
            model = image if k == 0 else (1 - black) * image + black * rendered[0]
            loss += dr.mean(dr.square(model - mi.TensorXf(target))) / float(np.mean(target)) ** 2
        dr.backward(loss)
        opt.step()
        for name, key in KEYS.items():
            opt[key] = dr.clip(opt[key], *BOUNDS[name])
        history.append((time.perf_counter() - begin, {name: float(opt[key][0]) for name, key in KEYS.items()}))
        if step % 10 == 0 or step == steps - 1:
            print(f"  step {step:3d} {history[-1][0]:6.1f} s  " + "  ".join(f"{n} {v:.4f}" for n, v in history[-1][1].items()),
                  flush=True)
    return history


def ours(capture):
    """``scatterscope analyze`` as a user runs it: (seconds, values)."""
    with tempfile.TemporaryDirectory() as tmp:
        begin = time.perf_counter()
        subprocess.run([sys.executable, "-m", "scatterscope", "analyze", str(capture), "--out", f"{tmp}/out"], check=True,
                       capture_output=True)
        seconds = time.perf_counter() - begin
        channel = json.loads(Path(f"{tmp}/out/result.json").read_text())["channels"][0]
    return seconds, {name: channel[name] for name in KEYS}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("capture", nargs="?", default=str(DEFAULT))
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--spp", type=int, default=32)
    p.add_argument("--shifts", default="0,2,4,6", help="the stripe images fitted beside the full one")
    p.add_argument("--lr", type=float, default=0.02, help="Adam's first rate; it falls tenfold over the steps")
    p.add_argument("--start", default="0.75,0.5,0.0", help="sigma_t (1/mm), albedo, g where the descent starts")
    args = p.parse_args(argv)
    cap = read_capture(args.capture)
    if cap.kind != "stripes" or cap.geometry.direction_deg != 0 or cap.geometry.entry[0][0] != cap.geometry.region[0]:
        sys.exit("bench_peer: the scene is built for stripe captures lit along the left wall at 0 degrees")
    record = json.loads((Path(args.capture) / "truth" / "truth.json").read_text())
    truth = {"sigma_t": record["sigma_t_per_mm"], "albedo": record["albedo"], "g": record["g"]}
    start = dict(zip(KEYS, (float(v) for v in args.start.split(","))))
    shifts = [int(v) for v in args.shifts.split(",")]
    print(f"{Path(args.capture).name}: truth {truth}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"Mitsuba 3 prbvolpath, Adam from {start}, {args.steps} steps at {args.spp} spp on the full image and stripes {shifts}")
    history = peer(cap, truth, args.steps, args.spp, shifts, start, args.lr)
    seconds, values = ours(args.capture)
    theirs, first = time_to(history, truth)
    print(f"\n{'method':32s} {'time to within':>15s} {'wall':>8s} {'sigma_t':>8s} {'albedo':>7s} {'g':>7s}")
    print(f"{'scatterscope analyze':32s} {(f'{seconds:.1f} s' if within(values, truth) else 'not within'):>15s} "
          f"{seconds:7.1f}s {values['sigma_t']:8.4f} {values['albedo']:7.4f} {values['g']:7.4f}")
    last = history[-1][1]
    print(f"{'Mitsuba 3 inverse rendering':32s} {(f'{theirs:.1f} s' if theirs is not None else 'not within'):>15s} "
          f"{history[-1][0]:7.1f}s {last['sigma_t']:8.4f} {last['albedo']:7.4f} {last['g']:7.4f}")
    print(f"Mitsuba first within after {first:.1f} s" if first is not None else "Mitsuba never within")
    if within(values, truth):
        print(f"ratio (Mitsuba / scatterscope, time to within): {theirs / seconds:.1f}" if theirs is not None else
              f"ratio: over {history[-1][0] / seconds:.1f} (Mitsuba not within at its last step)")


if __name__ == "__main__":
    main()
