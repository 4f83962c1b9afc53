"""``scatterscope analyze`` with the slab model on the Mitsuba captures (80 x 60): time and accuracy.

Each case is analysed ``--runs`` times by the command line, as a user runs
it (every output written), each run with another seed of the model's Monte
Carlo (patched in here; the seed is not a user setting), so the spread of
the estimates is the model's noise as the fit sees it. Prints the wall time (median), the time per stage and the estimates
beside the truth.

    python benchmarks/bench_analyze_slab.py [--runs 3] [--cases milk-a milk-b] [--no-compare]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import tempfile
import time
from pathlib import Path

from scatterscope import fit
from scatterscope.cli import main as cli

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mitsuba"


def seeded(seed):
    """``fit.SlabCaptureModel`` with ``seed`` for every model the analysis makes."""
    init = fit.SlabCaptureModel.__init__

    def patched(self, *args, **kwargs):
        kwargs["seed"] = seed
        init(self, *args, **kwargs)

    fit.SlabCaptureModel.__init__ = patched
    return init


def run(case, seed, folder, compare):
    original = seeded(seed)
    out = folder / f"{case}-{seed}"
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = cli(["analyze", str(DATA / case), "--out", str(out)] + ([] if compare else ["--no-compare"]))
    wall = time.perf_counter() - start
    fit.SlabCaptureModel.__init__ = original
    if code != 0:
        raise SystemExit(f"analyze {case} failed with {code}")
    return wall, json.loads((out / "result.json").read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=["milk-a", "milk-b"])
    parser.add_argument("--no-compare", dest="compare", action="store_false")
    args = parser.parse_args()
    print("| case | seed | wall (s) | corrected fit (s) | sigma_t (1/mm) [95 %] | albedo [95 %] | g [95 %] | truth |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            truth = json.loads((DATA / case / "truth" / "truth.json").read_text())
            walls = []
            for seed in range(args.runs):
                wall, record = run(case, seed, Path(tmp), args.compare)
                walls.append(wall)
                ch = record["channels"][0]

                def cell(name, ch=ch):
                    lo, hi = ch["intervals_95"][name]
                    return f"{ch[name]:.4f} [{lo:.4f}, {hi:.4f}]"

                print(f"| {case} | {seed} | {wall:.1f} | {record['seconds']['corrected fit']:.1f} | {cell('sigma_t')} | "
                      f"{cell('albedo')} | {cell('g')} | {truth['sigma_t_per_mm']}, "
                      f"{truth['albedo']}, {truth['g']} |", flush=True)
            print(f"| {case} | median | {statistics.median(walls):.1f} | | | | | |")


if __name__ == "__main__":
    main()
