"""The command line: outputs, units, and one-line refusals with exit code 2."""

import json

import h5py
import numpy as np
import pytest
import tifffile

from scatterscope import Geometry, Medium, render_bounces
from scatterscope.cli import main

TOML = """format = "scatterscope-capture/1"
[camera]
pixel_size_mm = 0.5
[medium]
region = [2, 1, 42, 31]
[light]
entry = [[2.0, 6.0], [2.0, 26.0]]
direction_deg = 10.0
[patterns]
kind = "stripes"
width_px = 4
images = ["a.tiff", "b.tiff"]
"""


def make_capture(tmp_path, text=TOML, name="cap"):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "capture.toml").write_text(text)
    return folder


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_render_writes_bounces_and_lightfield_in_capture_units(tmp_path, capsys):
    cap = make_capture(tmp_path)
    out = tmp_path / "out"
    code, stdout, _ = run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3,
                          "--bounces", 3, "--out", out)
    assert code == 0 and "rendered 3 bounces" in stdout
    images = np.stack([tifffile.imread(out / f"bounce_{k}.tiff") for k in (1, 2, 3)])
    assert images.dtype == np.float32 and images.shape == (3, 31, 42)
    # 0.5 /mm with 0.5 mm pixels is 0.25 /px
    geo = Geometry((2, 1, 42, 31), ((2.0, 6.0), (2.0, 26.0)), 10.0)
    m = Medium(0.25, 0.8, 0.3)
    expect = geo.embed(render_bounces(m, geo, bounces=3).images(m.sigma_s))
    np.testing.assert_allclose(images, expect, rtol=1e-5, atol=1e-12)
    with h5py.File(out / "lightfield.h5") as f:
        assert f["L"].shape == (3, 64, 30, 40)
        assert list(f["L"].attrs["axes"]) == ["bounce", "theta", "y", "x"]
        assert f.attrs["unit"] == "1/mm" and f.attrs["sigma_t_per_px"] == pytest.approx(0.25)
        np.testing.assert_allclose(f["x"][:2], [2.5, 3.5])
        assert "rad" in f["theta"].attrs["units"]
    summary = json.loads((out / "render.json").read_text())
    assert summary["medium"]["sigma_t"] == pytest.approx(0.5) and summary["unit"] == "1/mm"


def test_render_monte_carlo_writes_noise(tmp_path, capsys):
    cap = make_capture(tmp_path)
    out = tmp_path / "mc"
    code, _, _ = run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--bounces", 2,
                     "--method", "mc", "--photons", 200000, "--out", out)
    assert code == 0
    assert len(json.loads((out / "render.json").read_text())["mc_relative_noise"]) == 2
    solver = tmp_path / "solver"
    assert run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--bounces", 2, "--out", solver)[0] == 0
    for k in (1, 2):  # the Monte Carlo's images against the solver's: the bounce sums within 3 % + 4 standard errors
        mc, err = tifffile.imread(out / f"bounce_{k}.tiff"), tifffile.imread(out / f"bounce_{k}_stderr.tiff")
        ours = tifffile.imread(solver / f"bounce_{k}.tiff")
        assert abs(mc.sum() - ours.sum()) <= 0.03 * ours.sum() + 4 * np.sqrt((err.astype(float) ** 2).sum())


def test_force_replaces_only_what_the_tool_wrote(tmp_path, capsys):
    cap = make_capture(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's own file")
    args = ["render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--bounces", 1, "--out", out]
    code, _, err = run(capsys, *args)
    assert code == 2 and "--force" in err and (out / "keep.txt").is_file()
    code, _, err = run(capsys, *args, "--force")  # not written by scatterscope: kept, even with --force
    assert code == 2 and "kept" in err and (out / "keep.txt").read_text() == "the user's own file"
    fresh = tmp_path / "fresh"
    assert run(capsys, *args[:-1], fresh)[0] == 0 and (fresh / "bounce_1.tiff").is_file()
    (fresh / "bounce_1.tiff").write_bytes(b"stale")
    code, _, _ = run(capsys, *args[:-1], fresh, "--force")  # its own output: replaced
    assert code == 0 and tifffile.imread(fresh / "bounce_1.tiff").shape == (31, 42)


@pytest.mark.parametrize("flag, value, match", [
    ("--sigma-t", "-1", "sigma_t must be > 0"),
    ("--albedo", "1.5", "albedo must lie in"),
    ("--g", "1", "g must lie in"),
])
def test_bad_medium_is_one_line_exit_2(tmp_path, capsys, flag, value, match):
    cap = make_capture(tmp_path)
    values = {"--sigma-t": "0.5", "--albedo": "0.8", "--g": "0.3", flag: value}
    out = tmp_path / "never"
    code, _, err = run(capsys, "render", cap, *[x for kv in values.items() for x in kv], "--out", out)
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".never*"))


def test_bad_argument_types_exit_2(tmp_path, capsys):
    cap = make_capture(tmp_path)
    assert main(["render", str(cap), "--sigma-t", "abc", "--albedo", "0.8", "--g", "0"]) == 2
    assert "--sigma-t" in capsys.readouterr().err
    assert main(["render", str(cap), "--sigma-t", "1", "--albedo", "0.8", "--g", "0", "--bounces", "0"]) == 2
    err = capsys.readouterr().err
    assert "--bounces" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace('region = [2, 1, 42, 31]', 'region = [2, 1, 2, 31]'), "medium.region"),
    (lambda t: t.replace('region = [2, 1, 42, 31]', 'region = "all"'), "medium.region"),
    (lambda t: t.replace('region = [2, 1, 42, 31]\n', ''), "medium.region"),
    (lambda t: t.replace('[[2.0, 6.0], [2.0, 26.0]]', '[[60.0, 6.0], [60.0, 26.0]]'), "light.entry"),
    (lambda t: t.replace('[[2.0, 6.0], [2.0, 26.0]]', '[2.0, 6.0]'), "light.entry"),
    (lambda t: t.replace('direction_deg = 10.0', 'direction_deg = "east"'), "light.direction_deg"),
    (lambda t: t.replace('direction_deg = 10.0', 'direction_deg = 90.0'), "light.entry"),
    (lambda t: t.replace('pixel_size_mm = 0.5', 'pixel_size_mm = -0.5'), "camera.pixel_size_mm"),
    (lambda t: t.replace('pixel_size_mm = 0.5', 'pixel_sise_mm = 0.5'), "camera.pixel_sise_mm"),
    (lambda t: t.replace('scatterscope-capture/1', 'scatterscope-capture/9'), "format"),
    (lambda t: t + "colour = 1\n", "patterns.colour"),
    (lambda t: t.replace('[light]', '[light\n'), "not valid TOML"),
])
def test_unreadable_geometry_names_file_and_key(tmp_path, capsys, edit, key):
    cap = make_capture(tmp_path, edit(TOML))
    code, _, err = run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--out", tmp_path / "o")
    assert code == 2
    assert str(cap / "capture.toml") in err and key in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_unreadable_first_image_is_refused(tmp_path, capsys):
    cap = make_capture(tmp_path)
    (cap / "a.tiff").write_bytes(b"not a tiff at all")
    code, _, err = run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--out", tmp_path / "o")
    assert code == 2 and "a.tiff" in err and "patterns.images" in err


def test_render_takes_the_frame_shape_from_the_first_image(tmp_path, capsys):
    cap = make_capture(tmp_path)
    tifffile.imwrite(cap / "a.tiff", np.zeros((40, 50), np.uint16))
    code, _, _ = run(capsys, "render", cap, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3, "--bounces", 1,
                     "--out", tmp_path / "o")
    assert code == 0 and tifffile.imread(tmp_path / "o" / "bounce_1.tiff").shape == (40, 50)


def test_missing_capture_toml(tmp_path, capsys):
    code, _, err = run(capsys, "render", tmp_path, "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3)
    assert code == 2 and "missing capture.toml" in err


def test_render_reads_the_mitsuba_capture_geometry(mitsuba, tmp_path, capsys):
    out = tmp_path / "milk-a"
    code, _, _ = run(capsys, "render", mitsuba / "milk-a", "--sigma-t", 0.5, "--albedo", 0.8, "--g", 0.3,
                     "--bounces", 1, "--out", out)
    assert code == 0
    rendered = tifffile.imread(out / "bounce_1.tiff")
    truth = tifffile.imread(mitsuba / "milk-a" / "truth" / "single_analytic.tiff")
    assert rendered.shape == truth.shape == (60, 80)
    # Same exponential along the beam: the ratio between columns 2 and 10 agrees.
    rows = slice(14, 46)
    ours = rendered[rows, 2].mean() / rendered[rows, 10].mean()
    theirs = truth[rows, 2].mean() / truth[rows, 10].mean()
    assert ours == pytest.approx(theirs, rel=1e-3)


def test_demo_simulates_analyses_and_compares_with_truth(tmp_path, capsys):
    code, stdout, _ = run(capsys, "demo", "--out", tmp_path / "demo")
    assert code == 0 and "truth" in stdout and "naive (paper)" in stdout
    assert (tmp_path / "demo" / "analysis" / "result.json").is_file()
    assert (tmp_path / "demo" / "capture" / "truth" / "truth.json").is_file()
    channel = json.loads((tmp_path / "demo" / "analysis" / "result.json").read_text())["channels"][0]
    truth = json.loads((tmp_path / "demo" / "capture" / "truth" / "truth.json").read_text())
    assert truth["sigma_t"] == 0.5 and truth["albedo"] == 0.8 and truth["g"] == 0.3
    # the project's targets: 1 %, 0.01, 0.02; and the truth the demo printed inside each interval
    assert channel["sigma_t"] == pytest.approx(0.5, rel=0.01) and channel["albedo"] == pytest.approx(0.8, abs=0.01)
    assert channel["g"] == pytest.approx(0.3, abs=0.02)
    for name in ("sigma_t", "albedo", "g"):
        lo, hi = channel["intervals_95"][name]
        assert lo <= truth[name] <= hi and f"{truth[name]:7.4f}" in stdout
    code, _, err = run(capsys, "demo", "--out", tmp_path / "demo")
    assert code == 2 and "--force" in err
    (tmp_path / "mine").mkdir()
    code, _, err = run(capsys, "demo", "--out", tmp_path / "mine", "--force")
    assert code == 2 and "kept" in err  # not the tool's: never replaced
