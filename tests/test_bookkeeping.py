"""Conservation, positivity, scaling and symmetry of the bounce images."""

import numpy as np
import pytest

from scatterscope import Geometry, Medium, PlanePhase, render_bounces, render_mc


@pytest.mark.parametrize("g", [0.0, 0.5])
def test_one_bounce_keeps_at_most_albedo_times_share(g):
    # Every scattering sends albedo * share of the light on in the plane; walls only take more.
    geo = Geometry((0, 0, 80, 80), ((0.0, 30.0), (0.0, 50.0)), 0.0)
    m = Medium(0.6, 0.9, g)
    sums = render_bounces(m, geo, bounces=6).images(m.sigma_s).sum(axis=(1, 2))
    kept = sums[1:] / sums[:-1]
    bound = m.albedo * PlanePhase(g).share
    if g == 0.0:
        assert bound == pytest.approx(m.albedo / 2)
    assert (kept <= bound * (1 + 1e-6)).all()
    assert kept[-1] > 0.9 * bound  # a dense medium in a large tank loses little to the walls


def test_images_are_never_negative(tank):
    # Light is never negative: an interpolation with a negative weight anywhere in the transport (supersampled
    # entry, angular bins, the sweep's shear) shows up as a negative pixel at some order. How much each order
    # keeps is measured against its bound above and against the Monte Carlo (test_solver_weighting_...).
    for g in (0.0, 0.3, 0.8):
        images = render_bounces(Medium(0.1, 1.0, g), tank, bounces=8).images(0.1)
        assert images.min() >= 0.0, g


def test_bounce_k_scales_as_sigma_s_to_the_k(tank):
    # The MC's paths do not depend on the albedo, only its weights: same seed, exact ratio.
    lo = render_mc(Medium(0.25, 0.4, 0.3), tank, bounces=4, photons=50_000, seed=3)
    hi = render_mc(Medium(0.25, 0.8, 0.3), tank, bounces=4, photons=50_000, seed=3)
    for k in range(4):
        np.testing.assert_allclose(hi.images[k], lo.images[k] * 2.0 ** (k + 1), rtol=1e-10)


def test_solver_weighting_matches_the_monte_carlo_at_two_albedos(tank):
    # the solver renders once at sigma_s = 1 and weights the bounces (Eq. 11); the Monte Carlo weights
    # every collision by the albedo. Bounce sums agree within the solver's 3 % (docs/validation.md) plus
    # four of the Monte Carlo's standard errors, at both albedos.
    b = render_bounces(Medium(0.25, 1.0, 0.3), tank, bounces=4)
    for albedo in (0.4, 0.8):
        mc = render_mc(Medium(0.25, albedo, 0.3), tank, bounces=4, photons=400_000, seed=5)
        ours, theirs = b.images(0.25 * albedo).sum(axis=(1, 2)), mc.images.sum(axis=(1, 2))
        noise = np.sqrt((mc.stderr**2).sum(axis=(1, 2)))
        assert np.all(np.abs(ours - theirs) <= 0.03 * theirs + 4 * noise), (albedo, ours / theirs)
    np.testing.assert_allclose(b.total(0.2), b.images(0.2).sum(axis=0))


def test_mirror_symmetric_setup_gives_mirror_symmetric_images(tank):
    images = render_bounces(Medium(0.2, 0.8, 0.5), tank, bounces=4).images(0.16)
    np.testing.assert_allclose(images, images[:, ::-1, :], rtol=1e-6, atol=1e-12)


def test_mirrored_slant_gives_mirrored_images():
    up = Geometry((0, 0, 60, 60), ((0.0, 10.0), (0.0, 30.0)), 25.0)
    down = Geometry((0, 0, 60, 60), ((0.0, 30.0), (0.0, 50.0)), -25.0)
    m = Medium(0.2, 0.8, 0.5)
    a = render_bounces(m, up, bounces=3).images(0.16)
    b = render_bounces(m, down, bounces=3).images(0.16)
    np.testing.assert_allclose(a, b[:, ::-1, :], rtol=1e-5, atol=1e-12)


def test_lightfields_are_consistent_with_the_images(tank):
    b = render_bounces(Medium(0.25, 0.8, 0.4), tank, bounces=3, lightfields=True)
    d = 2 * np.pi / b.angles.size
    fields = b.lightfields(0.2)
    images = b.images(0.2)
    for k in range(1, 3):
        np.testing.assert_allclose(images[k], 0.2 * b.phase.toward_camera * d * fields[k - 1].sum(axis=0), rtol=1e-5)
    np.testing.assert_allclose(b.total_lightfield(0.2), fields.sum(axis=0), rtol=1e-5)
    # bounce 1 travels mostly along the beam for g = 0.4
    per_angle = fields[0].sum(axis=(1, 2))
    assert np.argmax(per_angle) == 0


def test_solver_refuses_bad_arguments(tank):
    with pytest.raises(ValueError, match="bounces"):
        render_bounces(Medium(0.2, 1.0), tank, bounces=0)
    with pytest.raises(ValueError, match="n_angles"):
        render_bounces(Medium(0.2, 1.0), tank, n_angles=4)
    with pytest.raises(ValueError, match="tally"):
        render_mc(Medium(0.2, 0.5), tank, tally="bogus")
