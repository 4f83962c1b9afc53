"""The analysis (paper Sec. 5): corrected estimates against simulated truth, the naive ones beside them."""

import json
import math
import re

import h5py
import numpy as np
import pytest
import tifffile

from scatterscope.analysis import analyze
from scatterscope.capture import read_capture
from scatterscope.cli import main

TRUTH = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3}  # 1/mm, with 0.5 mm pixels: 0.25/px, mean free path 4 px
MEDIUM = ["--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3"]
IDEAL = ["--no-noise", "--bits", "32", "--blur", "0", "--projector-black", "0"]


def simulate(tmp_path, name, *extra, medium=MEDIUM):
    out = tmp_path / name
    assert main(["simulate", *medium, "--size", "40x30", *extra, "--out", str(out)]) == 0
    return out


# Measured on noise-free 40 x 30 captures with the paper's max/min separation (relative error of
# naive sigma_t, naive albedo, naive g - 0.3): width 1: -0.5 %, -14 %, +0.06; 2: -1.6 %, -29 %, +0.12;
# 4: -5.5 %, -55 %, +0.21; 8: -15 %, -80 %, +0.26. The corrected fit recovers the medium at every
# width to better than 1e-4. NAIVE are regression values, on purpose: the naive estimate is the paper's
# method, whose bias on a capture has no closed form; they keep it the paper's (its bias growing with the
# width, as in the paper's Fig. 10), while the corrected estimate is held to the truth.
NAIVE = {1: (-0.005, -0.140, 0.058), 4: (-0.055, -0.547, 0.206), 8: (-0.152, -0.804, 0.257)}


@pytest.mark.parametrize("width", [1, 4, 8])  # 2 px lies between; its numbers stay above
def test_corrected_fit_removes_the_separation_bias(tmp_path, width):
    cap = read_capture(simulate(tmp_path, "cap", "--width", str(width), "--shifts", str(2 * width), *IDEAL))
    result = analyze(cap, estimator="minmax")
    est, naive = result.channels[0].estimate, result.channels[0].naive
    assert result.unit == "1/mm" and est.unit == naive.unit == "1/mm" and result.pixel_size == 0.5
    assert est.sigma_t == pytest.approx(TRUTH["sigma_t"], rel=1e-3)  # the API in the capture's unit, as its files
    assert est.albedo == pytest.approx(0.8, rel=1e-3)
    assert est.g == pytest.approx(0.3, abs=2e-3)
    want = NAIVE[width]
    assert naive.sigma_t / TRUTH["sigma_t"] - 1 == pytest.approx(want[0], abs=0.01)
    assert naive.albedo / 0.8 - 1 == pytest.approx(want[1], abs=0.03)
    assert naive.g - 0.3 == pytest.approx(want[2], abs=0.03)


def test_analyze_a_realistic_capture(tmp_path, capsys):
    # Default rig: projector blur 0.5 px (unknown to the analysis), black level 0.01, 16 bits, shot and read noise.
    cap = simulate(tmp_path, "cap")
    out = tmp_path / "an"
    assert main(["analyze", str(cap), "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "corrected" in summary and "naive (paper)" in summary
    record = json.loads((out / "result.json").read_text())
    assert record["format"] == "scatterscope-result/1" and record["unit"] == "1/mm"
    ch = record["channels"][0]
    # Measured: sigma_t 0.5005, albedo 0.8001, g 0.3020, blur 0.50 px (camera pedestal 66 DN, the default).
    assert ch["sigma_t"] == pytest.approx(0.5, rel=0.01) and ch["albedo"] == pytest.approx(0.8, rel=0.01)
    assert ch["g"] == pytest.approx(0.3, abs=0.02) and ch["projector_blur_px"] == pytest.approx(0.5, abs=0.1)
    for name, value in TRUTH.items():
        lo, hi = ch["intervals_95"][name]
        assert lo <= value <= hi, (name, lo, hi)
    assert set(ch["naive"]) >= {"sigma_t", "sigma_s", "albedo", "g"} and ch["bounces"] >= 10
    truth = tifffile.imread(cap / "truth" / "all.tiff")
    bounces = np.stack([tifffile.imread(out / f"bounce_{k}.tiff") for k in range(1, ch["bounces"] + 1)])
    # the decomposition (Eq. 11) of the fitted medium against the true light: measured 0.16 %, the
    # fit's own error (0.1 % in the parameters) times the images' sensitivity to them
    assert np.linalg.norm(bounces.sum(axis=0) - truth) / np.linalg.norm(truth) < 0.01
    with h5py.File(out / "lightfield.h5") as f:
        assert f["L"].shape == (ch["bounces"], 64, 30, 40) and f.attrs["scale_c"] == pytest.approx(ch["c"])
    assert main(["analyze", str(cap), "--out", str(out)]) == 2  # no overwrite without --force


def test_slanted_rays_are_analysed_as_straight_ones(tmp_path):
    # rays at 20 deg to the wall (the footprint of every pixel then cuts the stripes obliquely): a noise-free
    # capture of the plane model, analysed end to end, gives back its medium as a straight one does (1e-3)
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "30x24", *IDEAL, "--direction", "20", "--out", str(cap)]) == 0
    assert read_capture(cap).geometry.direction_deg == 20.0
    assert main(["analyze", str(cap), "--no-report", "--out", str(tmp_path / "an")]) == 0
    ch = json.loads((tmp_path / "an" / "result.json").read_text())["channels"][0]
    assert ch["sigma_t"] == pytest.approx(0.5, rel=1e-3) and ch["albedo"] == pytest.approx(0.8, abs=1e-3)
    assert ch["g"] == pytest.approx(0.3, abs=3e-3)


def test_a_preset_in_colour_is_analysed_back_channel_by_channel_and_named(tmp_path, capsys):
    # A published medium (White Grapefruit Juice, undiluted: sigma_t 0.52, 0.55, 0.81 /mm, albedo 0.97, 0.97, 0.93,
    # g 0.55, 0.55, 0.57) simulated as one RGB capture by the default rig (noise, blur 0.5 px, black level 0.01,
    # 16 bits) and analysed by the command line with the fit estimator, each channel on its own.
    from scatterscope.media import preset

    cap, out = tmp_path / "juice", tmp_path / "an"
    assert main(["simulate", "--preset", "white grapefruit juice", "--size", "30x24", "--seed", "1", "--out", str(cap)]) == 0
    truth = json.loads((cap / "truth" / "truth.json").read_text())
    assert truth["preset"] == {"name": "White Grapefruit Juice", "concentration": 1.0}
    assert tifffile.imread(cap / "stripe_00.tiff").shape == (24, 30, 3)
    for t, m in zip(truth["channels"], preset("White Grapefruit Juice").media()):  # the table's own numbers, 1/mm
        assert t["sigma_t"] == pytest.approx(m.sigma_t, rel=1e-12) and t["g"] == m.g
    assert main(["analyze", str(cap), "--estimator", "fit", "--out", str(out)]) == 0
    record = json.loads((out / "result.json").read_text())
    assert record["estimator"] == "fit" and len(record["channels"]) == 3
    for ch, t in zip(record["channels"], truth["channels"]):
        # the noisy single-channel capture's accuracy (test_analyze_a_realistic_capture), channel by channel
        assert ch["sigma_t"] == pytest.approx(t["sigma_t"], rel=0.01) and ch["albedo"] == pytest.approx(t["albedo"], abs=0.01)
        assert ch["g"] == pytest.approx(t["g"], abs=0.03)
    best = record["presets"]["nearest"][0]  # what was measured, named, at the concentration simulated
    assert best["name"] == "White Grapefruit Juice" and best["near"] and best["concentration"] == pytest.approx(1.0, rel=0.01)
    assert record["presets"]["nearest"][1]["distance"] > 1.0 and "White Grapefruit Juice" in capsys.readouterr().out
    for c, name in enumerate("RGB"):  # a light field per channel, each of its own medium, in 1/mm
        with h5py.File(out / f"lightfield_{name}.h5") as f:
            assert f.attrs["unit"] == "1/mm" and f.attrs["scale_c"] == pytest.approx(record["channels"][c]["c"])
            assert f.attrs["sigma_t_per_px"] == pytest.approx(record["channels"][c]["sigma_t"] * 0.5)
    assert not (out / "lightfield.h5").exists()
    from scatterscope.viewer import read_viewer_data
    viewer = read_viewer_data(out / "viewer.h5")
    assert len(viewer) == 3
    for arrays, ch in zip(viewer, record["channels"]):  # the viewer's sigma_s per px is the channel's, rounded
        assert arrays["attrs"]["sigma_s"] == pytest.approx(ch["sigma_s"] * 0.5, rel=1e-3)
    page = (out / "viewer.html").read_text()
    data = page.split('<script id="data" type="application/json">', 1)[1].split("</script>", 1)[0]
    embedded = json.loads(data.replace("<\\/", "</"))["channels"]
    assert [c["attrs"]["g"] for c in embedded] == pytest.approx([ch["g"] for ch in record["channels"]], abs=1e-3)


@pytest.mark.parametrize("extra, size, message", [
    (["--sigma-t", "8", "--albedo", "0.8", "--g", "0.3"], "40x30", "too dense"),
    (MEDIUM + ["--peak", "0.002", "--bits", "8"], "40x30", "too little signal"),
    (MEDIUM, "4x30", "the beam crosses only"),
])
def test_unanalysable_captures_are_refused_with_the_number(tmp_path, capsys, extra, size, message):
    cap = tmp_path / "cap"
    assert main(["simulate", *extra, "--size", size, "--out", str(cap)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(cap), "--out", str(tmp_path / "an")]) == 3
    err = capsys.readouterr().err
    assert message in err and not (tmp_path / "an").exists()
    # the number that failed, and it is on the failing side of its threshold (fit.attenuation's checks)
    numbers = [float(v) for v in re.findall(r"(\d+\.\d+)", err)]
    measured, limit = {"too dense": (numbers[0], 3.0), "too little signal": (numbers[0], 10.0),
                       "the beam crosses only": (numbers[0], 4.0)}[message]
    assert 0.0 <= measured < limit


def test_force_goes_on_and_lists_the_failed_check(tmp_path, capsys):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "30x20", "--peak", "0.004", "--bits", "8", "--out", str(cap)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(cap), "--force", "--json", "--no-report", "--out", str(tmp_path / "an")]) == 0
    record = json.loads((tmp_path / "an" / "result.json").read_text())
    assert any("signal" in d for d in record["channels"][0]["diagnostics"])
    assert json.loads(capsys.readouterr().out) == record  # --json prints result.json itself


def test_a_corrected_fit_that_did_not_converge_is_named_in_the_diagnostics(tmp_path, capsys, monkeypatch):
    # Such fits' intervals held the truth about 4 times in 5 in the coverage studies (docs/validation.md): the
    # summary and result.json say so, and a converged fit's say nothing of it.
    import dataclasses

    import scatterscope.analysis as analysis

    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "30x20", "--out", str(cap)]) == 0
    fitted = analysis.fit_corrected
    for converged in (True, False):
        monkeypatch.setattr(analysis, "fit_corrected", lambda *a, converged=converged, **k: dataclasses.replace(
            fitted(*a, **k), success=converged, message="stopped at anchor 6, the steps still longer"))
        capsys.readouterr()
        out = tmp_path / f"an-{converged}"
        assert main(["analyze", str(cap), "--no-report", "--out", str(out)]) == 0
        named = [d for d in json.loads((out / "result.json").read_text())["channels"][0]["diagnostics"]
                 if "did not converge (stopped at anchor 6" in d]
        assert len(named) == (0 if converged else 1)
        assert ("did not converge" in capsys.readouterr().out) is not converged


def test_a_swept_capture_is_not_analysed_as_one_medium(tmp_path, capsys):
    cap = tmp_path / "sw"
    assert main(["simulate", "--slice", "0.5,0.8,0.3", "--slice", "0.2,0.9,0.3", "--size", "20x20", "--out", str(cap)]) == 0
    assert main(["analyze", str(cap), "--out", str(tmp_path / "an")]) == 3
    assert "swept" in capsys.readouterr().err


def test_intervals_ignore_a_parameter_that_was_not_estimated():
    # With the blur held (--blur given, or the plane fit beside the slab) its row of cov is NaN.
    from scatterscope.fit import Estimate
    cov = np.full((5, 5), np.nan)
    cov[:4, :4] = np.diag([1e-4, 4e-4, 9e-4, 1.0])
    e = Estimate(0.25, 0.2, 0.3, 1.0, 0.0, 8, 0.0, cov)
    assert e.interval("sigma_t") == pytest.approx((0.25 - 1.96 * 0.01, 0.25 + 1.96 * 0.01), rel=1e-3)
    # the delta method by hand: albedo = sigma_s / sigma_t, var = (sigma_s / sigma_t^2)^2 var_t + var_s / sigma_t^2
    half = 1.959964 * math.sqrt((0.2 / 0.25**2) ** 2 * 1e-4 + 4e-4 / 0.25**2)
    assert e.interval("albedo") == pytest.approx((0.8 - half, 0.8 + half), rel=1e-3)
    assert np.isnan(e.interval("blur")[0])


def test_an_estimate_on_a_bound_gets_the_part_of_its_interval_inside():
    from scatterscope.fit import Estimate
    cov = np.full((5, 5), np.nan)
    cov[:4, :4] = np.diag([1e-6, 1e-4, 1e-4, 1.0])
    e = Estimate(0.25, 0.2499, 0.3, 1.0, 0.0, 8, 0.0, cov)  # albedo 0.9996: the fit wants no absorption
    assert e.at_bound("albedo") and e.at_bound("sigma_s") and not e.at_bound("g")
    lo, hi = e.interval("albedo")
    assert hi == 1.0 and lo == pytest.approx(0.9996 - 1.959964 * math.sqrt(1e-4 / 0.25**2 + (0.2499 / 0.0625) ** 2 * 1e-6),
                                             rel=1e-6)
    assert e.interval("sigma_s")[1] == 0.25 and e.interval("sigma_a")[0] == 0.0


def test_the_reduced_scattering_interval_is_the_spread_of_sigma_s_one_minus_g():
    # Against sampling, not the formula again: a forward medium whose sigma_s and g are strongly correlated (as
    # the fit leaves them where single scattering is weak). The delta method's standard deviation of
    # sigma_s (1 - g) matches that of 4e5 normal draws within 1 % (sampling: 0.1 %; the curvature: under 0.1 %).
    from scatterscope.fit.estimate import Z95, Estimate
    sd = np.array([0.004, 0.004, 0.01])  # sigma_t, sigma_s (1/px), g
    corr = np.array([[1.0, 0.99, 0.95], [0.99, 1.0, 0.96], [0.95, 0.96, 1.0]])
    cov = np.full((5, 5), np.nan)
    cov[:3, :3] = corr * np.outer(sd, sd)
    e = Estimate(0.2, 0.19, 0.8, 1.0, 0.0, 16, 0.0, cov)
    draws = np.random.default_rng(3).multivariate_normal([0.2, 0.19, 0.8], cov[:3, :3], size=400_000)
    spread = np.std(draws[:, 1] * (1.0 - draws[:, 2]))
    lo, hi = e.interval("reduced_sigma_s")
    assert e.reduced_sigma_s == pytest.approx(0.038)
    assert (hi - lo) / 2 / Z95 == pytest.approx(spread, rel=0.01)


def test_intervals_hold_the_truth_as_often_as_they_claim(tmp_path):
    # The coverage study's smallest version (benchmarks/bench_coverage.py has 48 slab cases): four seeds of the
    # realistic rig. With 95 % intervals, three or more of the four miss the truth with probability 5e-4; and
    # the RMS error over the seeds, s, against the claimed standard deviation (half-width / 1.96) has
    # 4 s^2 / sigma^2 ~ chi^2(4), so s / sigma lies in [0.15, 2.15] with probability 0.998.
    seeds = (1, 2, 3, 4)
    rows = []
    for seed in seeds:
        cap = read_capture(simulate(tmp_path, f"cap{seed}", "--seed", str(seed), "--size", "32x24"))
        result = analyze(cap)
        rows.append(result.channels[0].estimate)
    assert len(repr(result)) < 200 and repr(result).startswith("Result(plane model, fit separation: sigma_t=")
    assert f"albedo={rows[-1].albedo:.4f}" in repr(result) and len(repr(result.channels[0])) < 300
    _check_fit_statistics(result)
    _check_save(result, tmp_path)
    for name, value in TRUTH.items():
        inside = sum(lo <= value <= hi for lo, hi in (e.interval(name) for e in rows))
        assert inside >= 2, (name, [e.interval(name) for e in rows])
        rms = math.sqrt(np.mean([(getattr(e, name) - value) ** 2 for e in rows]))
        claimed = np.median([(e.interval(name)[1] - e.interval(name)[0]) / 2 / 1.96 for e in rows])
        assert 0.15 < rms / claimed < 2.15, (name, rms, claimed)


def _check_fit_statistics(result):
    """What lmfit's MinimizerResult carries, consistent with the estimate it describes."""
    e = result.channels[0].estimate
    assert e.success and e.nfev >= 3 and e.nvarys == len(e.var_names) == 5
    assert 50 < e.ndata <= 2 * 8 * 6  # 4 x 4-px blocks of I1 and IM over the 32 x 24 capture
    assert e.rms_misfit == pytest.approx(math.sqrt(e.chisqr / e.ndata), rel=1e-9)
    assert e.redchi == pytest.approx(e.chisqr / (e.ndata - e.nvarys), rel=1e-12)
    sd = np.sqrt(np.diag(e.covar))
    r = e.correl
    assert r["sigma_t"]["g"] == r["g"]["sigma_t"] == pytest.approx(e.covar[0, 2] / sd[0] / sd[2], rel=1e-9)
    assert all(-1.0 <= v <= 1.0 for row in r.values() for v in row.values())
    report = result.fit_report()
    half = (e.interval("sigma_t")[1] - e.interval("sigma_t")[0]) / 2
    assert f"# data points      = {e.ndata}" in report and f"+/- {half:.4g}" in report and "1/mm" in report
    assert "C(sigma_t, g) = " in report and result._repr_html_().count("<tr>") == 4


def _check_save(result, tmp_path):
    """``Result.save`` writes the folder ``analyze`` writes, atomically, and replaces only what it wrote."""
    from scatterscope.store import OutputError

    record = result.save(tmp_path / "saved", report=False)
    assert json.loads((tmp_path / "saved" / "result.json").read_text()) == json.loads(json.dumps(record))
    assert record["inputs"]["options"]["model"] == "auto" and record["channels"][0]["sigma_t"] == result.channels[0].estimate.sigma_t
    assert (tmp_path / "saved" / "single.tiff").is_file() and (tmp_path / "saved" / "viewer.h5").is_file()
    with pytest.raises(OutputError, match="exists"):
        result.save(tmp_path / "saved")
    result.save(tmp_path / "saved", report=False, force=True)
    (tmp_path / "mine").mkdir()
    with pytest.raises(OutputError):  # a folder scatterscope did not write
        result.save(tmp_path / "mine", force=True)
    with pytest.raises(OutputError):  # never into the capture
        result.save(result.capture.folder / "out", force=True)
