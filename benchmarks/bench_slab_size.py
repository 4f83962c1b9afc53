"""``simulate --model slab`` and ``analyze`` of a large slab capture (512 x 512 px by default): time and peak memory.

The tank of the Mitsuba captures (4 mm deep, the sheet at 1.5-2.5 mm, 40 x
30 mm) on a finer camera; each command runs ``--runs`` times in a process of
its own (``bench_scaling.measured``), ``analyze`` with every output.
``--baseline-src DIR`` runs ``simulate`` from another commit's ``src``
too, in the same run (``git worktree add /tmp/base COMMIT``, then
``--baseline-src /tmp/base/src``).

    python benchmarks/bench_slab_size.py [--size 512x512] [--runs 3] [--baseline-src DIR]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from bench_scaling import measured


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="512x512")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--baseline-src", type=Path)
    args = p.parse_args()
    cols = int(args.size.split("x")[0])
    simulate = ["simulate", "--model", "slab", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", args.size,
                "--pixel-size", f"{40 / cols:g}", "--height", "4", "--sheet", "1.5,2.5", "--width", f"{cols / 20:g}",
                "--shifts", "8", "--force"]
    print("| command | wall s (median) | peak MB (median) | runs |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        cap, out = Path(tmp) / "cap", Path(tmp) / "an"
        for label, src in (("simulate", None), ("simulate, baseline", args.baseline_src)):
            if label.endswith("baseline") and src is None:
                continue
            runs = [measured(simulate + ["--seed", str(seed), "--out", cap], src) for seed in range(args.runs)]
            print(f"| {label} {args.size} | {statistics.median(r[0] for r in runs):.1f} | "
                  f"{statistics.median(r[1] for r in runs):.0f} | {', '.join(f'{r[0]:.1f}' for r in runs)} |", flush=True)
        runs = [measured(["analyze", cap, "--out", out, "--force"]) for _ in range(args.runs)]
        record = json.loads((out / "result.json").read_text())
        ch = record["channels"][0]
        cells = ", ".join(f"{n} {ch[n]:.4f} [{ch['intervals_95'][n][0]:.4f}, {ch['intervals_95'][n][1]:.4f}]"
                          for n in ("sigma_t", "albedo", "g"))
        print(f"| analyze {args.size} (binned {record['grid']['binning']}) | {statistics.median(r[0] for r in runs):.1f} | "
              f"{statistics.median(r[1] for r in runs):.0f} | {', '.join(f'{r[0]:.1f}' for r in runs)} |")
        print(f"\nthe last capture's estimates (truth sigma_t 0.5 1/mm, albedo 0.8, g 0.3): {cells}; "
              f"lightfield.h5 {(out / 'lightfield.h5').stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
