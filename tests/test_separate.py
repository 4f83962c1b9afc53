"""Separation of single and multiple scattering against simulated truth and the Mitsuba renders."""

import json
from dataclasses import replace

import numpy as np
import pytest
import tifffile

from scatterscope import Medium, Pattern, render_bounces
from scatterscope.capture import read_capture
from scatterscope.cli import main
from scatterscope.separate import footprint_response, separate
from scatterscope.simulate import Rig, default_geometry, simulate

MEDIUM = Medium(0.25, 0.8, 0.3)  # 1/px, milk-like: mean free path 4 px
GEO = default_geometry((80, 60))
BEAM = GEO.beam_mask()
CLEAN = Rig(projector_black=0.0, blur_px=0.0, bits=32, shot_noise=False, read_noise=0.0)


def rel(a, b, where=BEAM):
    return np.linalg.norm(a[where] - b[where]) / np.linalg.norm(b[where])


def channels(images):
    return [np.asarray(x, float)[..., None] for x in images]


def errors(sim, estimator="minmax", black=0.0):
    sep = separate(channels(sim.clean), sim.patterns, sim.geometry, projector_black=black, estimator=estimator)
    return rel(sep.single[..., 0], sim.single), rel(sep.multiple[..., 0], sim.multiple)


def test_errors_shrink_as_the_stripes_get_finer():
    # Noise-free, no blur, 1-px shifts. Measured (80 x 60, over the beam), I1 / IM relative L2:
    # width 1: 0.036 / 0.077, 2: 0.077 / 0.167, 4: 0.175 / 0.377, 8: 0.296 / 0.641. The error is the
    # multiple scattering of the pixel's own stripe, which lands in Imax and is missing from Imin.
    # Regression values on purpose: that leak has no closed form (it is the forward model's own-stripe light,
    # which test_solver_vs_mc and the Mitsuba tests check); they pin the paper's estimator to its known bias
    # and its growth with the width (paper Fig. 10), so a change to the separation shows here.
    measured = {w: errors(simulate(MEDIUM, GEO, width=w, shifts=2 * w, rig=CLEAN)) for w in (1, 2, 4, 8)}
    expect = {1: (0.036, 0.077), 2: (0.077, 0.167), 4: (0.175, 0.377), 8: (0.296, 0.641)}
    for w, (e1, em) in measured.items():
        assert e1 == pytest.approx(expect[w][0], abs=0.01) and em == pytest.approx(expect[w][1], abs=0.02)
    singles = [measured[w][0] for w in (1, 2, 4, 8)]
    assert singles == sorted(singles)


def test_projector_black_level_is_removed_exactly():
    b = 0.05
    dark = simulate(MEDIUM, GEO, width=4, shifts=8, rig=replace(CLEAN, projector_black=b))
    ideal = simulate(MEDIUM, GEO, width=4, shifts=8, rig=CLEAN)
    for estimator in ("minmax", "fit"):
        want = separate(channels(ideal.clean), ideal.patterns, GEO, estimator=estimator)
        got = separate(channels(dark.clean), dark.patterns, GEO, projector_black=b, estimator=estimator)
        naive = separate(channels(dark.clean), dark.patterns, GEO, estimator=estimator)
        # The scale of both captures is set by the same full image, so they compare directly.
        assert rel(got.single, want.single, BEAM[..., None]) < 1e-6
        assert rel(got.multiple, want.multiple, BEAM[..., None]) < 1e-6
        assert rel(naive.single, want.single, BEAM[..., None]) > 0.04  # measured 0.05
        assert rel(naive.multiple, want.multiple, BEAM[..., None]) > 0.04  # measured 0.10-0.11


def test_black_level_unmixing_equals_nayar_where_the_ideal_model_holds():
    rng = np.random.default_rng(0)
    direct, global_, b = rng.random((5, 7, 1)), rng.random((5, 7, 1)), 0.08
    lit = [np.ones((5, 7, 1)) if k < 2 else np.zeros((5, 7, 1)) for k in range(4)]
    images = [(1 - b) * (direct * r + global_ / 2) + b * (direct + global_) for r in lit]
    sep = separate(images, [Pattern(2, k) for k in range(4)], GEO, projector_black=b)
    hi, lo = np.max(images, axis=0), np.min(images, axis=0)
    np.testing.assert_allclose(sep.single, (hi - lo) / (1 - b), rtol=1e-6)
    np.testing.assert_allclose(sep.multiple, 2 * (lo - b * hi) / (1 - b * b), rtol=1e-6)
    np.testing.assert_allclose(sep.single, direct, rtol=1e-6)
    np.testing.assert_allclose(sep.multiple, global_, rtol=1e-6)


def test_fit_removes_the_noise_bias_of_max_and_min():
    # 16-bit camera, 20000 e- full well, 5 e- read noise; bias = mean over the bright beam of
    # (noisy - noise-free) for the same estimator. Measured over 4 seeds: minmax +1.3 % in I1 and
    # -2.1 % in IM (max of noisy samples is high, min low); fit -0.003 % and +0.03 %.
    region = BEAM & (np.arange(80)[None, :] < 30)
    clean = simulate(MEDIUM, GEO, width=4, shifts=8, rig=Rig(projector_black=0.0, blur_px=0.0, shot_noise=False, read_noise=0.0))
    bias = {}
    for estimator in ("minmax", "fit"):
        ref = separate(channels(clean.clean), clean.patterns, GEO, estimator=estimator)
        runs = []
        for seed in (1, 2):
            # no pedestal, as in the noise-free reference (the same scale); the beam's pixels never clip at 0
            noisy = simulate(MEDIUM, GEO, width=4, shifts=8, rig=Rig(projector_black=0.0, blur_px=0.0, camera_black=0.0, seed=seed))
            sep = separate(channels(noisy.frames), noisy.patterns, GEO, estimator=estimator)
            runs.append([(sep.single - ref.single)[..., 0][region].mean() / ref.single[..., 0][region].mean(),
                         (sep.multiple - ref.multiple)[..., 0][region].mean() / ref.multiple[..., 0][region].mean()])
        bias[estimator] = np.mean(runs, axis=0)
    assert bias["minmax"][0] > 0.008 and bias["minmax"][1] < -0.012
    assert abs(bias["fit"][0]) < 0.001 and abs(bias["fit"][1]) < 0.002


def test_footprint_response_is_the_lit_fraction_of_slanted_pixels():
    geo = default_geometry((80, 60), 20.0)
    full = geo.embed(render_bounces(MEDIUM, geo, bounces=1).unit_images[0])
    for shift in (0.0, 1.0):
        p = Pattern(1.0, shift)
        lit = geo.embed(render_bounces(MEDIUM, geo, bounces=1, pattern=p).unit_images[0])
        inside = geo.beam_mask() & (full > 1e-3 * full.max())
        np.testing.assert_allclose(footprint_response(geo, p)[inside], lit[inside] / full[inside], atol=0.02)


def test_sinusoids_separate_by_amplitude_and_mean():
    # Fine sinusoids: the same leak as stripes of the same period, no worse. Measured: I1 0.079 / 0.151,
    # IM 0.171 / 0.327 for periods of 4 and 8 px (stripes of width 2 and 4: 0.077 / 0.175, 0.167 / 0.377).
    e2 = errors(simulate(MEDIUM, GEO, width=2, shifts=4, kind="sine", rig=CLEAN))
    e4 = errors(simulate(MEDIUM, GEO, width=4, shifts=8, kind="sine", rig=CLEAN))
    assert e2[0] == pytest.approx(0.079, abs=0.01) and e4[0] == pytest.approx(0.151, abs=0.01)
    assert e2[1] < e4[1] < 0.377


def test_saturated_pixels_are_masked_never_a_number(tmp_path, capsys):
    out = tmp_path / "hot"
    main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30", "--peak", "2",
          "--bits", "8", "--out", str(out)])
    assert main(["separate", str(out), "--out", str(tmp_path / "sep")]) == 0
    single = tifffile.imread(tmp_path / "sep" / "single.tiff")
    mask = tifffile.imread(tmp_path / "sep" / "mask.tiff").astype(bool)
    saturated = read_capture(out).extrema().saturated[..., 0]
    assert saturated.any() and np.array_equal(mask, saturated) and np.isnan(single[mask]).all()
    assert np.isfinite(single[~mask]).all()


def test_separate_command_writes_images_previews_and_record(tmp_path, capsys):
    cap = tmp_path / "cap"
    main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30", "--out", str(cap)])
    out = tmp_path / "sep"
    assert main(["separate", str(cap), "--estimator", "fit", "--out", str(out)]) == 0
    for name in ("single", "multiple"):
        assert tifffile.imread(out / f"{name}.tiff").dtype == np.float32
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    record = json.loads((out / "separation.json").read_text())
    assert record["estimator"] == "fit" and record["shifts"] == 8
    assert main(["separate", str(cap), "--out", str(out)]) == 2 and "--force" in capsys.readouterr().err
    (cap / "stripe_03.tiff").unlink()
    assert main(["separate", str(cap), "--out", str(tmp_path / "never")]) == 2
    assert "stripe_03.tiff" in capsys.readouterr().err and not (tmp_path / "never").exists()


@pytest.mark.parametrize("case, single_err, multiple_err", [("milk-a", 0.69, 0.42), ("milk-b", 1.28, 0.42)])
def test_mitsuba_separation_is_as_far_from_truth_as_the_leak_makes_it(mitsuba, tmp_path, case, single_err, multiple_err):
    # Over the lit rows and the densely sampled columns 0-15. With 4-px stripes and a mean free path of
    # 4-6 px, Imax - Imin holds the stripe's own multiple scattering: measured 1.78x (milk-a) and 2.45x
    # (milk-b) the true single scattering, and 2 Imin 0.62x and 0.61x the true multiple. The renders'
    # noise moves these L2 errors by about 0.02, so the limits are +-0.05.
    assert main(["separate", str(mitsuba / case), "--out", str(tmp_path / "sep")]) == 0
    band = (slice(10, 50), slice(0, 16))
    got = {n: tifffile.imread(tmp_path / "sep" / f"{n}.tiff")[band] for n in ("single", "multiple")}
    truth = {n: tifffile.imread(mitsuba / case / "truth" / f"{n}.tiff")[band] for n in ("single", "multiple")}
    err = {n: np.linalg.norm(got[n] - truth[n]) / np.linalg.norm(truth[n]) for n in got}
    assert err["single"] == pytest.approx(single_err, abs=0.05)
    assert err["multiple"] == pytest.approx(multiple_err, abs=0.05)


def test_fit_reports_the_noise_variance_of_its_estimates():
    # Pixels P_k = IM / 2 + I1 r_k + noise of known sigma, with a black level mixed in: the variance the
    # fit reports must match the scatter of its estimates over repeated captures (200 of them).
    patterns = [Pattern(4.0, float(k)) for k in range(8)]
    responses = np.stack([footprint_response(GEO, p) for p in patterns])
    rng = np.random.default_rng(4)
    sigma, black = 0.01, 0.03
    runs = []
    for _ in range(200):
        clean = 0.2 + 0.5 * responses
        noisy = (1 - black) * clean + black * clean.mean(axis=0) * 2 + rng.normal(0.0, sigma, responses.shape)
        runs.append(separate((im[..., None] for im in noisy), patterns, GEO, projector_black=black, estimator="fit"))
    inside = BEAM & (np.arange(80)[None, :] > 2) & (np.arange(80)[None, :] < 77)
    for name in ("single", "multiple"):
        scatter = np.stack([getattr(r, name)[..., 0] for r in runs]).var(axis=0, ddof=1)[inside].mean()
        reported = np.mean([getattr(r, f"{name}_var")[..., 0][inside].mean() for r in runs])
        assert reported == pytest.approx(scatter, rel=0.05), name
    assert separate((im[..., None] for im in responses), patterns, GEO).single_var is None  # minmax: none


def test_noise_variance_holds_no_structure():
    # Noise-free images the per-pixel model misfits (the stripes leak): no noise is reported.
    sim = simulate(Medium(0.25, 0.8, 0.3), GEO, width=4, shifts=8, rig=Rig(shot_noise=False, read_noise=0.0, bits=32))
    sep = separate(sim.images(), sim.patterns, GEO, projector_black=sim.rig.projector_black, estimator="fit")
    assert np.nanmax(sep.single_var) <= 1e-10 * np.nanmax(sep.single) ** 2
    from scatterscope.separate import complementary_pairs
    assert complementary_pairs(sim.patterns) == 4
    assert complementary_pairs([Pattern(4.0, float(k)) for k in (0, 1, 2, 3, 4, 6)]) is None
    assert complementary_pairs([Pattern(2.0, 4.0 * k / 3) for k in range(3)]) is None
