import numpy as np
import pytest
from scipy.integrate import quad

from scatterscope import PlanePhase, flatland_hg, henyey_greenstein, inplane_share

GS = [-0.7, -0.2, 0.0, 0.3, 0.6, 0.8, 0.95]


@pytest.mark.parametrize("g", GS)
def test_inplane_share_closed_form_matches_quadrature(g):
    numeric = quad(lambda t: henyey_greenstein(np.cos(t), g), -np.pi, np.pi, points=[0.0], limit=200)[0]
    assert inplane_share(g) == pytest.approx(numeric, rel=1e-10)


def test_isotropic_share_is_one_half():
    assert inplane_share(0.0) == pytest.approx(0.5, rel=1e-14)


@pytest.mark.parametrize("g", GS)
def test_hg_is_normalised_over_the_sphere_with_mean_cosine_g(g):
    norm = quad(lambda c: 2 * np.pi * henyey_greenstein(c, g), -1, 1, points=[1.0], limit=200)[0]
    mean = quad(lambda c: 2 * np.pi * c * henyey_greenstein(c, g), -1, 1, points=[1.0], limit=200)[0]
    assert norm == pytest.approx(1.0, rel=1e-8)
    assert mean == pytest.approx(g, abs=1e-8)


@pytest.mark.parametrize("g", GS)
def test_flatland_is_wrapped_cauchy(g):
    t = np.linspace(-np.pi, np.pi, 200001)
    p = flatland_hg(np.cos(t), g)
    assert np.trapezoid(p, t) == pytest.approx(1.0, rel=1e-6)
    assert np.trapezoid(p * np.cos(t), t) == pytest.approx(g, abs=1e-6)
    for n in range(1, 5):
        assert np.trapezoid(p * np.cos(n * t), t) == pytest.approx(g**n, abs=1e-6)


@pytest.mark.parametrize("variant", ["paper", "flatland"])
@pytest.mark.parametrize("g", [0.0, 0.4, 0.8])
def test_discrete_kernels_conserve_the_inplane_share(variant, g):
    ph = PlanePhase(g, variant)
    for n in (16, 64, 90):
        d = 2 * np.pi / n
        assert ph.bin_kernel(n).sum() * d == pytest.approx(ph.share, rel=1e-12)
        assert ph.beam_kernel(n).sum() * d == pytest.approx(ph.share, rel=1e-12)
        assert (ph.bin_kernel(n) > 0).all()
    # the kernels are averages of p: close to p at the bin centres for a smooth p
    if g == 0.0:
        np.testing.assert_allclose(ph.bin_kernel(64), ph.p(0.0), rtol=1e-12)


@pytest.mark.parametrize("variant", ["paper", "flatland"])
def test_sampling_table_reproduces_the_density(variant):
    ph = PlanePhase(0.6, variant)
    theta, cdf = ph.sampling_table
    rng = np.random.default_rng(4)
    samples = np.interp(rng.random(400_000), cdf, theta)
    edges = np.linspace(-np.pi, np.pi, 61)
    counts, _ = np.histogram(samples, edges)
    expect = np.array([quad(lambda t: ph.p(t), a, b)[0] for a, b in zip(edges[:-1], edges[1:])]) / ph.share
    expect *= samples.size
    chi2 = ((counts - expect) ** 2 / expect).sum()
    assert chi2 < 60 + 4 * np.sqrt(2 * 60)  # 59 degrees of freedom, ~4 sigma


def test_camera_factor_is_hg_at_ninety_degrees():
    assert PlanePhase(0.3).toward_camera == pytest.approx(0.91 / (4 * np.pi * 1.09**1.5))
    assert PlanePhase(0.3, "flatland").toward_camera == PlanePhase(0.3).toward_camera


@pytest.mark.parametrize("bad", [1.0, -1.0, 1.5, float("nan")])
def test_bad_g_is_refused(bad):
    with pytest.raises(ValueError, match="g must lie in"):
        PlanePhase(bad)


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="variant"):
        PlanePhase(0.1, "sphere")


@pytest.mark.parametrize("g", [-0.7, 0.0, 0.3, 0.9])
def test_compiled_hg_kernels_match_numpy(g):
    from scatterscope.phase import hg, hg_ratio, hg_score

    mu = np.linspace(-1.0, 1.0, 41)
    assert [hg(m, g) for m in mu] == pytest.approx(henyey_greenstein(mu, g), rel=1e-13)
    assert [hg_ratio(m, g, 0.5) for m in mu] == pytest.approx(henyey_greenstein(mu, g) / henyey_greenstein(mu, 0.5), rel=1e-12)
    h = 1e-6
    numeric = (np.log(henyey_greenstein(mu, g + h)) - np.log(henyey_greenstein(mu, g - h))) / (2 * h)
    assert [hg_score(m, g) for m in mu] == pytest.approx(numeric, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("g", [-0.6, 0.0, 0.8])
def test_hg_sampling_follows_the_hg_cdf(g):
    """The drawn cosines against the HG's CDF (2 pi times its integral from -1): Kolmogorov-Smirnov at 4e5 draws."""
    from scipy import stats

    from scatterscope.phase import sample_hg

    xi = np.random.default_rng(3).random(400_000)
    mu = np.array([sample_hg(g, x) for x in xi])

    def cdf(m):
        if abs(g) < 1e-6:
            return (m + 1.0) / 2.0
        return (1 - g * g) / (2 * g) * (1 / np.sqrt(1 + g * g - 2 * g * m) - 1 / (1 + g))

    assert stats.kstest(mu, cdf).pvalue > 1e-3
    assert mu.mean() == pytest.approx(g, abs=4e-3)  # the mean cosine; its sd is below 1.6e-3 here


def test_one_range_per_parameter_bounds_every_fit():
    """The ranges of ``fit.parameters`` are those the fit keeps and the estimate's intervals are clipped to."""
    from scatterscope.fit import Estimate
    from scatterscope.fit.parameters import G, bounded

    theta = bounded([0.2, 0.5, 1.3, 2.0, -0.1])
    assert list(theta) == [0.2, 0.2, G.upper, 2.0, 0.0]  # sigma_s <= sigma_t, g at its bound, blur >= 0
    e = Estimate(0.2, 0.1, 0.949, 1.0, 0.0, 5, cov=np.diag([1e-6, 1e-6, 1e-2, 1e-6, 1e-6]))
    assert e.interval("g")[1] == G.upper and e.at_bound("g")
    assert e.interval("albedo")[0] > 0.0 and e.bounds("sigma_s") == (0.0, 0.2)
