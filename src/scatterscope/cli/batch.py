"""``scatterscope batch``: many captures analysed in parallel on Dask distributed, with a table of them all."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from ._args import UsageError, count
from .analysis import add_analysis_options, analysis_options, no_report


def add_parsers(sub):
    b = sub.add_parser("batch", help="analyse many captures in parallel (Dask), each as analyze would, with one table")
    b.add_argument("captures", nargs="*", type=Path, help="capture folders (each with capture.toml)")
    b.add_argument("--list", type=Path, help="a text file of capture folders, one per line, relative to the file")
    b.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:PORT); default: a "
                   "local cluster of this machine")
    b.add_argument("--workers", type=count("workers"), help="local cluster: worker processes (default: cores / threads)")
    b.add_argument("--threads-per-worker", type=count("threads"), default=1,
                   help="Numba and BLAS threads of each analysis (default 1)")
    b.add_argument("--retries", type=int, default=0, help="times a task is retried when its worker dies (default 0)")
    b.add_argument("--out", type=Path, required=True, help="the batch's folder: <capture name>/ each, results.csv, "
                   "results.parquet; a folder a batch wrote resumes")
    b.add_argument("--force", action="store_true", help="analyse again what already has a result of the same inputs")
    no_report(b)
    add_analysis_options(b)


class _Bar:
    """done / failed / skipped / remaining and the time left, on stderr: a bar on a terminal, lines otherwise."""

    def __init__(self, total, stream=sys.stderr):
        self.total, self.stream, self.tty = total, stream, stream.isatty()

    def __call__(self, counts, seconds):
        finished = self.total - counts["remaining"]
        left = seconds / finished * counts["remaining"] if finished else float("nan")
        text = (f"{finished}/{self.total}: {counts['done']} done, {counts['failed']} failed, {counts['skipped']} skipped, "
                f"{counts['remaining']} remaining" + (f", about {left:.0f} s left" if counts["remaining"] else ""))
        if self.tty:
            filled = round(30 * finished / self.total)
            end = "\n" if not counts["remaining"] else ""
            self.stream.write(f"\rbatch [{'#' * filled}{'.' * (30 - filled)}] {text:70.70s}{end}")
        else:
            self.stream.write(f"batch: {text}\n")
        self.stream.flush()


def run_batch(args):
    from ..batch import batch, check_batch, local_client, read_list

    captures = list(args.captures) + (read_list(args.list) if args.list else [])
    if not captures:
        raise UsageError("batch: give capture folders, or --list FILE")
    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    check_batch(captures, args.out)  # before any cluster starts
    with contextlib.ExitStack() as stack:
        if args.scheduler:
            from distributed import Client

            try:
                client = stack.enter_context(Client(args.scheduler, timeout="10s"))
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"--scheduler {args.scheduler}: cannot reach it ({exc})") from None
        else:
            client = stack.enter_context(local_client(args.workers, args.threads_per_worker, tasks=len(captures)))
        if "dashboard" in client.scheduler_info().get("services", {}):  # only with bokeh installed
            print(f"batch: Dask dashboard at {client.dashboard_link}", file=sys.stderr)
        table = batch(captures, client, out=args.out, force=args.force, retries=args.retries, report=args.report,
                      threads_per_worker=args.threads_per_worker, progress=_Bar(len(captures)),
                      **analysis_options(args), strict=True)
    first = table.drop_duplicates("name")
    failed = first[first["status"] == "failed"]
    print(f"batch: {len(first)} captures: {int((first['status'] == 'done').sum())} done, "
          f"{int((first['status'] == 'skipped').sum())} skipped, {len(failed)} failed; "
          f"wrote {args.out / 'results.csv'} and results.parquet")
    for _, row in failed.iterrows():
        print(f"  failed: {row['capture']}: {row['message']}")
    return min(len(failed), 100)
