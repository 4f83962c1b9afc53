"""The slab's second order two ways, in the same run: deterministic (``slab_second``) against the Monte Carlo's.

milk-a's tank (80 x 60 px, 8 px deep, the sheet at 3-5 px; sigma_t 0.25/px, albedo 0.8), the camera overhead,
``g`` 0.3 and 0.8, under full light and a 4-px stripe. For each: the time of ``slab_second`` at its defaults and
at a finer quadrature (32 x 32 sources a pixel, 8192 directions, 4 heights), the defaults' error against the
finer one on 4 x 4 px blocks, and the Monte Carlo's second order (``render_slab``, 2 orders, 4e6 photons, 32
batches): its time, its blocks' noise, and the photons at which that noise would equal the defaults' error.
Last, the share of the separated multiple scattering's Monte Carlo variance that the second order carries in
the analysis' final model of milk-a (8 stripes, 24 orders, 2e6 photons; 4 x 4 blocks, the lit ones). Times are
medians of ``--runs``.

    python benchmarks/bench_second_order.py [--runs 5]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from scatterscope import Geometry, Medium, Pattern
from scatterscope.analysis import capture_slab
from scatterscope.capture import read_capture
from scatterscope.fit.models import SlabCaptureModel
from scatterscope.transport.slab import Slab, render_slab, slab_second

MILK_A = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitsuba" / "milk-a"
FINE = dict(sub=4, points=8, directions=8192, heights=4)


def blocks(image, side=4):
    rows, cols = image.shape[-2] // side, image.shape[-1] // side
    return image[..., :rows * side, :cols * side].reshape(*image.shape[:-2], rows, side, cols, side).sum(axis=(-3, -1))


def timed(run, runs):
    run()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - start)
    return out, statistics.median(times)


def case(g, pattern, runs):
    geo, slab, medium = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0), Slab(8.0, (3.0, 5.0)), Medium(0.25, 0.8, g)
    exact, t_exact = timed(lambda: slab_second(medium, geo, slab=slab, pattern=pattern), runs)
    fine, t_fine = timed(lambda: slab_second(medium, geo, slab=slab, pattern=pattern, **FINE), runs)
    photons = 4_000_000
    mc, t_mc = timed(lambda: render_slab(medium, geo, slab=slab, bounces=2, pattern=pattern, photons=photons, batches=32,
                                         keep_batches=True), runs)
    ref, ours = blocks(fine), blocks(exact)
    batch = blocks(mc.batch_images[:, 1].astype(float)) * medium.sigma_s ** 2
    mean, stderr = batch.mean(axis=0), batch.std(axis=0, ddof=1) / math.sqrt(len(batch))
    lit = ref > 0.02 * ref.max()
    error = np.sqrt(np.mean(((ours - ref)[lit] / ref[lit]) ** 2))
    noise = float(np.median(stderr[lit] / mean[lit]))
    z = (ours - mean)[lit] / stderr[lit]
    return {"t_exact": t_exact, "t_fine": t_fine, "t_mc": t_mc, "error": error, "max": float(np.abs((ours - ref)[lit] / ref[lit]).max()),
            "sum": ours.sum() / ref.sum() - 1.0, "noise": noise, "equal": photons * (noise / error) ** 2,
            "z_rms": float(np.sqrt(np.mean(z ** 2)))}


def second_order_share():
    """The share of the final model's IM variance (4 x 4 blocks, the lit ones) that its second order carries."""
    capture = read_capture(MILK_A)
    model = SlabCaptureModel(capture.geometry, capture.patterns(), "fit", 24, capture_slab(capture), photons=2_000_000)
    sigma_t, sigma_s, g = 0.25, 0.2, 0.3
    model.anchor(sigma_t, g)
    batches = model.batch_pattern_images(sigma_t, g, 0.0)
    held = batches.copy()
    held[:, :, 1] = batches[:, :, 1].mean(axis=0)
    parts = [np.array([blocks(np.nan_to_num(model.separate_bounces(b, sigma_s)[1])) for b in x]) for x in (batches, held)]
    lit = parts[0].mean(axis=0) > 0.05 * parts[0].mean(axis=0).max()
    return 1.0 - parts[1].var(axis=0, ddof=1)[lit].sum() / parts[0].var(axis=0, ddof=1)[lit].sum()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)
    args = p.parse_args(argv)
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, medians of {args.runs}")
    print("| g | light | slab_second s | finer s | its error, blocks rms (largest, sum) | Monte Carlo 4e6 s | its blocks' "
          "noise | photons for that noise to equal the error | z rms against it |")
    print("|---|---|---|---|---|---|---|---|---|")
    for g in (0.3, 0.8):
        for name, pattern in (("full", None), ("4-px stripe", Pattern(4.0, 2.0))):
            r = case(g, pattern, args.runs)
            print(f"| {g} | {name} | {r['t_exact']:.3f} | {r['t_fine']:.3f} | {100 * r['error']:.3f} % "
                  f"({100 * r['max']:.2f} %, {100 * r['sum']:+.3f} %) | {r['t_mc']:.3f} | {100 * r['noise']:.2f} % | "
                  f"{r['equal']:.1e} | {r['z_rms']:.2f} |")
    print(f"\nthe second order's share of the final model's IM variance (milk-a, 2e6 photons): {second_order_share():.2f}")


if __name__ == "__main__":
    main()
