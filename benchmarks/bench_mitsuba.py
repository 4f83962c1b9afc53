"""Per-bounce slab images I_1..I_6 at about 1 % noise: scatterscope's Monte Carlo against Mitsuba 3.

The milk-a tank (80 x 60 px of 0.5 mm, 4 mm deep, a 1 mm sheet at mid-depth,
sigma_t 0.5/mm, albedo 0.8, g 0.3) under full illumination. Mitsuba renders
it with ``volpath`` (``llvm_ad_mono``): a collimated light through a slit of
black plates, an index-matched box, an orthographic camera; bounce ``k`` is
``render(max_depth=k+1) - render(max_depth=k)`` with one seed, as the
captures' truth was made. Mitsuba is a benchmark dependency only:
``pip install mitsuba`` and a libLLVM (Debian's ``libllvm19`` for Mitsuba
3.9, whose kernels LLVM 15 and 16 cannot compile; set ``DRJIT_LIBLLVM_PATH``
if it is elsewhere).

Noise: the relative L2 of each bounce image over the lit band (rows 10-49,
columns 0-19), from two independent runs (Mitsuba) or the batches
(scatterscope). Monte Carlo time to a given noise grows as noise^-2, so
each renderer's time to 1 % in a bounce is its measured time at a pilot
effort times (noise / 1 %)^2; the speed-up is the ratio of those, per
bounce (equal-noise comparison). scatterscope is also run once at the
effort its pilot predicts for 1 % in the noisiest of ``I_2..I_6``, to check
the prediction. Mitsuba at 1 % would take hours here, so it is not run
there. scatterscope's ``I_1`` is the closed form (no noise).

    python benchmarks/bench_mitsuba.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from scatterscope import Geometry, Medium
from scatterscope.transport.slab import Slab, render_slab

LIBLLVM = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"
BAND = (slice(10, 50), slice(0, 20))
TARGET = 0.01
GEO = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)
SLAB = Slab(8.0, (3.0, 5.0))
SIGMA_T, ALBEDO, G = 0.5, 0.8, 0.3  # 1/mm


def load_mitsuba(who="bench_mitsuba"):
    """Mitsuba 3 in its ``llvm_ad_mono`` variant, or the script's exit saying what is missing."""
    os.environ.setdefault("DRJIT_LIBLLVM_PATH", LIBLLVM)
    try:
        import mitsuba as mi
    except ImportError:
        sys.exit(f"{who}: Mitsuba is not installed (pip install mitsuba); nothing measured")
    mi.set_variant("llvm_ad_mono")
    return mi


def _scene(mi, depth, spp):
    t = mi.ScalarTransform4f

    def plate(y0, y1, z0, z1):  # black, at x = -1 mm, normal along x
        return {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 0.0},
                "to_world": t().translate([-1.0, (y0 + y1) / 2, (z0 + z1) / 2]) @ t().rotate([0, 1, 0], 90)
                @ t().scale([(z1 - z0) / 2, (y1 - y0) / 2, 1])}

    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": depth, "rr_depth": 5},
        "sensor": {"type": "orthographic",
                   "to_world": t().look_at(origin=[20, 15, 10], target=[20, 15, 0], up=[0, 1, 0]) @ t().scale([20, 20, 1]),
                   "film": {"type": "hdrfilm", "width": 80, "height": 60, "rfilter": {"type": "box"},
                            "pixel_format": "luminance"},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "tank": {"type": "cube", "to_world": t().translate([20, 15, 2]) @ t().scale([20, 15, 2]), "bsdf": {"type": "null"},
                 "interior": {"type": "homogeneous", "sigma_t": SIGMA_T, "albedo": ALBEDO,
                              "phase": {"type": "hg", "g": G}}},
        "sun": {"type": "directional", "direction": [1, 0, 0], "irradiance": 1.0},
        # the slit: the sheet z in [1.5, 2.5] mm, the entry y in [5, 25] mm
        "below": plate(-50, 80, -50, 1.5), "above": plate(-50, 80, 2.5, 50),
        "left": plate(-50, 5, 1.5, 2.5), "right": plate(25, 80, 1.5, 2.5)})


def mitsuba_bounces(mi, spp, seed):
    """``(6, 60, 80)`` bounce images and the seconds the seven renders took."""
    start = time.perf_counter()
    totals = [np.zeros((60, 80))] + [np.array(mi.render(_scene(mi, d, spp), spp=spp, seed=seed))[..., 0]
                                     for d in range(2, 8)]
    seconds = time.perf_counter() - start
    return np.diff(np.stack(totals), axis=0), seconds


def ours(photons, seed=0):
    start = time.perf_counter()
    b = render_slab(Medium(SIGMA_T / 2, 1.0, G), GEO, slab=SLAB, bounces=6, photons=photons, seed=seed)
    seconds = time.perf_counter() - start
    return b.images(ALBEDO * SIGMA_T / 2), b.stderr(ALBEDO * SIGMA_T / 2), seconds


def relative(noise, images):
    return np.array([np.linalg.norm(n[BAND]) / np.linalg.norm(i[BAND]) for n, i in zip(noise, images)])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3, help="timed pilot runs of scatterscope (Mitsuba: the two noise runs)")
    p.add_argument("--pilot-spp", type=int, default=1024)
    p.add_argument("--pilot-photons", type=int, default=1_000_000)
    args = p.parse_args(argv)
    mi = load_mitsuba()

    ours(20_000)  # compile
    runs = [ours(args.pilot_photons, seed=s) for s in range(args.repeats)]
    t_ours = float(np.median([r[2] for r in runs]))
    n_ours = relative(runs[0][1], runs[0][0])
    (a, t_a), (b, t_b) = mitsuba_bounces(mi, args.pilot_spp, 1), mitsuba_bounces(mi, args.pilot_spp, 2)
    t_mi = float(np.median([t_a, t_b]))
    n_mi = relative((a - b) / math.sqrt(2), (a + b) / 2)
    photons = int(args.pilot_photons * (n_ours[1:].max() / TARGET) ** 2)
    check, check_err, t_check = ours(photons, seed=7)

    to_ours = t_ours * (n_ours / TARGET) ** 2
    to_mi = t_mi * (n_mi / TARGET) ** 2
    print("milk-a tank, I_1..I_6, noise over rows 10-49, columns 0-19 (2 threads each)")
    print(f"scatterscope render_slab, {args.pilot_photons:.0e} photons: {t_ours:.2f} s (median of {args.repeats}), "
          "noise " + " ".join(f"{v:.4f}" for v in n_ours))
    print(f"Mitsuba 3 volpath llvm_ad_mono, {args.pilot_spp} spp x 7 renders: {t_mi:.2f} s (median of 2), "
          "noise " + " ".join(f"{v:.4f}" for v in n_mi))
    print(f"scatterscope at the predicted {photons:.3g} photons: {t_check:.2f} s, noise "
          + " ".join(f"{v:.4f}" for v in relative(check_err, check)))
    print(f"{'bounce':>6s} {'ours to 1 % (s)':>16s} {'Mitsuba to 1 % (s)':>19s} {'speed-up':>9s}")
    for k in range(1, 6):
        print(f"{k + 1:6d} {to_ours[k]:16.2f} {to_mi[k]:19.0f} {to_mi[k] / to_ours[k]:8.0f}x")
    print(f"I_1: Mitsuba {to_mi[0]:.0f} s to 1 %; ours is the closed form")
    scale = float(a[0][BAND].sum() / runs[0][0][0][BAND].sum())
    model = [np.linalg.norm(m[BAND] / scale - o[BAND]) / np.linalg.norm(o[BAND]) for m, o in zip((a + b) / 2, check)]
    print(f"Mitsuba's I_1 / ours over the band: {scale:.4f}; relative L2 of Mitsuba / scale - ours per bounce "
          "(Mitsuba's noise included): " + " ".join(f"{v:.4f}" for v in model))


if __name__ == "__main__":
    main()
