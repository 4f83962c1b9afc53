"""``scatterscope analyze`` with the slab model on the Mitsuba captures (80 x 60): time and accuracy.

Each case is analysed ``--runs`` times by the command line, as a user runs
it (every output written), each run with another seed of the model's Monte
Carlo (patched in here; the seed is not a user setting), so the spread of
the estimates is the model's noise as the fit sees it. Prints the wall time (median), the time per stage and the estimates
beside the truth.

    python benchmarks/bench_analyze_slab.py [--runs 3] [--cases milk-a milk-b] [--compare] [--against-compare]
    python benchmarks/bench_analyze_slab.py --baseline /tmp/base [--runs 3] [--cases ...]

``--compare`` fits the plane model beside the slab (``analyze --compare``);
``--against-compare`` runs every seed both ways, one after the other, and
prints the ratio of the medians (the plane's fit was on by default before
it became an option). ``--baseline CHECKOUT`` (``git worktree add /tmp/base
COMMIT``) times each case by a process of its own for that checkout and this
one in turns, the model's default seed, after a warm-up of each (their
compiled kernels), and prints both medians, their ratio and both estimates; its ``--cases`` may also be capture
folders (a ``scatterscope simulate`` of a blurred projector, say).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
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
        code = cli(["analyze", str(DATA / case), "--out", str(out)] + (["--compare"] if compare else []))
    wall = time.perf_counter() - start
    fit.SlabCaptureModel.__init__ = original
    if code != 0:
        raise SystemExit(f"analyze {case} failed with {code}")
    return wall, json.loads((out / "result.json").read_text())


COMMAND = "import sys; sys.path.insert(0, sys.argv[1]); from scatterscope.cli import main; sys.exit(main(sys.argv[2:]))"


def timed(source, case, out):
    """Wall time of ``scatterscope analyze`` of ``case`` (a Mitsuba capture's name, or a folder) by the checkout at
    ``source`` in a process of its own."""
    folder = Path(case) if Path(case).is_dir() else DATA / case
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", COMMAND, str(source / "src"), "analyze", str(folder.resolve()), "--out", str(out),
                    "--force"], check=True, capture_output=True)
    return time.perf_counter() - start, json.loads((out / "result.json").read_text())


def against(baseline, cases, runs):
    here = Path(__file__).resolve().parents[1]
    print("| case | baseline s (runs) | this checkout s (runs) | ratio of medians | baseline sigma_t, albedo, g | "
          "this checkout's |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            for source in (baseline, here):
                timed(source, case, Path(tmp) / "warm")
            walls, records = {baseline: [], here: []}, {}
            for _ in range(runs):
                for source in (baseline, here):
                    wall, records[source] = timed(source, case, Path(tmp) / "out")
                    walls[source].append(wall)
            est = {s: ", ".join(f"{records[s]['channels'][0][n]:.4f}" for n in ("sigma_t", "albedo", "g")) for s in walls}
            b, h = (statistics.median(walls[s]) for s in (baseline, here))
            runs_of = {s: ", ".join(f"{w:.1f}" for w in walls[s]) for s in walls}
            print(f"| {Path(case).name} | {b:.1f} ({runs_of[baseline]}) | {h:.1f} ({runs_of[here]}) | {h / b:.2f} | {est[baseline]} | "
                  f"{est[here]} |", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=["milk-a", "milk-b"])
    parser.add_argument("--compare", action="store_true")
    parser.add_argument("--against-compare", action="store_true")
    parser.add_argument("--baseline", type=Path, help="a checkout of the baseline commit")
    args = parser.parse_args()
    if args.baseline:
        return against(args.baseline.resolve(), args.cases, args.runs)
    extra = " wall with --compare (s) |" if args.against_compare else ""
    print(f"| case | seed | wall (s) |{extra} corrected fit (s) | sigma_t (1/mm) [95 %] | albedo [95 %] | g [95 %] | truth |")
    print("|---|---|---|" + ("---|" if extra else "") + "---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            truth = json.loads((DATA / case / "truth" / "truth.json").read_text())
            walls, compared = [], []
            for seed in range(args.runs):
                wall, record = run(case, seed, Path(tmp), args.compare)
                walls.append(wall)
                if args.against_compare:
                    compared.append(run(case, seed, Path(tmp) / "compare", True)[0])
                ch = record["channels"][0]

                def cell(name, ch=ch):
                    lo, hi = ch["intervals_95"][name]
                    return f"{ch[name]:.4f} [{lo:.4f}, {hi:.4f}]"

                other = f" {compared[-1]:.1f} |" if compared else ""
                print(f"| {case} | {seed} | {wall:.1f} |{other} {record['seconds']['corrected fit']:.1f} | {cell('sigma_t')} | "
                      f"{cell('albedo')} | {cell('g')} | {truth['sigma_t_per_mm']}, "
                      f"{truth['albedo']}, {truth['g']} |", flush=True)
            ratio = f" {statistics.median(compared):.1f} (ratio {statistics.median(walls) / statistics.median(compared):.2f}) |" \
                if compared else ""
            print(f"| {case} | median | {statistics.median(walls):.1f} |{ratio} | | | | |")


if __name__ == "__main__":
    main()
