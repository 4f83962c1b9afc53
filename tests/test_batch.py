"""Many captures at once on Dask: results identical to ``analyze`` alone, one bad capture failing alone, resumable,
and the same against a scheduler started as its own process."""

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from scatterscope.analysis import analyze
from scatterscope.capture import read_capture
from scatterscope.cli import main
from scatterscope.report import result_record
from scatterscope.writers import inputs_record

pytestmark = pytest.mark.xdist_group("batch")

MEDIA = [("0.5", "0.8", "0.3"), ("0.3", "0.9", "0.5"), ("0.8", "0.7", "0.1"), ("0.4", "0.85", "0.4"), ("0.6", "0.75", "0.2")]


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """Five small noisy captures of other media and one whose capture.toml names an unknown key."""
    root = tmp_path_factory.mktemp("batch")
    folders = []
    for i, (s, a, g) in enumerate(MEDIA):
        folders.append(root / f"m{i}")
        assert main(["simulate", "--sigma-t", s, "--albedo", a, "--g", g, "--size", "16x12", "--seed", str(i),
                     "--out", str(folders[-1])]) == 0
    bad = root / "bad"
    bad.mkdir()
    (bad / "capture.toml").write_text((folders[0] / "capture.toml").read_text().replace("[camera]", "colour = 1\n[camera]"))
    return folders[:3] + [bad] + folders[3:]


def _same(x, y):
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")


def h5_differences(a, b):
    """What differs between two HDF5 files' contents: names, dtypes, values (NaN equal to NaN) and attributes.

    Their bytes are no test: HDF5 may write uninitialised memory into a file's unused metadata space, so the same
    data written twice can differ in a few bytes (rhdf5 issue 51: 1000 writes of one array, 5 checksums)."""
    import h5py

    found = []
    with h5py.File(a) as fa, h5py.File(b) as fb:
        def visit(name, item, other):
            if other is None:
                found.append(f"{name} missing")
                return
            if isinstance(item, h5py.Dataset) and not _same(item[()], other[()]):
                found.append(f"{name}: {item.dtype} {item.shape} != {other.dtype} {other.shape} or other values")
            keys = sorted(set(item.attrs) | set(other.attrs))
            found.extend(f"{name}.{k} differs" for k in keys if k not in item.attrs or k not in other.attrs
                         or not _same(item.attrs[k], other.attrs[k]))

        visit("/", fa, fb)
        fa.visititems(lambda name, item: visit(name, item, fb.get(name)))
        fb.visititems(lambda name, item: None if name in fa else found.append(f"{name} missing"))
    return found


def without_timings(record):
    record.pop("seconds")
    return record


def test_a_local_cluster_gives_what_analyze_gives_alone_and_a_bad_capture_fails_alone(captures, tmp_path, capsys):
    out = tmp_path / "series"
    code = main(["batch", *map(str, captures), "--workers", "2", "--no-report", "--out", str(out)])
    printed = capsys.readouterr()
    assert code == 1  # one capture failed
    table = pd.read_csv(out / "results.csv")
    columns = ["name", "channel", "status", "sigma_t", "g_lo", "seconds"]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet")[columns], table[columns], check_dtype=False)
    assert list(table["name"]) == [c.name for c in captures]  # the order given, a row per grey channel
    bad = table[table["name"] == "bad"].iloc[0]
    from scatterscope.capture import CaptureError
    with pytest.raises(CaptureError) as own:
        read_capture(captures[3])
    assert bad["status"] == "failed" and bad["message"] == str(own.value) and "colour" in bad["message"]
    assert "failed: " in printed.out and "1 failed" in printed.out
    done = table[table["status"] == "done"]
    assert len(done) == 5 and not (out / "bad").exists()
    first = captures[0]  # the first through the command line, its whole folder; the others' result.json by the library
    alone = tmp_path / "alone"
    assert main(["analyze", str(first), "--no-report", "--out", str(alone)]) == 0
    assert sorted(p.name for p in alone.rglob("*")) == sorted(p.name for p in (out / first.name).rglob("*"))
    for name in ("single.tiff", "bounce_3.tiff"):
        assert (alone / name).read_bytes() == (out / first.name / name).read_bytes(), name
    assert h5_differences(alone / "viewer.h5", out / first.name / "viewer.h5") == []
    for cap in (captures[0], captures[1], captures[5]):  # the first, the second and the last of the good ones
        ours = json.loads((out / cap.name / "result.json").read_text())
        if cap == first:
            theirs = json.loads((alone / "result.json").read_text())
        else:
            capture = read_capture(cap)
            options = {"model": "auto", "estimator": "fit", "blur": None, "compare": False, "refractive_index": 1.0, "binning": None,
                       "overhead": False,
                       "strict": True}
            theirs = {**result_record(analyze(capture, **options), capture), "inputs": inputs_record(capture, options)}
        assert without_timings(ours) == without_timings(theirs)
        row = table[table["name"] == cap.name].iloc[0]
        ch = ours["channels"][0]
        assert row["sigma_t"] == ch["sigma_t"] and (row["g_lo"], row["g_hi"]) == tuple(ch["intervals_95"]["g"])
        assert row["unit"] == "1/mm" and row["seconds"] > 0
    capsys.readouterr()


def mtimes(folder):
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.is_dir()}


def test_a_batch_resumes_and_reruns_only_what_changed(captures, tmp_path):
    from scatterscope.batch import batch, local_client

    two = [captures[0], captures[1]]
    out = tmp_path / "resume"
    with local_client(2, 1) as client:
        first = batch(two, client, out=out, report=False)
        assert list(first["status"]) == ["done", "done"]
        before = mtimes(out)
        again = batch(two, client, out=out, report=False)  # nothing redone, nothing lost
        assert list(again["status"]) == ["skipped", "skipped"] and mtimes(out) == before
        assert again.drop(columns="seconds").equals(first.drop(columns="seconds").assign(status="skipped"))
        other = batch(two, client, out=out, report=False, estimator="minmax")  # one option changed: everything again
        assert list(other["status"]) == ["done", "done"] and list(other["estimator"]) == ["minmax", "minmax"]
        (out / two[1].name / "result.json").unlink()  # one result lost: that one again
        last = batch(two, client, out=out, report=False, estimator="minmax")
        assert list(last["status"]) == ["skipped", "done"]
        forced = batch(two[:1], client, out=out, report=False, estimator="minmax", force=True)
        assert list(forced["status"]) == ["done"]
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".scatterscope-output"]


def test_batch_refuses_what_it_cannot_start(captures, tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    twin = tmp_path / "x" / captures[0].name
    shutil.copytree(captures[1], twin)
    for argv, names in ((["--out", str(mine)], "--out"), (["--out", str(captures[0] / "o")], "--out"),
                        ([str(twin), "--out", str(tmp_path / "o")], "two captures named"),
                        (["--list", str(tmp_path / "none.txt"), "--out", str(tmp_path / "o")], "--list"),
                        (["--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o")], "--scheduler")):
        assert main(["batch", str(captures[0]), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and names in err[0] and "Traceback" not in err[0], err
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and not (tmp_path / "o").exists()


def test_a_list_file_names_captures_relative_to_itself(captures, tmp_path):
    from scatterscope.batch import read_list

    listing = captures[0].parent / "series.txt"
    listing.write_text(f"# the first two\n{captures[0].name}\n\n{captures[1].name}  # milky\n")
    assert read_list(listing) == [captures[0], captures[1]]


def test_a_scheduler_and_workers_started_as_their_own_processes(captures, tmp_path):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    address_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(address_file)], env=env, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(address_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([*dask, "worker", address, "--host", "127.0.0.1", "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard"], env=env, stderr=subprocess.DEVNULL))
        out = tmp_path / "remote"
        run = subprocess.run([sys.executable, "-m", "scatterscope", "batch", str(captures[0]), str(captures[3]),
                              "--scheduler", address, "--out", str(out)], env=env, capture_output=True, text=True,
                             timeout=300)
        assert run.returncode == 1, run.stderr
        table = pd.read_parquet(out / "results.parquet")
        assert list(table["status"]) == ["done", "failed"]
        assert (out / captures[0].name / "report.html").is_file() and (out / captures[0].name / "viewer.html").is_file()
        alone = read_capture(captures[0])
        ch = json.loads((out / captures[0].name / "result.json").read_text())["channels"][0]
        assert ch["sigma_t"] == pytest.approx(analyze(alone).channels[0].estimate.sigma_t, rel=1e-12)
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(timeout=60)
