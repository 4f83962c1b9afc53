"""``scatterscope.batch`` on a ``LocalCluster`` against the same analyses one after another in one process.

Simulates ``--captures`` captures of ``--size`` (other media, noisy), then for each of ``--runs`` runs: the
analyses one after another in this process (each written as ``analyze`` writes it), and the batch of them on a
local cluster of ``--workers`` processes of one thread (cluster start included). Both are warmed first (compiled
kernels loaded), and the order alternates between runs. Prints a table: the medians of the walls, the throughput
ratio, and the scheduler's overhead per capture, ``(wall x workers - the tasks' own seconds) / captures``.

    python benchmarks/bench_batch.py [--captures 16] [--size 40x30] [--workers 2] [--runs 3] [--no-report]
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
from scatterscope.batch import batch, local_client
from scatterscope.capture import read_capture
from scatterscope.cli import main as cli
from scatterscope.store import output_folder
from scatterscope.writers import inputs_record, write_analysis

OPTIONS = {"model": "auto", "estimator": "fit", "blur": None, "compare": True, "refractive_index": 1.0, "strict": True}


def simulate(root, n, size):
    folders = []
    for i in range(n):
        sigma_t, albedo, g = 0.3 + 0.05 * (i % 8), 0.7 + 0.02 * (i % 10), 0.1 + 0.05 * (i % 9)
        folders.append(root / f"cap{i:02d}")
        with contextlib.redirect_stdout(io.StringIO()):
            assert cli(["simulate", "--sigma-t", str(sigma_t), "--albedo", str(albedo), "--g", str(g),
                        "--size", size, "--seed", str(i), "--out", str(folders[-1])]) == 0
    return folders


def one_after_another(captures, out, report):
    start = time.perf_counter()
    for cap in captures:
        capture = read_capture(cap)
        with output_folder(out / cap.name, force=True) as tmp:
            write_analysis(tmp, analyze(capture, **OPTIONS), capture, inputs_record(capture, OPTIONS), report=report)
    return time.perf_counter() - start


def on_cluster(captures, out, workers, report):
    start = time.perf_counter()
    with local_client(workers, 1) as client:
        table = batch(captures, client, out=out, force=True, report=report, **OPTIONS)
    return time.perf_counter() - start, float(table["seconds"].sum())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--captures", type=int, default=16)
    p.add_argument("--size", default="40x30")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--no-report", dest="report", action="store_false")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        captures = simulate(root, args.captures, args.size)
        one_after_another(captures[:1], root / "warm", args.report)  # compiled kernels loaded, figures warm
        serial, parallel, tasks = [], [], []
        for run in range(args.runs):
            for step in (("serial", "batch") if run % 2 == 0 else ("batch", "serial")):
                if step == "serial":
                    serial.append(one_after_another(captures, root / "serial", args.report))
                else:
                    wall, seconds = on_cluster(captures, root / "batch", args.workers, args.report)
                    parallel.append(wall)
                    tasks.append(seconds)
    s, b, t = statistics.median(serial), statistics.median(parallel), statistics.median(tasks)
    overhead = (b * args.workers - t) / args.captures
    print(f"{args.captures} captures of {args.size}, report {'on' if args.report else 'off'}, "
          f"{args.workers} workers of 1 thread, medians of {args.runs} runs")
    print("| | wall (s) | per capture (s) |")
    print("|---|---|---|")
    print(f"| one after another, one process | {s:.1f} | {s / args.captures:.2f} |")
    print(f"| batch, LocalCluster (start included) | {b:.1f} | {b / args.captures:.2f} |")
    print(f"| throughput ratio (serial / batch) | {s / b:.2f} | |")
    print(f"| the tasks' own seconds, summed | {t:.1f} | {t / args.captures:.2f} |")
    print(f"| scheduler overhead per capture | | {overhead:.2f} |")


if __name__ == "__main__":
    main()
