"""``simulate --model slab`` and ``analyze`` of slab captures from 80 x 60 to 1280 x 960 px: time and peak memory.

The tank of the Mitsuba captures (4 mm deep, the sheet at 1.5-2.5 mm, 40 x
30 mm; sigma_t 0.5/mm, albedo 0.8, g 0.3) on finer and finer cameras, the
stripes 1/20 of the width; each command runs ``--runs`` times in a process
of its own (``bench_scaling.measured``), ``analyze`` with every output.
Prints medians and the exponent of each against the pixel count.
``--baseline-src DIR`` runs ``simulate`` from another commit's ``src`` at
the ``--baseline`` sizes too, in the same run (``git worktree add /tmp/base
COMMIT``, then ``--baseline-src /tmp/base/src``).

    python benchmarks/bench_slab_size.py [--sizes 512x512] [--runs 3] [--baseline-src DIR --baseline 512x512]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
from pathlib import Path

from bench_scaling import measured


def medians(runs):
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def exponents(before, pixels, **values):
    """Each value's exponent against the pixel count since the previous size (``before``, updated)."""
    out = []
    for key, value in values.items():
        last = before.get(key)
        out.append("" if last is None else f"{math.log(value / last[0]) / math.log(pixels / last[1]):.2f}")
        before[key] = (value, pixels)
    return ", ".join(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["80x60", "160x120", "320x240", "640x480", "1280x960"])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--baseline-src", type=Path)
    p.add_argument("--baseline", nargs="*", default=[], help="sizes also simulated from --baseline-src")
    args = p.parse_args()
    print("| capture | simulate s | simulate MB | exponents (s, MB) | analyze s (binning) | analyze MB | exponents (s, MB) "
          "| sigma_t 1/mm [95 %] | albedo | g | lightfield.h5 MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    before = {}
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes:
            cols, rows = map(int, size.split("x"))
            cap, out = Path(tmp) / f"cap{size}", Path(tmp) / f"an{size}"
            simulate = ["simulate", "--model", "slab", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", size,
                        "--pixel-size", f"{40 / cols:g}", "--height", "4", "--sheet", "1.5,2.5", "--width", f"{cols / 20:g}",
                        "--shifts", "8", "--force", "--out"]
            if size in args.baseline and args.baseline_src is not None:
                old = medians([measured(simulate + [Path(tmp) / "old", "--seed", str(s)], args.baseline_src)
                               for s in range(args.runs)])
                print(f"| {size}, simulate from the baseline | {old[0]:.1f} | {old[1]:.0f} | | | | | | | | |", flush=True)
            sim = medians([measured(simulate + [cap, "--seed", str(s)]) for s in range(args.runs)])
            ana = medians([measured(["analyze", cap, "--out", out, "--force"]) for _ in range(args.runs)])
            record = json.loads((out / "result.json").read_text())
            ch = record["channels"][0]
            lo, hi = ch["intervals_95"]["sigma_t"]
            pixels = cols * rows
            cells = [exponents(before, pixels, sim_s=sim[0], sim_mb=sim[1]), exponents(before, pixels, ana_s=ana[0], ana_mb=ana[1])]
            print(f"| {size} | {sim[0]:.1f} | {sim[1]:.0f} | {cells[0]} | {ana[0]:.1f} ({record['grid']['binning']}) | {ana[1]:.0f} "
                  f"| {cells[1]} | {ch['sigma_t']:.4f} [{lo:.4f}, {hi:.4f}] | {ch['albedo']:.4f} | {ch['g']:.4f} "
                  f"| {(out / 'lightfield.h5').stat().st_size / 1e6:.1f} |", flush=True)


if __name__ == "__main__":
    main()
