"""3-D objects (paper Sec. 4.2): captures swept across an object, separated into direct and global volumes."""

import json
import re

import numpy as np
import pytest
import tifffile

from scatterscope import Medium
from scatterscope.capture import CaptureError, read_capture
from scatterscope.cli import main
from scatterscope.separate import separate
from scatterscope.simulate import Rig, default_geometry, simulate

SLICES = [(0.1, 0.9, 0.3), (0.5, 0.8, 0.3), (1.0, 0.95, 0.6)]  # 1/mm: a clear, a milky and a dense layer
CLEAN = ["--no-noise", "--bits", "32", "--projector-black", "0", "--blur", "0"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "cap"
    args = ["simulate", "--size", "40x30", "--slice-spacing", "0.5", "--out", str(out), *CLEAN]
    for s in SLICES:
        args += ["--slice", ",".join(map(str, s))]
    assert main(args) == 0
    return out


def test_swept_capture_reads_back_one_stripe_set_per_position(swept):
    cap = read_capture(swept)
    assert [pos for pos, _ in cap.slices()] == [0.0, 0.5, 1.0]
    assert all(len(part.images) == 8 and part.full is not None for _, part in cap.slices())
    truth = json.loads((swept / "truth" / "truth.json").read_text())
    assert [s["sigma_t"] for s in truth["sweep"]] == pytest.approx([s[0] for s in SLICES])


def test_each_cross_section_separates_as_its_own_medium(swept, tmp_path):
    out = tmp_path / "vol"
    assert main(["separate", str(swept), "--out", str(out)]) == 0
    direct, global_ = (tifffile.imread(out / f"{n}.tiff") for n in ("direct", "global"))
    truth_1, truth_m = (tifffile.imread(swept / "truth" / f"{n}.tiff") for n in ("single", "multiple"))
    assert direct.shape == global_.shape == truth_1.shape == (3, 30, 40)
    geo = default_geometry((40, 30))
    scale = json.loads((swept / "truth" / "truth.json").read_text())["scale_dn_per_unit_light"]
    clean = Rig(projector_black=0.0, blur_px=0.0, bits=32, shot_noise=False, read_noise=0.0)
    for i, (sigma_t, albedo, g) in enumerate(SLICES):
        # The same medium captured alone, rescaled to the sweep's common exposure, separates identically.
        alone = simulate(Medium(sigma_t * 0.5, albedo, g), geo, width=4, shifts=8, rig=clean)
        sep = separate([c[..., None] for c in alone.clean], alone.patterns, geo)
        k = scale / alone.scale
        np.testing.assert_allclose(direct[i], k * sep.single[..., 0], rtol=1e-4, atol=1e-6 * direct[i].max())
        np.testing.assert_allclose(global_[i], k * sep.multiple[..., 0], rtol=1e-4, atol=1e-6 * global_[i].max())
    # Against the known answer, the leak of 4-px stripes grows with the layer's density. Measured
    # (relative L2 of the direct part): 0.072, 0.190, 0.828. Regression values: the exact check is the
    # comparison above with each medium captured alone; these keep the leak of each layer what it was.
    err = [np.linalg.norm(direct[i] - truth_1[i]) / np.linalg.norm(truth_1[i]) for i in range(3)]
    assert err == pytest.approx([0.072, 0.190, 0.828], abs=0.02)
    assert (out / "direct.png").is_file() and json.loads((out / "separation.json").read_text())["positions_mm"] == [0.0, 0.5, 1.0]


def test_info_describes_each_cross_section(swept, capsys):
    assert main(["info", str(swept)]) == 0
    out = capsys.readouterr().out
    assert "swept: 3 cross-sections at [0.0, 0.5, 1.0] mm" in out
    # noise-free, no black level: over a period of shifts the patterns' mean is the full image's half, exactly
    rows = re.findall(r"at ([\d.]+) mm, channel 0: .*pattern mean / full ([\d.]+) \(expected ([\d.]+)\)", out)
    assert [float(r[0]) for r in rows] == [0.0, 0.5, 1.0]
    assert all(float(r[1]) == pytest.approx(0.5, abs=1e-3) and float(r[2]) == 0.5 for r in rows)


def test_a_noisy_sweep_separates_without_bias(tmp_path):
    # The default rig's shot and read noise on two cross-sections, separated by the fit estimator, against the
    # same sweep without noise: per cross-section the mean difference of the direct part is within four of its
    # standard errors (the max/min estimator would be biased up by the noise; the fit is not).
    args = ["simulate", "--size", "30x20", "--slice-spacing", "0.5", "--slice", "0.1,0.9,0.3", "--slice", "0.5,0.8,0.3"]
    for name, noise in (("noisy", []), ("clean", ["--no-noise"])):
        assert main([*args, *noise, "--out", str(tmp_path / name)]) == 0
        assert main(["separate", str(tmp_path / name), "--estimator", "fit", "--out", str(tmp_path / f"{name}-sep")]) == 0
    noisy, clean = (tifffile.imread(tmp_path / f"{n}-sep" / "direct.tiff").astype(float) for n in ("noisy", "clean"))
    assert noisy.shape == clean.shape == (2, 20, 30)
    for i in range(2):
        lit = clean[i] > 0.05 * clean[i].max()
        d = (noisy[i] - clean[i])[lit]
        assert abs(d.mean()) < 4 * d.std() / np.sqrt(d.size), (i, d.mean(), d.std())
        assert d.std() < 0.1 * clean[i][lit].mean()  # and the noise is the rig's, a few per cent, not a failure


def _sweep_toml(folder, sweep_lines, patterns_extra=""):
    (folder / "capture.toml").write_text(f"""format = "scatterscope-capture/1"
[medium]
region = [0, 0, 40, 30]
[light]
entry = [[0.0, 5.0], [0.0, 25.0]]
direction_deg = 0.0
[patterns]
kind = "stripes"
width_px = 4
{patterns_extra}
[sweep]
{sweep_lines}
""")


@pytest.mark.parametrize("lines, extra, key", [
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "b.tiff"]]', 'images = ["a.tiff", "b.tiff"]',
     "patterns.images"),
    ('positions_mm = [1.0, 0.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "b.tiff"]]', "", "sweep.positions_mm"),
    ('positions_mm = []\nimages = []', "", "sweep.positions_mm"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"]]', "", "sweep.images"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff"]]', "", "sweep.images"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "b.tiff", "a.tiff"]]', "", "same number of shifts"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "../b.tiff"]]', "", "leaves the capture folder"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "b.tiff"]]\nfull = ["a.tiff"]', "", "sweep.full"),
    ('positions_mm = [0.0, 1.0]\nimages = [["a.tiff", "b.tiff"], ["a.tiff", "c.tiff"]]', "", "c.tiff: sweep.images: missing image"),
    ('positions_mm = [0.0]\nimages = [["a.tiff", "b.tiff"]]\nspacing = 1', "", "sweep.spacing"),
])
def test_sweep_refusals(tmp_path, lines, extra, key):
    for name in ("a.tiff", "b.tiff"):
        tifffile.imwrite(tmp_path / name, np.zeros((30, 40), np.uint16))
    _sweep_toml(tmp_path, lines, extra)
    with pytest.raises(CaptureError, match=key.replace(".", r"\.")):
        read_capture(tmp_path)


def test_simulate_needs_one_medium_or_slices(tmp_path, capsys):
    assert main(["simulate", "--size", "20x20", "--out", str(tmp_path / "x")]) == 2
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--slice", "0.5,0.8,0.3",
                 "--out", str(tmp_path / "x")]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["simulate", "--slice", "0.5,0.8", "--out", str(tmp_path / "x")]) == 2
    assert "SIGMA_T,ALBEDO,G" in capsys.readouterr().err and not (tmp_path / "x").exists()
