"""The slab's photon loop against another checkout's, in the same run: ``render_slab`` and ``trace_paths``.

An 80 x 60 tank 8 px deep, a 2-px sheet, sigma_t 0.25/px, g 0.3, 6 orders (and 24 with the analysis' thinner
tail beyond 6), 1e6 photons, the camera overhead; each
checkout in a process of its own (its compiled kernels), the two taking turns, ``--runs`` times; each time a median
of 5 after a warm-up. A checkout of the baseline commit: ``git worktree add /tmp/base COMMIT``.

    python benchmarks/bench_slab_mc.py --baseline /tmp/base [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
from pathlib import Path

CASE = """
import json, statistics, sys, time
sys.path.insert(0, sys.argv[1])
from scatterscope import Geometry, Medium
from scatterscope.transport.paths import trace_paths
from scatterscope.transport.slab import Slab, render_slab
geo, slab, medium = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0), Slab(8.0, (3.0, 5.0)), Medium(0.25, 1.0, 0.3)
runs = {"render_slab": lambda n: render_slab(medium, geo, slab=slab, bounces=6, photons=n),
        "trace_paths": lambda n: trace_paths(medium, geo, slab=slab, bounces=6, photons=n),
        "trace_paths, 24 orders, the analysis' tail": lambda n: trace_paths(medium, geo, slab=slab, bounces=24,
                                                                              photons=n, tail=(6, 0.125))}
out = {}
for name, run in runs.items():
    run(20_000)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        run(1_000_000)
        times.append(time.perf_counter() - start)
    out[name] = statistics.median(times)
print(json.dumps(out))
"""


def measure(source):
    done = subprocess.run([sys.executable, "-c", CASE, str(source)], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", type=Path, required=True, help="a checkout of the baseline commit")
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args(argv)
    here = Path(__file__).resolve().parents[1]
    rows = []
    for _ in range(args.runs):
        base, new = measure(args.baseline / "src"), measure(here / "src")
        rows.append({name: (base[name], new[name]) for name in base})
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print("| kernel | baseline s | this checkout s | ratio (each run) |")
    print("|---|---|---|---|")
    for name in rows[0]:
        pairs = [row[name] for row in rows]
        ratios = ", ".join(f"{n / b:.3f}" for b, n in pairs)
        print(f"| {name} | {statistics.median(b for b, _ in pairs):.3f} | {statistics.median(n for _, n in pairs):.3f} "
              f"| {ratios} |")


if __name__ == "__main__":
    main()
