"""Peak memory and time of reading a large capture: streaming extrema against the full stack, plain and corrected.

A 20-image 4096 x 3000 16-bit grey capture (the issue's size) is written to a
temporary folder, and beside it the same images with every correction of
capture-format.md: two dark frames, a flat field, a gamma response and a
rectifying homography (a 3-degree rotation with some perspective onto a grid
of the same size). ``Capture.extrema`` (streaming) and ``Capture.stack``
(everything in memory) are each measured with ``tracemalloc`` (NumPy reports
its buffers to it). Times are medians of several runs, given as a ratio to
decoding the same TIFFs with ``tifffile.imread`` in the same run (the I/O
floor); the corrected capture's also as a ratio to the plain one's.

    python benchmarks/bench_capture.py [--images 20] [--size 4096x3000] [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
import tifffile

from scatterscope.capture import Capture, read_capture, write_capture
from scatterscope.capture._corrections import Rectify
from scatterscope.geometry import Geometry
from scatterscope.store import write_toml


def make_capture(folder, n, cols, rows):
    geo = Geometry((0, 0, cols, rows), ((0.0, rows / 6), (0.0, 5 * rows / 6)), 0.0)
    plan = Capture(folder, geo, 0.5, saturation=65535.0, width_px=4.0,
                   images=tuple(folder / f"stripe_{k:02d}.tiff" for k in range(n)))
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 60000, (rows, cols), dtype=np.uint16) for _ in range(n)]
    write_capture(folder, plan, dict(zip(plan.images, frames)))


def corrected_capture(plain, folder):
    """The plain capture's images with dark frames, a flat, a gamma and a rectification, in ``folder``."""
    rows, cols = plain.shape
    rng = np.random.default_rng(1)
    darks = [folder / f"dark_{k}.tiff" for k in range(2)]
    for path in darks:
        tifffile.imwrite(path, rng.integers(200, 400, (rows, cols), dtype=np.uint16))
    y, x = np.mgrid[0:rows, 0:cols]
    vignetting = 1.0 - 0.3 * (((x - cols / 2) / cols) ** 2 + ((y - rows / 2) / rows) ** 2)
    tifffile.imwrite(folder / "flat.tiff", (40000 * vignetting + 300).astype(np.uint16))
    a = np.radians(3.0)
    centre = np.array([[1, 0, cols / 2], [0, 1, rows / 2], [0, 0, 1]])
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [2e-6, 1e-6, 1]])
    matrix = centre @ turn @ np.linalg.inv(centre)
    for path in plain.images:
        os.link(path, folder / path.name)  # a symbolic link would lead out of the folder, which the reader refuses
    described = Capture(folder, plain.geometry, plain.pixel_size_mm, saturation=plain.saturation, width_px=plain.width_px,
                        images=tuple(folder / p.name for p in plain.images), dark=tuple(darks), flat=folder / "flat.tiff",
                        response=2.2, rectify=Rectify(tuple(tuple(float(v) for v in row) for row in matrix / matrix[2, 2]), (cols, rows)))
    write_toml(folder / "capture.toml", {"format": "scatterscope-capture/1", **described.description()})
    return read_capture(folder)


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
        folder = Path(tmp) / "plain"
        folder.mkdir()
        make_capture(folder, args.images, cols, rows)
        cap = read_capture(folder)
        (Path(tmp) / "corrected").mkdir()
        fixed = corrected_capture(cap, Path(tmp) / "corrected")
        cases = {
            "tifffile.imread each (floor)": lambda: [tifffile.imread(p) for p in cap.images],
            "Capture.extrema (streaming)": cap.extrema,
            "Capture.stack (all in memory)": cap.stack,
            "corrected Capture.extrema": fixed.extrema,
            "corrected Capture.stack": fixed.stack,
        }
        results = {name: [measure(fn) for _ in range(args.runs)] for name, fn in cases.items()}
    frame_mb = rows * cols * 2 / 1e6
    floor = statistics.median(s for s, _ in results["tifffile.imread each (floor)"])
    print(f"{args.images} images of {cols} x {rows} uint16 ({frame_mb:.1f} MB each, {args.images * frame_mb:.0f} MB raw), "
          f"{platform.processor() or platform.machine()}, {args.runs} runs")
    print(f"{'case':34s} {'median s':>9s} {'x floor':>8s} {'peak MB':>9s} {'peak / raw frame':>17s} {'x plain':>14s}")
    for name, runs in results.items():
        t = statistics.median(s for s, _ in runs)
        peak = max(m for _, m in runs) / 1e6
        plain = results.get(name.replace("corrected Capture", "Capture") + (" (streaming)" if name.endswith("extrema") else
                                                                           " (all in memory)")) if name.startswith("corrected") else None
        versus = "" if plain is None else \
            f"{t / statistics.median(s for s, _ in plain):6.2f} {peak * 1e6 / max(m for _, m in plain):6.2f}"
        print(f"{name:34s} {t:9.2f} {t / floor:8.2f} {peak:9.0f} {peak / frame_mb:17.1f} {versus:>14s}")


if __name__ == "__main__":
    main()
