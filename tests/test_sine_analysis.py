"""Sinusoidal captures, end to end: ``patterns --kind sine``, reading, separating and analysing them.

The separation fits each pixel's response to the cosine its own rays were
lit with (``separate``'s ``"fit"``), so it is linear in the images and has
no noise bias; the phase-free magnitude of the first harmonic (``"minmax"``)
is biased up by noise by a known amount, checked here against its formula.
"""

import json
import math

import numpy as np
import pytest

from scatterscope import Geometry, Pattern
from scatterscope.cli import main
from scatterscope.separate import footprint_response, separate

GEO = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0)


def patterns(n, width=4.0):
    return [Pattern(width, k * 2 * width / n, "sine") for k in range(n)]


@pytest.mark.parametrize("n", [3, 4, 8])
def test_sine_separation_inverts_the_pixel_model_exactly(n):
    # images built from the model the estimator assumes: D r_k + G / 2, r_k the footprint's mean cosine
    rng = np.random.default_rng(n)
    direct, global_ = rng.uniform(0.5, 2.0, (30, 40)), rng.uniform(0.1, 1.0, (30, 40))
    ps = patterns(n)
    images = [(direct * footprint_response(GEO, p) + global_ / 2)[..., None] for p in ps]
    sep = separate(iter(images), ps, GEO, estimator="fit")
    beam = GEO.beam_mask()
    np.testing.assert_allclose(sep.single[..., 0][beam], direct[beam], rtol=1e-5)
    np.testing.assert_allclose(sep.multiple[..., 0][beam], global_[beam], rtol=1e-5)


def test_the_fit_is_unbiased_where_the_harmonic_magnitude_is_not():
    # no direct light, white noise of sigma per image: the magnitude of the harmonic is Rayleigh-distributed,
    # its mean 2 sigma sqrt(pi / N) / a (a the footprint's damping of the cosine); the fit's mean is 0
    n, sigma, trials = 4, 0.01, 400
    rng = np.random.default_rng(0)
    ps = patterns(n)
    stack = 1.0 + sigma * rng.standard_normal((n, trials, 40, 1))
    geo = Geometry((0, 0, 40, trials), ((0.0, 0.0), (0.0, float(trials))), 0.0)
    fit = separate(iter(stack), ps, geo, estimator="fit").single[..., 0]
    magnitude = separate(iter(stack), ps, geo, estimator="minmax").single[..., 0]
    a = float(np.sinc(1.0 / (2 * 4.0)))  # footprint of one pixel along the entry, cosine of period 8 px
    assert abs(float(fit.mean())) < 4 * float(fit.std()) / math.sqrt(fit.size)
    assert float(magnitude.mean()) == pytest.approx(2 * sigma * math.sqrt(math.pi / n) / a, rel=0.02)


@pytest.mark.parametrize("n", [3, 4, 8])  # the fewest phases, milk-sine's 4 and many
def test_analyze_recovers_a_sine_slab_capture(tmp_path, n, capsys):
    cap, out = tmp_path / "cap", tmp_path / "an"
    assert main(["simulate", "--model", "slab", "--height", "4", "--sheet", "1.5,2.5", "--sigma-t", "0.45",
                 "--albedo", "0.85", "--g", "0.5", "--kind", "sine", "--width", "4", "--shifts", str(n),
                 "--size", "40x30", "--no-noise", "--bits", "32", "--blur", "0", "--projector-black", "0",
                 "--photons", "2000000", "--seed", str(n), "--out", str(cap)]) == 0
    assert 'kind = "sine"' in (cap / "capture.toml").read_text()
    capsys.readouterr()
    assert main(["analyze", str(cap), "--no-report", "--out", str(out)]) == 0
    channel = json.loads((out / "result.json").read_text())["channels"][0]
    assert channel["compared"] == {} and not (out / "report.html").exists()  # the plane's fit not asked for; --no-report
    assert "not asked for (analyze --compare)" in capsys.readouterr().out
    # the targets for the project's own noise-free sine captures
    assert channel["sigma_t"] == pytest.approx(0.45, rel=0.005)
    assert channel["albedo"] == pytest.approx(0.85, abs=0.01)
    assert channel["g"] == pytest.approx(0.5, abs=0.02)


def test_patterns_writes_sinusoids_that_separate(tmp_path):
    out = tmp_path / "p"
    assert main(["patterns", "--width", "4", "--shifts", "4", "--kind", "sine", "--size", "64x8", "--out", str(out)]) == 0
    import imageio.v3 as iio

    rows = np.stack([iio.imread(out / f"sine_{k:02d}.png")[0].astype(float) / 255 for k in range(4)])
    u = np.arange(64)
    for k in range(4):  # capture-format.md: image k is 0.5 (1 + cos(2 pi (u - k s) / 2w)), s = 2w / N
        np.testing.assert_allclose(rows[k], 0.5 * (1 + np.cos(2 * np.pi * (u - 2 * k) / 8)), atol=0.5 / 255 + 1e-9)
