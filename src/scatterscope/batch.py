"""Many captures at once: each analysed as ``scatterscope analyze`` would, in parallel on Dask distributed.

A capture is one task: it reads the capture, analyses it and writes ``OUT/<capture name>/`` atomically on the
worker that runs it, and sends back only its table rows. The captures and ``OUT`` must therefore be on storage
that every worker sees under the same paths (one machine, or a shared file system on a cluster).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

from .analysis import analyze, options_with_defaults
from .capture import CaptureError, read_capture
from .fit import AnalysisError
from .limits import LimitError
from .report import PARAMETERS
from .store import MARKER, OutputError, mark, output_folder
from .writers import inputs_record, write_analysis

__all__ = ["BatchError", "batch", "check_batch", "local_client", "read_list", "COLUMNS"]

COLUMNS = (["capture", "name", "channel", "status", "message", "seconds", "model", "estimator", "unit"]
           + [f"{p}{s}" for p in PARAMETERS + ("c",) for s in ("", "_lo", "_hi")]
           + ["residual", "at_bound", "diagnostics", "folder"])
_EXPECTED = (CaptureError, AnalysisError, OutputError, LimitError, OSError)


class BatchError(ValueError):
    """A batch that cannot start: its list, its captures' names or its output folder."""


def read_list(path):
    """Capture folders listed in a text file, one per line (``#`` comments, blank lines ignored), relative to the
    file's folder."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"{path}: --list: cannot read it ({exc})") from None
    entries = [line.split("#", 1)[0].strip() for line in lines]
    return [path.parent / entry for entry in entries if entry]


def _names(captures):
    names = {}
    for cap in captures:
        name = Path(cap).name if Path(cap).name not in ("", ".", "..") else Path(cap).resolve().name
        if name in names:
            raise BatchError(f"{cap} and {names[name]}: two captures named {name!r} would write the same folder; "
                             "rename one")
        names[name] = cap
    return list(names)


def _check_out(out, captures):
    """``OUT`` is new, empty, or a batch's own; never a capture nor inside one."""
    out = Path(out)
    target = out.resolve()
    for cap in captures:
        source = Path(cap).resolve()
        if target == source or source in target.parents:
            raise BatchError(f"{out}: --out is or lies inside the capture {cap}; choose a folder outside it")
    if out.exists() and not out.is_dir():
        raise BatchError(f"{out}: --out is an existing file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise BatchError(f"{out}: --out holds files scatterscope did not write; choose a new or empty folder")
    return out


def _make_out(out, names):
    """``OUT`` made and marked as a batch's; what an interrupted batch left there removed."""
    out.mkdir(parents=True, exist_ok=True)
    mark(out, "scatterscope batch")
    for name in names:  # what an interrupted batch's workers left: output_folder's temporary and old folders
        for stale in out.glob(f".{name}.*"):
            shutil.rmtree(stale, ignore_errors=True)
    return out


def _rows(record, capture, folder, status, seconds):
    rows = []
    for ch in record["channels"]:
        row = {"capture": str(capture), "name": Path(folder).name, "channel": ch["channel"], "status": status,
               "message": "", "seconds": seconds, "model": record["model"], "estimator": record["estimator"],
               "unit": record["unit"], "residual": ch["residuals"]["fit"], "at_bound": " ".join(ch.get("at_bound", [])),
               "diagnostics": "; ".join(ch["diagnostics"]), "folder": str(folder)}
        for name in PARAMETERS + ("c",):  # NaN where a result.json from before reduced_sigma_s lacks it
            lo, hi = ch["intervals_95"].get(name, (math.nan, math.nan))
            row.update({name: ch.get(name, math.nan), f"{name}_lo": lo, f"{name}_hi": hi})
        rows.append(row)
    return rows


def _failed_row(capture, folder, message, seconds=0.0):
    """The one row of a capture that could not be analysed."""
    return {"capture": str(capture), "name": Path(folder).name, "channel": None, "status": "failed",
            "message": message, "seconds": seconds, "folder": str(folder)}


def _existing(folder, inputs, report):
    """The ``result.json`` mapping in ``folder`` when it was made from ``inputs`` (with its report if ``report``),
    else ``None``."""
    folder = Path(folder)
    try:
        record = json.loads((folder / "result.json").read_text())
    except (OSError, ValueError):
        return None
    complete = (folder / MARKER).is_file() and (not report or (folder / "report.html").is_file())
    return record if complete and record.get("inputs") == inputs else None


def _limit_threads(threads):
    import numba
    from threadpoolctl import threadpool_limits

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    return threadpool_limits(threads)


def _analyze_one(capture, folder, options, force=False, threads=1, report=True):
    """One capture into ``folder`` (atomically), as ``analyze`` would; returns its table rows.

    Runs on a Dask worker. A result in ``folder`` made from the same capture files and ``options`` is kept
    (status ``skipped``) unless ``force``. An error of the capture's or the analysis' own is its row's message.
    """
    start = time.perf_counter()
    with _limit_threads(threads):
        try:
            cap = read_capture(capture)
            inputs = inputs_record(cap, options)
            record = None if force else _existing(folder, inputs, report)
            if record is not None:
                return _rows(record, capture, folder, "skipped", time.perf_counter() - start)
            with output_folder(folder, force=True, inputs=[cap.folder]) as tmp:
                record = write_analysis(tmp, analyze(cap, **options), cap, inputs, report=report)
            return _rows(record, capture, folder, "done", time.perf_counter() - start)
        except _EXPECTED as exc:
            return [_failed_row(capture, folder, str(exc), time.perf_counter() - start)]


@contextmanager
def local_client(workers=None, threads_per_worker=1, tasks=None):
    """A ``distributed.Client`` on a ``LocalCluster`` of this machine, closed with it on leaving the block:
    ``workers`` processes (default: the cores over ``threads_per_worker``, at most ``tasks``), each held to
    ``threads_per_worker`` threads for Numba and BLAS so that workers do not fight over cores."""
    import importlib.util

    from distributed import Client, LocalCluster

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if workers is None:
        workers = max(1, cores // threads_per_worker)
        if tasks:
            workers = min(workers, tasks)
    env = {name: str(threads_per_worker) for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                                      "MKL_NUM_THREADS")}
    dashboard = ":0" if importlib.util.find_spec("bokeh") else None
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, env=env, dashboard_address=dashboard,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def _write_table(table, out):
    for name, write in (("results.csv", lambda p: table.to_csv(p, index=False)),
                        ("results.parquet", lambda p: table.to_parquet(p, index=False))):
        tmp = out / f".{name}.tmp"
        write(tmp)
        os.replace(tmp, out / name)


def batch(captures, client=None, *, out, force=False, retries=0, threads_per_worker=1, report=True, progress=None,
          **analyze_options):
    """Analyse every capture, each into ``out/<capture name>/``, and tabulate them (``results.csv``, ``.parquet``).

    Parameters
    ----------
    captures : sequence of path-like
        Capture folders; their folder names must differ.
    client : distributed.Client, optional
        The cluster to run on; by default a ``LocalCluster`` of this machine (``local_client``), closed at the end.
    out : path-like
        The batch's folder: new, empty, or one a batch wrote (it resumes).
    force : bool
        Analyse again a capture whose folder already holds a result of the same capture files and options.
    retries : int
        How often Dask retries a task whose worker died.
    threads_per_worker : int
        Numba and BLAS threads of each analysis.
    report : bool
        Write each capture's ``report.html``, ``figures/`` and ``viewer.html`` (a few seconds each).
    progress : callable(counts, seconds), optional
        Called after each capture with ``{"done", "failed", "skipped", "remaining"}`` counts.
    **analyze_options
        ``analysis.analyze``'s options (``model``, ``estimator``, ``blur``, ``compare``, ``refractive_index``,
        ``strict``).

    Returns
    -------
    pandas.DataFrame
        A row per capture and channel (``COLUMNS``), in the order given: the estimates in the capture's unit with
        their 95 % intervals, the residual, diagnostics, ``status`` (done, skipped, failed with ``message``) and
        the seconds it took.
    """
    import pandas as pd

    captures, names, out = check_batch(captures, out)
    try:
        analyze_options = options_with_defaults(analyze_options)
    except ValueError as exc:
        raise BatchError(str(exc)) from None
    _make_out(out, names)
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(local_client(threads_per_worker=threads_per_worker, tasks=len(captures)))
        results = _run(client, captures, names, out, (force, threads_per_worker, report), retries, progress,
                       analyze_options)
    table = pd.DataFrame([row for rows in results for row in rows], columns=COLUMNS)
    table["channel"] = table["channel"].astype("Int64")
    _write_table(table, out)
    return table


def check_batch(captures, out):
    """Refuse a batch that cannot start (``BatchError``), before any cluster and writing nothing: no captures, two
    of one name, an ``out`` that is or lies in a capture or holds what scatterscope did not write. Returns the
    captures, their names and ``out``."""
    captures = [Path(c) for c in captures]
    if not captures:
        raise BatchError("no captures given")
    return captures, _names(captures), _check_out(out, captures)


def _run(client, captures, names, out, how, retries, progress, options):
    """Submit a task per capture (``how``: ``_analyze_one``'s force, threads, report); their rows in the order
    given, as they complete."""
    from distributed import as_completed

    start = time.perf_counter()
    futures = {client.submit(_analyze_one, str(cap), str(out / name), options, *how, retries=retries, pure=False): i
               for i, (cap, name) in enumerate(zip(captures, names))}
    results = [None] * len(captures)
    counts = {"done": 0, "failed": 0, "skipped": 0, "remaining": len(captures)}
    for future in as_completed(futures):
        i = futures[future]
        try:
            rows = future.result()
        except Exception as exc:  # the worker's own failure (killed, out of memory), after its retries
            rows = [_failed_row(captures[i], out / names[i], f"{type(exc).__name__}: {exc}")]
        results[i] = rows
        counts[rows[0]["status"]] += 1
        counts["remaining"] -= 1
        if progress is not None:
            progress(dict(counts), time.perf_counter() - start)
    return results
