import tomllib

import imageio.v3 as iio
import numpy as np
import pytest

from scatterscope.cli import main
from scatterscope.patterns import PatternSet
from scatterscope.store import MARKER


@pytest.mark.parametrize("width, shifts", [(4, 8), (4, 2), (3, 6), (5, 10)])
def test_stripes_have_exact_counts_periods_and_shifts(width, shifts):
    ps = PatternSet(width, shifts, (64, 8))
    stack = np.stack([ps.image(k) for k in range(shifts)]).astype(int)
    assert stack.shape == (shifts, 8, 64) and set(np.unique(stack)) == {0, 255}
    lit = stack[:, 0, :] == 255
    for k in range(shifts):
        row = lit[k]
        step = k * 2 * width // shifts  # image k is image 0 moved right by k steps
        np.testing.assert_array_equal(row[step:], lit[0][: 64 - step])
        np.testing.assert_array_equal(row[: 2 * width * (64 // (2 * width))].reshape(-1, 2 * width).sum(axis=1), width)
    # over one period every projector column is lit in exactly half of the images
    assert (lit.sum(axis=0) == shifts // 2).all()
    assert (stack == stack[:, :1, :]).all()  # vertical stripes: constant down each column


def test_horizontal_stripes_vary_down_the_rows():
    img = PatternSet(2, 4, (6, 12), "horizontal").image(1)
    assert img.shape == (12, 6)
    np.testing.assert_array_equal(img[:, 0] == 255, [0, 1, 1, 0] * 3)
    assert (img == img[:, :1]).all()


def test_sine_patterns_sum_to_a_constant():
    ps = PatternSet(4, 4, (32, 2), kind="sine")
    profiles = np.stack([ps.profile(k) for k in range(4)])
    np.testing.assert_allclose(profiles.sum(axis=0), 2.0, atol=1e-12)
    np.testing.assert_allclose(profiles[:, 0], [1.0, 0.5, 0.0, 0.5], atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(width=4, shifts=3), "cannot cover the period"),
    (dict(width=4, shifts=1), "at least 2 shifts"),
    (dict(width=4, shifts=2, kind="sine"), "at least 3 shifts"),
    (dict(width=0, shifts=2), "width"),
    (dict(width=2.5, shifts=5), "whole number"),
])
def test_impossible_sets_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PatternSet(**kwargs)


def test_cli_writes_pngs_and_a_matching_manifest(tmp_path, capsys):
    out = tmp_path / "pat"
    assert main(["patterns", "--width", "4", "--shifts", "8", "--size", "40x6", "--out", str(out)]) == 0
    manifest = tomllib.loads((out / "patterns.toml").read_text())
    assert manifest["shifts"] == 8 and manifest["period_projector_px"] == 8 and manifest["size"] == [40, 6]
    ps = PatternSet(4, 8, (40, 6))
    for k, name in enumerate(manifest["images"]):
        img = iio.imread(out / name)
        assert img.dtype == np.uint8 and img.shape == (6, 40)
        np.testing.assert_array_equal(img, ps.image(k))
    assert (iio.imread(out / manifest["white"]) == 255).all()
    assert (iio.imread(out / manifest["black"]) == 0).all()
    assert sorted(p.name for p in out.iterdir()) == sorted(manifest["images"] + ["white.png", "black.png", "patterns.toml",
                                                                          MARKER])


def test_cli_writes_sine_patterns_of_the_capture_formats_phase(tmp_path):
    # capture-format.md: image k is 0.5 (1 + cos(2 pi (u - k s) / (2 w))) at pixel u, s = 2 w / shifts; here
    # typed from that formula, 8 bits rounded, horizontal (varying down the rows)
    out = tmp_path / "sine"
    assert main(["patterns", "--kind", "sine", "--width", "5", "--shifts", "3", "--size", "7x30",
                 "--orientation", "horizontal", "--out", str(out)]) == 0
    manifest = tomllib.loads((out / "patterns.toml").read_text())
    assert manifest["kind"] == "sine" and manifest["images"] == ["sine_00.png", "sine_01.png", "sine_02.png"]
    u = np.arange(30.0)
    for k, name in enumerate(manifest["images"]):
        expect = np.round(255 * 0.5 * (1 + np.cos(2 * np.pi * (u - k * 10 / 3) / 10)))
        img = iio.imread(out / name)
        assert img.shape == (30, 7) and (img == expect[:, None]).all()


@pytest.mark.parametrize("argv, match", [
    (["--width", "4", "--shifts", "3"], "cannot cover the period"),
    (["--width", "4", "--shifts", "2", "--kind", "sine"], "at least 3 shifts"),
])
def test_cli_refuses_with_one_line_and_writes_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "pat"
    assert main(["patterns", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_cli_bad_size_exits_2(tmp_path, capsys):
    assert main(["patterns", "--width", "4", "--shifts", "2", "--size", "1280", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "--size" in err and len(err.strip().splitlines()) == 1
