"""Accuracy of the analysis: corrected and naive estimates on simulated captures, per stripe width.

A milk-like medium (sigma_t 0.5/mm, albedo 0.8, g 0.3, 0.5 mm pixels, 80 x 60)
is captured by the default rig (projector blur 0.5 px and black level 0.01,
16-bit camera with shot and read noise) at stripe widths 1, 2, 4 and 8 px
(1-px shifts), analysed with ``scatterscope.analysis.analyze``, and the
estimates are printed beside the truth, with the time each analysis took.

    python benchmarks/accuracy_analysis.py [--estimator fit|minmax] [--widths 1 2 4 8] [--seeds 1]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import tempfile
import time
from pathlib import Path

from scatterscope.analysis import analyze
from scatterscope.capture import read_capture
from scatterscope.cli import main as cli

TRUTH = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3}


def run(width, estimator, seed, folder):
    out = folder / f"w{width}s{seed}"
    with contextlib.redirect_stdout(io.StringIO()):
        cli(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--width", str(width),
             "--shifts", str(2 * width), "--seed", str(seed), "--out", str(out)])
    start = time.perf_counter()
    ch = analyze(read_capture(out), estimator=estimator).channels[0]
    return ch, time.perf_counter() - start


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--estimator", default="fit", choices=("fit", "minmax"))
    p.add_argument("--widths", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--seeds", type=int, default=1)
    args = p.parse_args()
    print(f"estimator {args.estimator}; truth sigma_t 0.5/mm, albedo 0.8, g 0.3; errors: sigma_t and albedo relative, g absolute")
    print("| width px | corrected sigma_t | albedo | g | blur px | naive sigma_t | albedo | g | seconds |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.widths:
            runs = [run(w, args.estimator, seed, Path(tmp)) for seed in range(args.seeds)]
            for ch, seconds in runs:
                e, n = ch.estimate, ch.naive
                print(f"| {w} | {e.sigma_t / 0.25 - 1:+.2%} | {e.albedo / 0.8 - 1:+.2%} | {e.g - 0.3:+.3f} | {e.blur:.2f} "
                      f"| {n.sigma_t / 0.25 - 1:+.2%} | {n.albedo / 0.8 - 1:+.2%} | {n.g - 0.3:+.3f} | {seconds:.1f} |")
            if args.seeds > 1:
                print(f"| {w} median s | | | | | | | | {statistics.median(s for _, s in runs):.1f} |")


if __name__ == "__main__":
    main()
