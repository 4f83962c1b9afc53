"""The deterministic solver against the independent Monte Carlo of the same model."""

import numpy as np
import pytest

from scatterscope import Geometry, Medium, Pattern, render_bounces, render_mc

PHOTONS = 2_000_000  # MC noise 0.6-1.4 % relative L2 on I_1..I_4 here


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("direction", [0.0, 20.0])
@pytest.mark.parametrize("g", [0.0, 0.4, 0.8])
@pytest.mark.parametrize("sigma_t", [0.1, 0.25])
def test_solver_matches_monte_carlo(sigma_t, g, direction):
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), direction)
    m = Medium(sigma_t, 0.8, g)
    solver = render_bounces(m, geo, bounces=4).images(m.sigma_s)
    mc = render_mc(m, geo, bounces=4, photons=PHOTONS, seed=11)
    noise = mc.noise()
    assert (noise < 0.015).all(), noise  # MC noise well under the 3 % tolerance
    errors = [rel_l2(solver[k], mc.images[k]) for k in range(4)]
    # measured 0.5-1.4 %, at the level of the MC noise (model error <= 0.8 % with 3e7 photons)
    assert max(errors) < 0.03, errors


def test_flatland_variant_matches_its_monte_carlo(tank):
    m = Medium(0.2, 0.9, 0.6)
    solver = render_bounces(m, tank, bounces=3, phase="flatland").images(m.sigma_s)
    mc = render_mc(m, tank, bounces=3, photons=PHOTONS, seed=5, phase="flatland")
    for k in range(3):
        assert rel_l2(solver[k], mc.images[k]) < 0.03
    paper = render_bounces(m, tank, bounces=3).images(m.sigma_s)
    np.testing.assert_allclose(paper[0], solver[0])  # same camera factor, same I_1
    assert solver[1].sum() > 1.05 * paper[1].sum()  # share 1 > share(0.6) of the paper


def test_collision_and_track_estimators_agree(tank):
    m = Medium(0.25, 0.8, 0.4)
    track = render_mc(m, tank, bounces=3, photons=1_000_000, seed=2)
    coll = render_mc(m, tank, bounces=3, photons=1_000_000, seed=3, tally="collision")
    for k in range(3):
        sums = track.images[k].sum(), coll.images[k].sum()
        sigma = np.hypot(np.sqrt((track.stderr[k] ** 2).sum()), np.sqrt((coll.stderr[k] ** 2).sum()))
        assert abs(sums[0] - sums[1]) < 5 * sigma
    assert (track.noise() < coll.noise()).all()


def test_monte_carlo_is_reproducible_and_seeded(tank):
    m = Medium(0.25, 0.8, 0.4)
    a = render_mc(m, tank, bounces=2, photons=20_000, seed=7)
    b = render_mc(m, tank, bounces=2, photons=20_000, seed=7)
    c = render_mc(m, tank, bounces=2, photons=20_000, seed=8)
    np.testing.assert_array_equal(a.images, b.images)
    assert not np.array_equal(a.images, c.images)


@pytest.mark.parametrize("pattern", [Pattern(4, 2), Pattern(4, 1, "sine")])
def test_patterned_beam_matches_monte_carlo(tank, pattern):
    m = Medium(0.25, 0.8, 0.4)
    solver = render_bounces(m, tank, bounces=2, pattern=pattern).images(m.sigma_s)
    mc = render_mc(m, tank, bounces=2, photons=PHOTONS, seed=9, pattern=pattern)
    for k in range(2):
        assert rel_l2(solver[k], mc.images[k]) < 0.03
    lit_rows = solver[0][:, 1] > 0.5 * solver[0][:, 1].max()
    if pattern.kind == "stripes":
        np.testing.assert_array_equal(np.flatnonzero(lit_rows)[:5], [12, 13, 14, 15, 20])


@pytest.mark.parametrize("batch_cells", [1 << 20, 160_000])  # all three in one recursion; two, then one
def test_patterns_rendered_together_match_one_by_one(batch_cells, monkeypatch):
    """``render_patterns`` (recursions of several patterns) against ``render_bounces`` per pattern."""
    from scatterscope.transport import render_patterns, solver

    monkeypatch.setattr(solver, "BATCH_CELLS", batch_cells)

    geo = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 15.0)
    patterns = [Pattern(4, 0.0), Pattern(4, 1.5, blur=0.3), None]
    together = render_patterns(Medium(0.2, 1.0, 0.4), geo, patterns=patterns, bounces=5, n_angles=16)
    apart = np.stack([render_bounces(Medium(0.2, 1.0, 0.4), geo, bounces=5, pattern=p, n_angles=16).unit_images for p in patterns])
    np.testing.assert_allclose(together, apart, rtol=1e-5, atol=1e-7 * float(apart.max()))  # float32 light fields


def test_propagation_kernel_matches_the_brute_force_quadrature():
    # a smooth emission (Gaussian, 2.5 px) carried along axis and slanted bins: the sweep is exact on axis
    # rays up to the quadrature's own error (16 points a pixel, steps of 0.02 px: measured 7e-5), and on
    # slanted rays its shear's two-tap interpolation blurs by under a pixel (measured 1.2-1.4 %)
    from scatterscope.transport.propagation import propagate, propagate_reference

    yy, xx = np.mgrid[0:16, 0:20] + 0.5
    blob = np.exp(-((xx - 7) ** 2 + (yy - 8) ** 2) / (2 * 2.5**2))
    for angles, tol in (([0.0, np.pi / 2, np.pi, 1.5 * np.pi], 5e-4), ([0.3, 1.2, 2.0, 4.0], 0.02)):
        src = np.stack([blob] * len(angles))
        fast, slow = propagate(src, np.array(angles), 0.2), propagate_reference(src, np.array(angles), 0.2)
        for f, s in zip(fast, slow):
            assert np.linalg.norm(f - s) / np.linalg.norm(s) < tol
