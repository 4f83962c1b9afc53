"""Kept slab paths, reweighted: equal to ``render_slab`` at the anchor, unbiased away from it, smooth."""

import math

import numpy as np
import pytest

from scatterscope import Geometry, Medium, Pattern
from scatterscope.transport.paths import trace_paths
from scatterscope.transport.slab import Slab, render_slab

GEO = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0)
SLAB = Slab(8.0, (3.0, 5.0))
PATTERNS = [Pattern(4.0, 0.0, blur=0.3), Pattern(4.0, 2.0), None]


@pytest.mark.parametrize("index, camera", [(1.0, None), (1.33, None), (1.33, (70.0, 20.0, 150.0))],
                         ids=["overhead", "refracting", "tilted-camera"])
def test_reweighting_at_the_anchor_is_render_slab(index, camera):
    # The same streams and draws: the tallies agree to the float32 rounding of the kept contributions.
    slab = Slab(8.0, (3.0, 5.0), index, camera=camera)
    direct = render_slab(Medium(0.25, 1.0, 0.4), GEO, slab=slab, bounces=9, pattern=PATTERNS, photons=40_000, tail=(4, 0.25))
    paths = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=slab, bounces=9, photons=40_000, tail=(4, 0.25))
    images = paths.unit_images(0.25, 0.4, PATTERNS)
    for q, d in enumerate(direct):
        np.testing.assert_allclose(images[q], d.unit_images, rtol=1e-5, atol=1e-7 * d.unit_images.max())
    batches = paths.unit_images(0.25, 0.4, PATTERNS, per_batch=True)
    np.testing.assert_allclose(batches.mean(axis=0), images, rtol=1e-12, atol=0)



def test_a_recycled_trace_is_a_fresh_one_in_the_old_arrays():
    # The walk writes every entry it later reads: paths traced into a spent trace's arrays (first filled
    # elsewhere, with more orders surviving) are bit for bit the fresh ones; a run of another shape gets its own.
    spent = trace_paths(Medium(0.1, 1.0, 0.8), GEO, slab=SLAB, bounces=9, photons=40_000, seed=5, tail=(4, 0.25))
    old = [run.pix for run in spent.runs]
    again = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=9, photons=40_000, tail=(4, 0.25),
                        recycle=spent)
    fresh = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=9, photons=40_000, tail=(4, 0.25))
    assert all(a.pix is b for a, b in zip(again.runs, old))
    np.testing.assert_array_equal(again.unit_images(0.26, 0.45, PATTERNS), fresh.unit_images(0.26, 0.45, PATTERNS))
    other = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=9, photons=20_000, tail=(4, 0.25),
                        recycle=again)
    assert other.runs[0].pix.shape[0] == 20_000 and not np.shares_memory(other.runs[0].pix, old[0])


@pytest.mark.parametrize("options", [{}, {"per_batch": True}, {"halves": True}, {"slopes": True}])
def test_reweighted_images_are_not_overwritten_by_the_next(options):
    # The reweighting accumulates in memory kept between calls; what a call returns is its own.
    paths = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=4, photons=20_000)
    for patterns in ([None], PATTERNS):
        first = paths.unit_images(0.25, 0.4, patterns, **options)
        kept = first.copy()
        paths.unit_images(0.3, 0.5, patterns, **options)
        np.testing.assert_array_equal(first, kept)


@pytest.mark.parametrize("sigma_t, g", [(0.28, 0.4), (0.25, 0.55), (0.23, 0.25)])
def test_reweighting_is_unbiased_away_from_the_anchor(sigma_t, g):
    # Each order's total light, reweighted from (0.25, 0.4), against an independent run at (sigma_t, g):
    # within 4 standard errors of the two combined (batch spreads), orders 2-6.
    paths = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=6, photons=400_000, seed=3)
    moved = paths.unit_images(sigma_t, g, [None], per_batch=True)[:, 0].sum(axis=(2, 3))
    direct = render_slab(Medium(sigma_t, 1.0, g), GEO, slab=SLAB, bounces=6, photons=400_000, seed=11)
    total = direct.unit_images.sum(axis=(1, 2))
    spread = direct.unit_stderr**2
    error = np.sqrt(moved.var(axis=0, ddof=1) / len(moved) + np.array([np.sum(s) for s in spread]))
    z = (moved.mean(axis=0) - total)[1:] / error[1:]
    assert np.all(np.abs(z) < 4.0), z
    assert np.all(np.abs(moved.mean(axis=0) / total - 1.0)[1:] < 0.03)


def test_reweighted_images_are_smooth_in_the_parameters():
    # The paths never move, so difference quotients converge (error linear in the step) as it shrinks,
    # in sigma_t and in g; this is what lets the fit take steps of 1e-3.
    paths = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=4, photons=20_000)
    pixel = paths.unit_images(0.25, 0.4, [None])[0, 1:, 12, 10]
    for axis in range(2):
        quotients = []
        for h in (1e-4, 1e-6):
            step = (0.25 + h * (axis == 0), 0.4 + h * (axis == 1))
            quotients.append((paths.unit_images(*step, [None])[0, 1:, 12, 10] - pixel) / h)
        np.testing.assert_allclose(quotients[0], quotients[1], rtol=5e-3)


def test_full_illumination_reports_the_noise_it_has():
    # the standard errors of the reweighted images (from the batches of one run) against the scatter of
    # the same images over independent seeds: their mean variances agree within the sampling error of
    # 8 seeds (7 degrees of freedom per pixel, averaged over the pixels the light reaches)
    runs = [trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=3, photons=20_000, seed=s).full_illumination(0.26, 0.45)
            for s in range(8)]
    images = np.stack([r.unit_images for r in runs])
    scatter = images.var(axis=0, ddof=1)
    reported = np.mean([r.unit_stderr**2 for r in runs], axis=0)
    for k in (1, 2):  # the orders of the Monte Carlo (I_1 is the closed form, exact)
        lit = images[:, k].mean(axis=0) > 0.05 * images[:, k].mean(axis=0).max()
        assert scatter[k][lit].mean() / reported[k][lit].mean() == pytest.approx(1.0, abs=0.25)
    np.testing.assert_allclose(scatter[0], 0.0, atol=1e-12 * images[:, 0].max() ** 2)
    again = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=3, photons=20_000, seed=0)
    np.testing.assert_allclose(runs[0].unit_images, again.unit_images(0.26, 0.45, [None])[0], rtol=1e-12)


@pytest.mark.parametrize("block", [1, 4])
def test_the_fits_exact_jacobian_matches_differences(block):
    # fit.jacobian.slope_jacobian (the paths' exact slopes through the linear separation) against central
    # differences of the same reweighted model, every column, blur included, per pixel and in blocks.
    from scatterscope.fit import SlabCaptureModel
    from scatterscope.fit.jacobian import slope_jacobian
    from scatterscope.fit.objective import Objective
    patterns = [Pattern(4.0, float(k)) for k in range(8)]
    model = SlabCaptureModel(GEO, patterns, "fit", 6, SLAB, photons=20_000)
    single, multiple = model.separated(0.25, 0.2, 0.3, 0.4)
    theta = np.array([0.26, 0.19, 0.35, 1.1, 0.3])
    objective = Objective(model, single, multiple, 0.3, block=block)
    exact, base = slope_jacobian(objective, theta, True)
    np.testing.assert_allclose(base, objective.theta_residual(theta), rtol=0, atol=1e-6 * np.abs(base).max())
    for i, h in enumerate((1e-4, 1e-4, 1e-4, 1e-4, 1e-3)):
        up, down = theta.copy(), theta.copy()
        up[i] += h
        down[i] -= h
        column = (objective.theta_residual(up) - objective.theta_residual(down)) / (2 * h)
        assert np.linalg.norm(exact[:, i] - column) < 1e-3 * np.linalg.norm(column), i  # measured 4e-13 to 1.4e-4


def test_block_means_skip_masked_pixels_and_keep_partial_blocks():
    from scatterscope.fit.objective import _Blocks
    weight = np.ones((5, 6))
    weight[0, 0] = 0.0
    blocks = _Blocks(weight, 4)
    image = np.arange(30.0).reshape(5, 6)
    means = blocks.mean(image)
    assert blocks.count.tolist() == [15, 8, 4, 2]
    assert means[0] == pytest.approx((image[:4, :4].sum() - image[0, 0]) / 15)
    assert means[3] == pytest.approx(image[4, 4:].mean())
    assert blocks.mean(np.ones((5, 6)), power=2)[1] == pytest.approx(1 / 8)  # variance of a mean of 8


def test_halves_are_the_two_halves_of_the_batches():
    # the fit's two independent halves: each the mean of its own batches, together the images of all photons
    paths = trace_paths(Medium(0.25, 1.0, 0.4), GEO, slab=SLAB, bounces=5, photons=40_000, tail=(3, 0.5))
    halves = paths.unit_images(0.26, 0.45, PATTERNS, slopes=True, halves=True)
    np.testing.assert_allclose(halves.mean(axis=0), paths.unit_images(0.26, 0.45, PATTERNS, slopes=True),
                               rtol=1e-10, atol=1e-14)
    batches = paths.unit_images(0.26, 0.45, PATTERNS, per_batch=True)
    half = paths.batches // 2
    for h, part in enumerate((batches[:half], batches[half:])):
        np.testing.assert_allclose(halves[h, 0], part.mean(axis=0), rtol=1e-10, atol=1e-14)
    assert not np.allclose(halves[0, 0, :, 1:], halves[1, 0, :, 1:])  # orders >= 2 differ: other photons


def test_the_final_fit_is_pulled_toward_its_anchor_less_than_one_anchor_is():
    # 1-px stripes: the separated I1 far along the beam is mostly the multiple orders' Monte Carlo noise,
    # and a least-squares fit on paths reweighted from one anchor follows the anchor (the noise grows away
    # from it). Started at g = -0.2 and +0.2 (truth 0), Gauss-Newton from one anchor ends 0.21-0.27 apart
    # (seeds 1-6 of the model); the fit anchored anew at every step ends closer, 0.04-0.19 apart (0.15 of the one
    # anchor's for this seed). It is not free of the pull: in this regime, 2e5 photons, its ends lie 1.1-7.0 of
    # the model's standard deviations apart (docs/validation.md; this test held them to 2.5, which seeds 1 and 6
    # alone of the six met), so the test holds it to less than 0.8 of the one anchor's gap.
    from scatterscope.fit import SlabCaptureModel, corrected, objective
    patterns = [Pattern(1.0, 0.0, blur=0.3), Pattern(1.0, 1.0, blur=0.3)]
    sigma_t, sigma_s = 0.3, 0.27
    data = SlabCaptureModel(GEO, patterns, "fit", 14, SLAB, photons=1_600_000, seed=7)
    single, multiple = data.separated(sigma_t, sigma_s, 0.0, 0.3)

    def fit(start, method):
        model = SlabCaptureModel(GEO, patterns, "fit", 14, SLAB, photons=200_000, seed=1)
        target = objective.Objective(model, single, multiple, 0.3, block=4)
        model.anchor(sigma_t, start)
        c = target.weigh_by_model(sigma_t, sigma_s, start, 0.3)
        return method(target, np.array([sigma_t, sigma_s, start, c, 0.3]), False)[0][2]

    low, high = (fit(start, corrected._anchored_gauss_newton) for start in (-0.2, 0.2))
    plain = [fit(start, lambda o, t, free: corrected._gauss_newton(o, t, free, steps=3)) for start in (-0.2, 0.2)]
    assert plain[1] - plain[0] > 0.15, plain  # measured 0.25
    assert abs(high - low) < 0.8 * (plain[1] - plain[0]), (low, high, plain)  # measured 0.037 against 0.250


def test_the_final_fit_returns_the_residual_at_its_estimate():
    # one anchor, so the step from it is the whole way from g = 0.2 to near the truth (0): the residual returned
    # (for the intervals) must be the model's at the estimate, not at the anchor, whose misfit is larger
    from scatterscope.fit import SlabCaptureModel, corrected, objective
    patterns = [Pattern(2.0, 0.0, blur=0.3), Pattern(2.0, 2.0, blur=0.3)]
    data = SlabCaptureModel(GEO, patterns, "fit", 10, SLAB, photons=400_000, seed=7)
    single, multiple = data.separated(0.3, 0.27, 0.0, 0.3)
    model = SlabCaptureModel(GEO, patterns, "fit", 10, SLAB, photons=200_000, seed=1)
    target = objective.Objective(model, single, multiple, 0.3, block=4)
    model.anchor(0.3, 0.2)
    start = np.array([0.3, 0.27, 0.2, target.weigh_by_model(0.3, 0.27, 0.2, 0.3), 0.3])
    theta, _, res, _, _, _ = corrected._anchored_gauss_newton(target, start, False, steps=1)
    at_anchor, at_estimate = target.theta_residual(start), target.theta_residual(theta)
    assert theta[2] < 0.15 and at_anchor @ at_anchor > 3 * (at_estimate @ at_estimate)  # measured 0.12; 6.5 times
    # the linear step's residual is off the model's by its quadratic part only: measured 0.18 of the anchor's
    assert np.linalg.norm(res - at_estimate) < 0.3 * np.linalg.norm(at_anchor - at_estimate)


def test_the_noise_share_is_what_the_halves_noise_adds_to_the_normal_matrix():
    # halves J +- E: their mean is J, its normal matrix J^T J; their cross product J^T J - E^T E. With J's columns
    # orthonormal and E of norm 0.3 along the first, the noise's share is 0.3^2 there and none elsewhere; a
    # column of zeros (a slope that vanishes, the blur at 0) is left out; scaling a column changes nothing.
    from scatterscope.fit.uncertainty import noise_share
    rng = np.random.default_rng(5)
    q = np.linalg.qr(rng.normal(size=(300, 3)))[0]
    noise = 0.3 * np.outer(q[:, 0], [1.0, 0.0, 0.0])
    assert noise_share(q + noise, q - noise) == pytest.approx(0.09, abs=1e-12)
    zero = np.zeros((300, 1))
    scaled = np.hstack([q, zero]) * [1.0, 1e6, 1e-3, 1.0]
    assert noise_share(scaled + np.hstack([noise, zero]), scaled - np.hstack([noise, zero])) == pytest.approx(0.09)
    assert noise_share(q, q) == pytest.approx(0.0, abs=1e-12)
    assert noise_share(q[:, [0, 0]], q[:, [0, 0]]) == 1.0  # two columns the same: J^T J singular, no share to tell
    other = 0.2 * np.outer(rng.normal(size=300), rng.normal(size=3))  # any noise: the share is E^T E's, whitened
    share = noise_share(q + other, q - other)
    assert share == pytest.approx(np.linalg.eigvalsh(other.T @ other).max(), rel=1e-9)



def test_the_intervals_bread_is_the_curvature_without_the_models_noise():
    # halves J0 + E_A and J0 + E_B, their noises independent, of 0.8 the norm of J0's first column and along it
    # (as a slab fit where sigma_t, sigma_s and g trade): J^T J of their mean holds half of that noise's square, so
    # (J^T J)^-1 understates the variance there (measured 0.76 of J0's); the inverse of the cross product is J0's
    # own, to the noises' cross terms (under 2 % for 20000 rows). Noise-free halves give (J^T J)^-1; a column of
    # zeros keeps zeros; where the cross product is negative (the noise larger than the curvature) it is taken
    # as CURVATURE_FLOOR of J^T J.
    from scatterscope.fit.uncertainty import CURVATURE_FLOOR, inverse_curvature, inverse_normal
    rng = np.random.default_rng(11)
    n = 20_000
    j0 = np.linalg.qr(rng.normal(size=(n, 3)))[0] * [2.0, 1.0, 0.5]
    ea, eb = (np.outer(rng.normal(size=n) * 0.8 * 2.0 / math.sqrt(n), [1.0, 0.0, 0.0]) for _ in range(2))
    mean = j0 + (ea + eb) / 2
    truth = np.linalg.inv(j0.T @ j0)
    assert inverse_normal(mean)[0, 0] < 0.8 * truth[0, 0]
    np.testing.assert_allclose(np.diag(inverse_curvature(mean, (j0 + ea, j0 + eb))), np.diag(truth), rtol=0.02)
    np.testing.assert_allclose(inverse_curvature(j0, (j0, j0)), inverse_normal(j0), rtol=1e-9, atol=1e-12)
    flat = j0 * [0.0, 1.0, 1.0]
    held = inverse_curvature(flat, (flat, flat))
    assert not np.any(held[0]) and not np.any(held[:, 0])
    np.testing.assert_allclose(held[1:, 1:], inverse_normal(flat)[1:, 1:], rtol=1e-9, atol=1e-12)
    wide = inverse_curvature(j0, (j0 + 5 * ea, j0 - 5 * ea))  # cross product 4 - 25 |e|^2 < 0 along the first
    assert wide[0, 0] == pytest.approx(inverse_normal(j0)[0, 0] / CURVATURE_FLOOR, rel=1e-9)
    assert wide[1, 1] == pytest.approx(inverse_normal(j0)[1, 1], rel=1e-9)


def test_crossed_halves_residuals_leave_the_models_noise_out_of_the_sandwich():
    # residuals r_A = e - n_A and r_B = e - n_B: the data's noise e (variance 1) shared, each half's model noise n
    # (variance 2) its own, so their mean r holds e and half of n's variance (2 in all). Through r the intervals
    # claim var 2 (J^T J)^-1; through r_A crossed with r_B var 1, the data's alone, as the jackknife of the model's
    # noise adds that noise once. The independent-residual part to 4 % (10000 cells); the spatial one (a
    # 100 x 100 grid, Newey-West lag 4, floored at the former) is noisier, measured 0.48-0.58 of r's over five
    # draws, so their mean is held to [0.45, 0.6] (1 if the crossing left the noise in).
    from scatterscope.fit.uncertainty import iid_covariance, inverse_normal, residual_covariance
    ratios = []
    for seed in range(2, 7):
        rng = np.random.default_rng(seed)
        jac, e = rng.normal(size=(10_000, 2)), rng.normal(size=10_000)
        ra, rb = (e - math.sqrt(2.0) * rng.normal(size=10_000) for _ in range(2))
        base = np.diag(inverse_normal(jac))
        if seed == 2:
            np.testing.assert_allclose(np.diag(iid_covariance(jac, (ra + rb) / 2, 2)) / base, 2.0, rtol=0.04)
            np.testing.assert_allclose(np.diag(iid_covariance(jac, ra, 2, other=rb)) / base, 1.0, rtol=0.04)
            assert not np.any(iid_covariance(jac, ra, 2, other=-ra))  # anticorrelated halves: none left, not less
        plain = residual_covariance(jac, (ra + rb) / 2, [(100, 100)])
        crossed = residual_covariance(jac, ra, [(100, 100)], other=rb)
        ratios += list(np.diag(crossed) / np.diag(plain))
    assert 0.45 < np.mean(ratios) < 0.6


def test_a_step_past_the_blurs_bound_is_the_bounded_least_squares_step():
    # Noise-free halves (both the same): the step must be the least-squares step within the box, SciPy's lsq_linear;
    # clipped after the fact instead (the blur to 0, the others as if it had gone below), it is not.
    from scipy.optimize import lsq_linear

    from scatterscope.fit.corrected import _halves_step
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(200, 5)) + np.outer(rng.normal(size=200), [0.0, 0.8, 0.0, 0.5, 0.9])  # columns correlated
    theta = np.array([0.3, 0.2, 0.4, 1.0, 0.05])
    res = jac @ np.array([0.01, 0.02, -0.03, 0.05, 0.2]) + 0.01 * rng.normal(size=200)  # wants the blur at -0.15
    step, noise = _halves_step(jac, res, jac, res, theta)
    bounded = lsq_linear(jac, -res, bounds=([-np.inf] * 4 + [-theta[4]], [np.inf] * 5), tol=1e-12).x
    np.testing.assert_allclose(step, bounded, atol=1e-9)
    assert step[4] == pytest.approx(-0.05) and np.all(noise == 0.0)
    free = np.linalg.lstsq(jac, -res, rcond=None)[0]
    assert free[4] < -0.05 and np.abs(free[:4] - bounded[:4]).max() > 0.01  # the clipped step's others are off


def test_a_search_round_to_be_anchored_anew_stops_where_it_settles():
    # A curved valley (albedo = g^2) that trf walks down in many steps: with ``away`` holding, a round ends at the
    # first iteration that moved each parameter by at most 0.01 (``away`` asked then only), near the minimum but
    # with fewer evaluations; where ``away`` never holds, or without it, it goes on to the minimum.
    from types import SimpleNamespace

    from scatterscope.fit.corrected import _trust_region_search

    class Valley:
        forward = SimpleNamespace(patterns=[Pattern(4.0, 0.0)], estimator="fit")
        evaluations = 0

        def at(self, sigma_t, sigma_s, g, blur):
            self.evaluations += 1
            return 1.0, np.array([sigma_t - 0.6, 10.0 * (sigma_s / sigma_t - g * g), 0.5 - g])

    def search(away=None):
        objective = Valley()
        return _trust_region_search(objective, np.array([np.log(0.2), 0.9, -0.5, 0.0]), False, away), objective

    asked, never = [], []
    (full, whole), (held, kept) = search(), search(lambda v: never.append(v) and False)
    (settled, short) = search(lambda v: asked.append(v.copy()) or True)
    minimum = np.array([np.log(0.6), 0.25, 0.5])
    np.testing.assert_allclose(full[:3], minimum, atol=1e-4)
    np.testing.assert_array_equal(held, full)
    assert len(never) >= 1 and kept.evaluations == whole.evaluations
    assert len(asked) == 1 and np.array_equal(settled, asked[0])
    assert np.abs(settled[:3] - minimum).max() <= 0.01 and short.evaluations < whole.evaluations  # measured 70, 78


def test_the_naive_fits_halves_reweight_the_last_trace_within_its_reach():
    # unit_halves traces where it is asked unless the model's paths lie within 0.01 of the point (the naive fit's
    # last Brent steps): there it reweights them to the asked g, not the anchor's. Per-order sums of the halves then
    # match a fresh trace with the same seed to the common random numbers' 0.14-0.19 % (measured over 4 seeds), where
    # another seed differs by 3.5-6.7 %.
    from scatterscope.fit import SlabCaptureModel

    def model(seed=0):
        return SlabCaptureModel(GEO, [Pattern(4.0, 0.0), Pattern(4.0, 4.0)], "fit", 8, SLAB, photons=40_000, seed=seed)

    def totals(halves):
        return halves[:, 1:].sum(axis=(0, 2, 3))

    m = model()
    m.unit_halves(0.25, 0.4)
    near = m.unit_halves(0.25, 0.405)
    assert m.renders == 1 and (m.paths.sigma_t, m.paths.g) == (0.25, 0.4)
    np.testing.assert_array_equal(near, GEO.embed(m.paths.unit_images(0.25, 0.405, [None], halves=True)[:, 0]))
    fresh, other = model().unit_halves(0.25, 0.405), model(seed=10).unit_halves(0.25, 0.405)
    assert np.abs(totals(near) / totals(fresh) - 1).max() < 0.005
    assert np.abs(totals(other) / totals(fresh) - 1).max() > 0.02
    m.unit_halves(0.25, 0.42)
    assert m.renders == 2 and m.paths.g == 0.42


def test_a_blur_fitted_to_its_bound_is_held_for_the_intervals():
    # A blur column a hair above zero and correlated with sigma_s (the paths anchored at 0.0026 px): held, the
    # intervals are those of the four other parameters alone and the blur's variance is 0, as where it was anchored
    # at 0; left free, its tiny column's variance leaks into sigma_s (here 97 times its variance).
    from scatterscope.fit.corrected import held_at_bound
    from scatterscope.fit.uncertainty import residual_covariance

    rng = np.random.default_rng(5)
    jac = rng.normal(size=(300, 5))
    jac[:, 4] = 0.01 * jac[:, 1] + 1e-3 * rng.normal(size=300)
    res = rng.normal(size=300)
    shapes = [(15, 20)]
    held = residual_covariance(held_at_bound(jac, np.array([0.3, 0.2, 0.4, 1.0, 0.0])), res, shapes)
    dof = (300 - 4) / (300 - 5)  # the held column still counts as a parameter, as where its slope is exactly 0
    np.testing.assert_allclose(held[:4, :4], dof * residual_covariance(jac[:, :4], res, shapes), rtol=1e-9)
    assert held[4, 4] == 0.0
    free = residual_covariance(jac, res, shapes)
    assert free[1, 1] > 5 * held[1, 1]
    np.testing.assert_array_equal(held_at_bound(jac, np.array([0.3, 0.2, 0.4, 1.0, 0.05])), jac)
