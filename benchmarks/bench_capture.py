"""Peak memory and time of reading a large capture: streaming extrema against the full stack.

A 20-image 4096 x 3000 16-bit grey capture (the issue's size) is written to a
temporary folder; ``Capture.extrema`` (streaming) and ``Capture.stack``
(everything in memory) are each measured with ``tracemalloc`` (NumPy reports
its buffers to it). Times are medians of several runs, given as a ratio to
decoding the same TIFFs with ``tifffile.imread`` in the same run (the I/O floor).

    python benchmarks/bench_capture.py [--images 20] [--size 4096x3000] [--runs 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import tifffile

from scatterscope.capture import Capture, read_capture, write_capture
from scatterscope.geometry import Geometry


def make_capture(folder, n, cols, rows):
    geo = Geometry((0, 0, cols, rows), ((0.0, rows / 6), (0.0, 5 * rows / 6)), 0.0)
    plan = Capture(folder, geo, 0.5, saturation=65535.0, width_px=4.0,
                   images=tuple(folder / f"stripe_{k:02d}.tiff" for k in range(n)))
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 60000, (rows, cols), dtype=np.uint16) for _ in range(n)]
    write_capture(folder, plan, dict(zip(plan.images, frames)))


def measure(fn):
    tracemalloc.start()
    start = time.perf_counter()
    fn()
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return seconds, peak


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--images", type=int, default=20)
    p.add_argument("--size", default="4096x3000")
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    cols, rows = (int(v) for v in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        make_capture(folder, args.images, cols, rows)
        cap = read_capture(folder)
        cases = {
            "tifffile.imread each (floor)": lambda: [tifffile.imread(p) for p in cap.images],
            "Capture.extrema (streaming)": cap.extrema,
            "Capture.stack (all in memory)": cap.stack,
        }
        results = {name: [measure(fn) for _ in range(args.runs)] for name, fn in cases.items()}
    frame_mb = rows * cols * 2 / 1e6
    floor = statistics.median(s for s, _ in results["tifffile.imread each (floor)"])
    print(f"{args.images} images of {cols} x {rows} uint16 ({frame_mb:.1f} MB each, {args.images * frame_mb:.0f} MB raw), "
          f"{platform.processor() or platform.machine()}, {args.runs} runs")
    print(f"{'case':34s} {'median s':>9s} {'x floor':>8s} {'peak MB':>9s} {'peak / raw frame':>17s}")
    for name, runs in results.items():
        t = statistics.median(s for s, _ in runs)
        peak = max(m for _, m in runs) / 1e6
        print(f"{name:34s} {t:9.2f} {t / floor:8.2f} {peak:9.0f} {peak / frame_mb:17.1f}")


if __name__ == "__main__":
    main()
