"""Options do what their help says: a given blur is held, the index reaches the slab, seeds and threads change
only what they should, and every writing command keeps a folder it did not write."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import tifffile

from scatterscope.cli import main
from scatterscope.store import MARKER

MEDIUM = ["--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3"]
CLEAN = ["--no-noise", "--bits", "32", "--projector-black", "0"]


def channel(folder):
    return json.loads((folder / "result.json").read_text())["channels"][0]


def test_a_given_blur_is_held_and_a_wrong_one_shows(tmp_path):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "30x20", *CLEAN, "--blur", "1.0", "--out", str(cap)]) == 0
    runs = {}
    for name, blur in (("given", "1.0"), ("wrong", "0")):
        assert main(["analyze", str(cap), "--blur", blur, "--force", "--no-report", "--out", str(tmp_path / name)]) == 0
        runs[name] = channel(tmp_path / name)
    given, wrong = runs["given"], runs["wrong"]
    # held: exactly the given value, with no interval of its own (it was not estimated)
    assert given["projector_blur_px"] == 1.0 and wrong["projector_blur_px"] == 0.0
    assert all(v is None or np.isnan(v) for v in given["projector_blur_px_interval_95"])
    # a noise-free capture of the plane model with its true blur: the fit is exact to 1e-3
    assert given["sigma_t"] == pytest.approx(0.5, rel=1e-3) and given["g"] == pytest.approx(0.3, abs=2e-3)
    # 1 px of blur taken as none: the modelled separation's contrast near the entry is wrong, and the fit shows it
    assert wrong["residuals"]["fit"] > 3 * given["residuals"]["fit"]


def test_the_refractive_index_reaches_the_slab_model(tmp_path, monkeypatch):
    import inspect

    import scatterscope.analysis as analysis

    seen = []
    signature = inspect.signature(analysis._channel)

    def stop(*args, **kwargs):
        seen.append(signature.bind(*args, **kwargs).arguments["slab"])
        raise KeyboardInterrupt  # nothing more is needed: stop the run here

    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "20x20", *CLEAN, "--height", "4", "--out", str(cap)]) == 0
    monkeypatch.setattr(analysis, "_channel", stop)
    assert main(["analyze", str(cap), "--refractive-index", "1.33", "--out", str(tmp_path / "an")]) == 130
    assert seen[0].index == 1.33 and seen[0].height == pytest.approx(8.0)  # 4 mm of 0.5 mm pixels
    assert not (tmp_path / "an").exists()


def images(folder):
    return np.stack([tifffile.imread(p) for p in sorted(folder.glob("*.tiff"))])


def test_simulate_seed_changes_the_noise_and_nothing_else(tmp_path):
    for name, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        assert main(["simulate", *MEDIUM, "--size", "30x20", "--seed", seed, "--out", str(tmp_path / name)]) == 0
    a, b, c = (images(tmp_path / n).astype(float) for n in "abc")
    np.testing.assert_array_equal(a, b)
    truth = [tifffile.imread(tmp_path / n / "truth" / "single.tiff") for n in "ac"]
    np.testing.assert_array_equal(truth[0], truth[1])  # the medium is the same
    # another seed: other noise (in nearly every pixel) around the same light (the mean difference within
    # four of its standard errors)
    diff = (a - c).ravel()
    assert np.count_nonzero(diff) > 0.9 * diff.size
    assert abs(diff.mean()) < 4 * diff.std() / np.sqrt(diff.size)


def test_render_seed_draws_other_photons_of_the_same_light(tmp_path):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "30x20", *CLEAN, "--out", str(cap)]) == 0
    for name, seed in (("a", "1"), ("b", "1"), ("c", "2")):
        assert main(["render", str(cap), *MEDIUM, "--method", "mc", "--bounces", "2", "--photons", "100000",
                     "--seed", seed, "--out", str(tmp_path / name)]) == 0
    read = lambda n, k, s="": tifffile.imread(tmp_path / n / f"bounce_{k}{s}.tiff").astype(float)  # noqa: E731
    for k in (1, 2):
        np.testing.assert_array_equal(read("a", k), read("b", k))
        a, c, err = read("a", k), read("c", k), read("a", k, "_stderr")
        assert not np.array_equal(a, c)
        # the two seeds' bounce sums differ by what their standard errors allow
        assert abs(a.sum() - c.sum()) < 4 * np.sqrt(2 * (err**2).sum())


def run_with_threads(threads, *argv):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    subprocess.run([sys.executable, "-m", "scatterscope", *argv], env=env, check=True, capture_output=True)


def without_timings(record):
    record.pop("seconds", None)
    for ch in record.get("channels", []):
        ch.pop("seconds", None)
    return record


def test_one_thread_and_two_give_the_same_capture_and_result(tmp_path):
    # the compiled kernels' parallel loops split the work by photon and by row, never by thread: the answer
    # must not depend on how many threads ran it
    for threads in (1, 2):
        cap = tmp_path / f"cap{threads}"
        run_with_threads(threads, "simulate", *MEDIUM, "--model", "slab", "--height", "4", "--size", "20x15",
                         "--photons", "200000", "--out", str(cap))
        run_with_threads(threads, "analyze", str(tmp_path / "cap1"), "--model", "plane", "--no-report",
                         "--out", str(tmp_path / f"an{threads}"))
    np.testing.assert_array_equal(images(tmp_path / "cap1"), images(tmp_path / "cap2"))
    one, two = (without_timings(json.loads((tmp_path / f"an{t}" / "result.json").read_text())) for t in (1, 2))
    assert one == two


@pytest.mark.parametrize("command", [
    ["patterns", "--width", "4", "--shifts", "8", "--size", "64x32"],
    ["plan", *MEDIUM],
    ["simulate", *MEDIUM, "--size", "20x20"],
    ["demo"],
])
def test_every_writer_keeps_a_folder_it_did_not_write(tmp_path, capsys, command):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    for force in ([], ["--force"]):
        assert main([*command, *force, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and ("--force" if force else "--out") in err and str(out) in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and (out / "notes.txt").read_text() == "my notes"


def test_patterns_replaces_its_own_folder_only_with_force(tmp_path, capsys):
    out = tmp_path / "p"
    argv = ["patterns", "--width", "2", "--shifts", "4", "--size", "16x8", "--out", str(out)]
    assert main(argv) == 0 and (out / MARKER).is_file()
    assert main(argv) == 2 and "--force" in capsys.readouterr().err
    assert main(argv[:-2] + ["--kind", "sine", "--shifts", "3", "--out", str(out), "--force"]) == 0
    # the new set in place of the old, nothing of the old left
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "patterns.toml", "white.png", "black.png",
                                                            "sine_00.png", "sine_01.png", "sine_02.png"])


class DiskFull:
    """``tifffile.imwrite`` that fails with ENOSPC on its ``after``-th call, as a full disk would mid-write."""

    def __init__(self, real, after):
        self.real, self.after, self.calls = real, after, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.calls >= self.after:
            raise OSError(28, "No space left on device", str(args[0]))
        return self.real(*args, **kwargs)


@pytest.mark.parametrize("command", ["separate", "analyze", "simulate"])
def test_a_write_that_fails_midway_leaves_the_old_result_and_no_partial_folder(tmp_path, capsys, monkeypatch, command):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "16x12", *CLEAN, "--out", str(cap)]) == 0
    argv = {"separate": ["separate", str(cap)], "analyze": ["analyze", str(cap), "--no-report"],
            "simulate": ["simulate", *MEDIUM, "--size", "16x12"]}[command]
    out = tmp_path / "out"
    for previous in (False, True):
        if previous:
            assert main([*argv, "--out", str(out)]) == 0
            before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
        monkeypatch.setattr(tifffile, "imwrite", DiskFull(tifffile.imwrite, after=2))
        code = main([*argv, "--out", str(out), "--force"])
        monkeypatch.undo()
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 1 and err[-1].startswith("scatterscope: error: ") and "No space left on device" in err[-1]
        assert "Traceback" not in "\n".join(err)
        if previous:
            assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
        else:
            assert not out.exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["cap"] + (["out"] if previous else []))
