"""The finite-height slab: closed-form single scattering, and the Mitsuba renders of real tanks."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import tifffile

from scatterscope import Geometry, Medium
from scatterscope.phase import henyey_greenstein
from scatterscope.transport.slab import Slab, render_slab, slab_orders, slab_second, slab_single

GEO = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)


def quadrature_single(medium, geo, slab, n=24):
    """I_1 by brute force: n x n points per pixel, Gauss-Legendre over the sheet, the ray's distance by geometry."""
    u, d = geo.entry_coordinates()
    off = (np.arange(n) + 0.5) / n - 0.5
    du_dx, du_dy = geo.entry_gradient()
    (_, _), (tx, ty) = geo.local_entry()
    wx, wy = geo.direction
    det = tx * wy - ty * wx
    z, wz = np.polynomial.legendre.leggauss(16)
    z0, z1 = slab.band
    height = 0.5 * (z1 - z0) * z + 0.5 * (z1 + z0)
    depth = 0.5 * (z1 - z0) * np.sum(wz * np.exp(-medium.sigma_t * (slab.height - height)))
    total = np.zeros(u.shape)
    for a in off:
        for b in off:
            uu = u + du_dx * a + du_dy * b
            dd = d + (tx * b - ty * a) / det
            lit = (uu >= 0) & (uu <= geo.entry_length) & (dd >= 0)
            total += np.where(lit, np.exp(-medium.sigma_t * np.maximum(dd, 0)), 0.0)
    return medium.sigma_s * float(henyey_greenstein(0.0, medium.g)) * total / n**2 * depth


@pytest.mark.parametrize("direction", [0.0, 20.0])
def test_single_scattering_matches_its_closed_form(direction):
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), direction)
    medium, slab = Medium(0.25, 0.8, 0.3), Slab(8.0, (3.0, 5.0))
    exact = slab_single(medium, geo, slab=slab)
    brute = quadrature_single(medium, geo, slab)
    u, _ = geo.entry_coordinates()
    inside = geo.beam_mask() & (u > 1.5) & (u < geo.entry_length - 1.5)  # pixels the beam's edges do not cut
    np.testing.assert_allclose(exact[inside], brute[inside], rtol=1e-3)


@pytest.mark.parametrize("index, tilt", [(1.0, 0.0), (1.0, 30.0), (1.33, 0.0), (1.33, 30.0)])
def test_a_cameras_first_order_matches_the_closed_form(index, tilt):
    # A pinhole 200 px from the sheet's middle, over the tank's centre or tilted 30 deg toward the beam's travel:
    # the Monte Carlo's next events toward it (each tallied where it is seen, weighted to the radiance of the line
    # of sight) against the closed form's quadrature along each pixel's line. The camera changes the sum by 6-78 %
    # (the beam's angle to the lines, their length, the surface's transmittance); measured within 0.3 % of it (at
    # 30 deg and n = 1 the closed form lies 0.27-0.30 % under the Monte Carlo over three other draws, its noise
    # 0.07 %: the quadrature's, not the noise; 0.1 % at 0 deg), and
    # column by column (the parallax of the sheet's heights, +-0.6 px at 30 deg) within 2 %, the noise's size, the
    # wall's column too (lines that cross the wall below the reference plane). Made wrong on purpose: without the
    # Jacobian the refracting case sat 1.5 % low, the values bilinear instead of their logarithm 0.55 % low at
    # 30 deg; a line's point beyond the frame's last pixel centre read as dark (SciPy's "constant" mode, not
    # "grid-constant") took 40 % off the wall's column.
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 0.0)
    a = np.radians(tilt)
    slab = Slab(8.0, (3.0, 5.0), index, camera=(40.0 + 200.0 * np.sin(a), 30.0, 4.0 + 200.0 * np.cos(a)))
    b = render_slab(Medium(0.25, 1.0, 0.3), geo, slab=slab, bounces=1, photons=2_000_000, seed=3, exact_first=False)
    exact = slab_single(Medium(0.25, 1.0, 0.3), geo, slab=slab) / 0.25
    overhead = slab_single(Medium(0.25, 1.0, 0.3), geo, slab=replace(slab, camera=None)) / 0.25
    band = geo.beam_mask() & (np.arange(80)[None, :] < 20)
    noise = np.sqrt((b.unit_stderr[0][band] ** 2).sum()) / exact[band].sum()
    assert abs(exact[band].sum() / overhead[band].sum() - 1.0) > 0.05
    assert b.unit_images[0][band].sum() / exact[band].sum() == pytest.approx(1.0, abs=max(4e-3, 4 * noise))
    columns = [np.where(band, image, 0.0).sum(axis=0)[:20] for image in (b.unit_images[0], exact)]
    np.testing.assert_allclose(columns[0], columns[1], rtol=0.03)


def test_a_camera_far_overhead_is_the_overhead_model():
    geo = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 10.0)
    far, overhead = Slab(8.0, (3.0, 5.0), 1.33, camera=(20.0, 15.0, 1e7)), Slab(8.0, (3.0, 5.0), 1.33)
    one, two = (render_slab(Medium(0.25, 1.0, 0.3), geo, slab=s, bounces=4, photons=20_000) for s in (far, overhead))
    # the same draws; a parallax of 1e-6 px lights the pixels beside the beam by a millionth of it, and moves the
    # rare collision within that of a pixel's edge into the next
    np.testing.assert_allclose(one.unit_images.sum(axis=(1, 2)), two.unit_images.sum(axis=(1, 2)), rtol=1e-5)
    assert np.mean(~np.isclose(one.unit_images, two.unit_images, rtol=1e-4, atol=1e-6 * two.unit_images.max())) < 1e-3


@pytest.mark.parametrize("direction", [0.0, 20.0])
def test_monte_carlo_first_order_matches_the_closed_form(direction):
    # The next-event estimate's normalisation: the MC's own I_1 against the closed form (itself checked against
    # quadrature above), summed over the lit pixels near the entry, with straight and slanted rays. Measured
    # 1.00012 at 4e6 photons straight; the noise of the sum is about 3e-4.
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), direction)
    slab = Slab(8.0, (3.0, 5.0))
    b = render_slab(Medium(0.25, 1.0, 0.3), geo, slab=slab, bounces=1, photons=2_000_000, seed=3, exact_first=False)
    exact = slab_single(Medium(0.25, 1.0, 0.3), geo, slab=slab) / 0.25
    band = geo.beam_mask() & (np.arange(80)[None, :] < 16)
    assert band.sum() > 400
    noise = np.sqrt((b.unit_stderr[0][band] ** 2).sum()) / exact[band].sum()
    assert b.unit_images[0][band].sum() / exact[band].sum() == pytest.approx(1.0, abs=max(1e-3, 4 * noise))


def test_mirrored_slant_gives_mirrored_orders():
    # rays at +25 deg from the lower half of the wall and at -25 deg from the upper half light mirrored tanks:
    # every order's image mirrors, within the two runs' noise (other seeds)
    up = Geometry((0, 0, 40, 40), ((0.0, 4.0), (0.0, 20.0)), 25.0)
    down = Geometry((0, 0, 40, 40), ((0.0, 20.0), (0.0, 36.0)), -25.0)
    slab = Slab(8.0, (3.0, 5.0))
    a = render_slab(Medium(0.25, 1.0, 0.5), up, slab=slab, bounces=3, photons=400_000, seed=1)
    b = render_slab(Medium(0.25, 1.0, 0.5), down, slab=slab, bounces=3, photons=400_000, seed=2)
    np.testing.assert_allclose(a.unit_images[0], b.unit_images[0][::-1], rtol=1e-6, atol=1e-9)  # closed form
    for k in (1, 2):
        mirrored = b.unit_images[k][::-1]
        noise = np.hypot(a.unit_stderr[k], b.unit_stderr[k][::-1])
        lit = a.unit_images[k] > 0.05 * a.unit_images[k].max()
        z = (a.unit_images[k] - mirrored)[lit] / noise[lit]
        # measured: z of mean 0.00 / 0.04 and deviation 0.96 / 0.94; unmirrored, deviations of 20
        assert abs(z.mean()) < 4 * z.std() / np.sqrt(z.size) and 0.8 < z.std() < 1.2 and np.mean(np.abs(z) < 4) > 0.99, k


def test_light_fields_agree_with_the_next_event_images():
    # Two estimators of the same light: for isotropic scattering I_(k+1) = sigma_s / (4 pi) times the
    # fluence of order k weighted by exp(-sigma_t (H - z)) and integrated over z. In a slab thin
    # against 1/sigma_t (sigma_t H = 0.02), lit over its whole depth, that weight averages
    # (1 - exp(-sigma_t H)) / (sigma_t H) to first order, so the collision estimate of the azimuthal
    # fluence, summed over azimuth, gives the next-event image.
    sigma_t, height = 0.01, 2.0
    b = render_slab(Medium(sigma_t, 1.0, 0.0), GEO, slab=Slab(height), bounces=4, photons=400_000, seed=5, lightfields=3)
    assert b.unit_lightfields.shape == (3, 32, GEO.ny, GEO.nx)
    escape = -math.expm1(-sigma_t * height) / (sigma_t * height)
    for k in range(1, 4):
        fluence = b.unit_lightfields[k - 1].sum(axis=0) * (2 * math.pi / 32)
        assert b.unit_images[k].sum() == pytest.approx(escape * fluence.sum() / (4 * math.pi), rel=2e-3)


def test_first_order_light_travels_forward():
    b = render_slab(Medium(0.25, 1.0, 0.6), GEO, slab=Slab(8.0, (3.0, 5.0)), bounces=6, photons=200_000, lightfields=4)
    lobes = b.unit_lightfields.sum(axis=(2, 3))
    assert b.angles[int(np.argmax(lobes[0]))] == pytest.approx(0.0)  # the beam travels along +x
    peaked = lobes.max(axis=1) / lobes.mean(axis=1)
    assert np.all(np.diff(peaked) < 0) and peaked[0] > 2  # each order more isotropic than the last


def test_a_thinner_tail_changes_only_the_noise():
    # Orders beyond k0 traced with an eighth of the photons: the same light within the noise.
    slab = Slab(8.0, (3.0, 5.0))
    plain = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=slab, bounces=9, photons=400_000, seed=2)
    thin = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=slab, bounces=9, photons=400_000, seed=3, tail=(4, 0.125))
    total = lambda b: b.unit_images.sum(axis=(1, 2))  # noqa: E731
    noise = lambda b: np.sqrt((b.unit_stderr**2).sum(axis=(1, 2)))  # noqa: E731
    z = (total(thin) - total(plain)) / np.hypot(noise(thin), noise(plain)).clip(1e-300)
    assert np.all(np.abs(z[1:]) < 4), z
    assert np.all(noise(thin)[4:] > 1.5 * noise(plain)[4:])  # the tail is noisier, as it should be


def test_the_orders_of_a_large_region_come_from_a_coarser_one_of_the_same_tank():
    # 160 x 120 px of 0.25 mm: counted on 80 x 60 px of 0.5 mm, the same tank, medium and sheet in mm
    geo = Geometry((0, 0, 160, 120), ((0.0, 20.0), (0.0, 100.0)), 20.0)
    medium, slab = Medium(0.125, 0.9, 0.5), Slab(16.0, (6.0, 10.0))
    coarse = slab_orders(medium, geo, slab=slab, most=80)
    fine = slab_orders(medium, geo, slab=slab, most=80, pixels=10**9)
    # the count rests on one order's share crossing 1e-4 in a run of 10000 photons past order 6: one order either way is its noise
    assert 10 < fine < 80 and abs(coarse - fine) <= 1, (coarse, fine)


def test_fresnel_reflectance():
    from scatterscope.transport.kernels import fresnel as _fresnel
    assert _fresnel(1.0, 1.5) == pytest.approx(0.04)  # ((n - 1) / (n + 1))^2 at normal incidence
    assert _fresnel(0.3, 1.0) == pytest.approx(0.0, abs=1e-15)
    critical = math.sqrt(1 - 1 / 1.33**2)  # cosine of the critical angle
    assert _fresnel(critical - 1e-6, 1.33) == 1.0 and _fresnel(critical + 1e-3, 1.33) < 1.0
    # Brewster's angle: the p-polarised part vanishes, R = rs^2 / 2
    mu = math.cos(math.atan(1 / 1.5))
    cos_t = math.sqrt(1 - (1.5 * math.sqrt(1 - mu * mu)) ** 2)
    assert _fresnel(mu, 1.5) == pytest.approx(0.5 * ((1.5 * mu - cos_t) / (1.5 * mu + cos_t)) ** 2)


def test_refractive_surface():
    slab, water = Slab(8.0, (3.0, 5.0)), Slab(8.0, (3.0, 5.0), 1.33)
    default = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=slab, bounces=3, photons=50_000, seed=4)
    matched = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=Slab(8.0, (3.0, 5.0), 1.0), bounces=3, photons=50_000, seed=4)
    np.testing.assert_array_equal(default.unit_images, matched.unit_images)  # index 1 is the default, exactly
    # The beam never meets the surface, so the Monte Carlo's I_1 is the closed form times T(0) / n^2.
    wet = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=water, bounces=4, photons=400_000, seed=4, exact_first=False)
    exact = slab_single(Medium(0.25, 1.0, 0.3), GEO, slab=water) / 0.25
    assert water.camera_transmittance == pytest.approx((1 - (0.33 / 2.33) ** 2) / 1.33**2)
    assert wet.unit_images[0].sum() / exact.sum() == pytest.approx(1.0, abs=3e-3)
    # What the surface reflects back (all of it past the critical angle) scatters again: each higher
    # order keeps more light, relative to I_1, than the index-matched tank's.
    dry = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=slab, bounces=4, photons=400_000, seed=4)
    gain = (wet.unit_images.sum(axis=(1, 2)) / wet.unit_images[0].sum()) / (dry.unit_images.sum(axis=(1, 2)) / dry.unit_images[0].sum())
    assert np.all(np.diff(gain) > 0.01) and gain[1] > 1.01


def test_weighted_first_order_matches_the_closed_form_at_that_albedo():
    # images(sigma_s) of the Monte Carlo's own I_1 (no closed form inside) against slab_single of the medium
    # of albedo 0.1 / 0.25: the weighting and the closed form's albedo agree, within the render's noise.
    # Orders >= 2 at a given albedo are checked against Mitsuba 3 (test_slab_reproduces_the_mitsuba_bounces).
    slab = Slab(8.0, (3.0, 5.0))
    b = render_slab(Medium(0.25, 1.0, 0.3), GEO, slab=slab, bounces=2, photons=400_000, seed=5, exact_first=False)
    exact = slab_single(Medium(0.25, 0.4, 0.3), GEO, slab=slab)
    band = (slice(10, 50), slice(0, 16))
    noise = 0.1 * np.sqrt((b.unit_stderr[0][band] ** 2).sum()) / exact[band].sum()
    assert b.images(0.1)[0][band].sum() / exact[band].sum() == pytest.approx(1.0, abs=4 * noise)


def mitsuba_noise(image, rows, cols):
    """Relative L2 noise of a render where it is smooth along y (rows 16-43 of the lit band, direction 0):
    the residual of a quadratic in y, per column. It gives 0 on the noise-free single_analytic.tiff."""
    block = image[rows, cols].astype(float)
    basis = np.vander(np.arange(block.shape[0]), 3)
    res = block - basis @ np.linalg.lstsq(basis, block, rcond=None)[0]
    return math.sqrt((res**2).sum() * block.shape[0] / (block.shape[0] - 3)) / np.linalg.norm(block)


@pytest.mark.parametrize("case", ["milk-a", "milk-b"])
def test_slab_reproduces_the_mitsuba_bounces(mitsuba, case):
    truth_json = json.loads((mitsuba / case / "truth" / "truth.json").read_text())
    px = truth_json["pixel_size_mm"]
    slab = Slab(truth_json["H_mm"] / px, tuple(v / px for v in truth_json["light"]["sheet_z_mm"]))
    st, albedo, g = truth_json["sigma_t_per_px"], truth_json["albedo"], truth_json["g"]
    b = render_slab(Medium(st, 1.0, g), GEO, slab=slab, bounces=5, photons=2_000_000, seed=7)
    ours, noise = b.images(albedo * st), b.stderr(albedo * st)
    truth = [tifffile.imread(mitsuba / case / "truth" / f"bounce_{k}.tiff") for k in range(1, 6)]
    window = (slice(8, 52), slice(0, 16))  # the densely sampled window
    smooth = (slice(16, 44), slice(0, 16))  # its rows away from the beam's edges
    # Absolute: irradiance 1 in both; the one scale on I_1 comes out 1.0019 (milk-a), 1.0017 (milk-b).
    c = truth[0][window].sum() / ours[0][window].sum()
    assert c == pytest.approx(1.0, abs=0.01)
    for k in range(4):
        # Model error = what is left of the relative L2 difference after our MC noise and Mitsuba's.
        # Measured (rows 16-43): milk-a 0.004-0.011, milk-b 0.008-0.024 for I_2..I_4.
        diff = np.linalg.norm(c * ours[k][smooth] - truth[k][smooth]) / np.linalg.norm(truth[k][smooth])
        ours_noise = np.linalg.norm(c * noise[k][smooth]) / np.linalg.norm(truth[k][smooth])
        theirs = mitsuba_noise(truth[k], *smooth)
        model = math.sqrt(max(diff**2 - ours_noise**2 - theirs**2, 0.0))
        assert model < 0.05, (k + 1, diff, ours_noise, theirs)
    # Summed bounce ratios: measured within 1.5 % (milk-a 0.1-0.5 %, milk-b 0.1-1.0 %).
    for k in range(4):
        ratio = ours[k + 1].sum() / ours[k].sum()
        assert ratio == pytest.approx(truth[k + 1].sum() / truth[k].sum(), rel=0.03)


@pytest.mark.parametrize("case", ["milk-a", "milk-b"])
def test_the_deterministic_second_order_reproduces_mitsubas(mitsuba, case):
    # slab_second shares no code with the Monte Carlo but the beam's fluence and HG: Mitsuba's I_2 against it,
    # the same window as above. Measured: the sums' ratio 1.0002 (milk-a) and 0.9989 (milk-b), the relative L2
    # difference 0.0298 and 0.0551 where Mitsuba's own noise is 0.0296 and 0.0548 (a model error of 0.004-0.006).
    truth_json = json.loads((mitsuba / case / "truth" / "truth.json").read_text())
    px = truth_json["pixel_size_mm"]
    slab = Slab(truth_json["H_mm"] / px, tuple(v / px for v in truth_json["light"]["sheet_z_mm"]))
    medium = Medium(truth_json["sigma_t_per_px"], truth_json["albedo"], truth_json["g"])
    truth = tifffile.imread(mitsuba / case / "truth" / "bounce_2.tiff")
    ours = slab_second(medium, GEO, slab=slab)
    window, smooth = (slice(8, 52), slice(0, 16)), (slice(16, 44), slice(0, 16))
    assert truth[window].sum() / ours[window].sum() == pytest.approx(1.0, abs=0.01)
    diff = np.linalg.norm(ours[smooth] - truth[smooth]) / np.linalg.norm(truth[smooth])
    assert math.sqrt(max(diff**2 - mitsuba_noise(truth, *smooth) ** 2, 0.0)) < 0.02


def _block_sums(image, side=4):
    rows, cols = image.shape[-2] // side, image.shape[-1] // side
    return image[..., :rows * side, :cols * side].reshape(*image.shape[:-2], rows, side, cols, side).sum(axis=(-3, -1))


@pytest.mark.parametrize("g, index, direction, pattern", [(0.3, 1.0, 0.0, (4.0, 2.0, "stripes")),
                                                          (0.3, 1.33, 20.0, (4.0, 2.0, "stripes")),
                                                          (0.8, 1.0, 0.0, (4.0, 2.0, "stripes")),
                                                          (0.0, 1.33, 0.0, (8.0, 0.0, "sine"))])
def test_the_deterministic_second_order_matches_the_monte_carlo(g, index, direction, pattern):
    # The Monte Carlo's I_2 (4e6 photons, 32 batches) against slab_second, on 4 x 4 blocks (a pixel's next events
    # at g 0.8 are skewed: their mean lies above most draws'). Measured over seeds 0-2: the sums within 1.8 of
    # their standard error, the blocks' z-scores' rms 0.79-1.24. Broken on purpose: without the Fresnel
    # reflection the sums at index 1.33 fall 2.3 % short (23 standard errors); with each pixel's source at its
    # centre (sub=1) three cases of four fail (sums 4.1-7.0 standard errors off, or the blocks' rms 3.0-3.9).
    from scatterscope import Pattern
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), direction)
    slab, medium, lit = Slab(8.0, (3.0, 5.0), index=index), Medium(0.25, 0.8, g), Pattern(*pattern)
    mc = render_slab(medium, geo, slab=slab, bounces=2, pattern=lit, photons=4_000_000, seed=0, batches=32,
                     keep_batches=True)
    ours = _block_sums(slab_second(medium, geo, slab=slab, pattern=lit) / medium.sigma_s**2)
    batches = _block_sums(mc.batch_images[:, 1].astype(float))
    mean, stderr = batches.mean(axis=0), batches.std(axis=0, ddof=1) / math.sqrt(len(batches))
    assert abs(ours.sum() - mean.sum()) < 4.0 * math.sqrt((stderr**2).sum())
    used = mean > 0.02 * mean.max()
    assert np.sqrt(np.mean(((ours - mean)[used] / stderr[used]) ** 2)) < 1.5


def test_the_deterministic_second_order_refuses_a_camera():
    with pytest.raises(ValueError, match="overhead"):
        slab_second(Medium(0.25, 0.8, 0.3), GEO, slab=Slab(8.0, (3.0, 5.0), camera=(40.0, 30.0, 200.0)))


@pytest.mark.parametrize("case, medium, measured", [("milk-a", Medium(0.25, 0.8, 0.3), 2.24),
                                                     ("milk-b", Medium(0.175, 0.9, 0.6), 2.05)])
def test_the_plane_model_misses_the_tanks_second_order_light(mitsuba, case, medium, measured):
    # The claim, measured: Mitsuba's summed I_2 / I_1 is about twice the plane model's.
    from scatterscope.transport import render_bounces
    truth = [tifffile.imread(mitsuba / case / "truth" / f"bounce_{k}.tiff").sum() for k in (1, 2)]
    plane = render_bounces(medium, GEO, bounces=2).images(medium.sigma_s).sum(axis=(1, 2))
    assert (truth[1] / truth[0]) / (plane[1] / plane[0]) == pytest.approx(measured, abs=0.05)


def test_render_slab_command(mitsuba, tmp_path, capsys):
    from scatterscope.cli import main
    out = tmp_path / "slab"
    assert main(["render", str(mitsuba / "milk-a"), "--model", "slab", "--sigma-t", "0.5", "--albedo", "0.8",
                 "--g", "0.3", "--bounces", "2", "--photons", "400000", "--out", str(out)]) == 0
    record = json.loads((out / "render.json").read_text())
    truth = json.loads((mitsuba / "milk-a" / "truth" / "truth.json").read_text())["truth_render"]["energy_per_bounce"]
    sums = record["bounce_sums"]
    assert record["model"] == "slab" and sums[1] / sums[0] == pytest.approx(truth["2"] / truth["1"], rel=0.03)
    assert (out / "bounce_2_stderr.tiff").is_file()
    folder = tmp_path / "flat"
    folder.mkdir()
    (folder / "capture.toml").write_text((mitsuba / "milk-a" / "capture.toml").read_text()
                                         .replace("height_mm = 4.0\n", "").replace("sheet_mm = [1.5, 2.5]\n", ""))
    assert main(["render", str(folder), "--model", "slab", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3",
                 "--out", str(tmp_path / "never")]) == 2
    assert "medium.height_mm" in capsys.readouterr().err


def test_slab_fit_recovers_a_slab_capture():
    # The corrected fit with the slab model, on a capture the slab model made from the paths it keeps
    # (anchored at the truth; the start is near enough not to re-anchor, so the model is exact): this
    # checks the wiring, patterns tallied in one run, the reweighting to other (sigma_t, g), sigma_s a
    # weighting, the separation modelled. The Mitsuba captures are the independent check (docs/model.md).
    from scatterscope import Pattern
    from scatterscope.fit import Estimate, SlabCaptureModel, fit_corrected
    geo = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0)
    patterns = [Pattern(4.0, float(k)) for k in range(8)]
    model = SlabCaptureModel(geo, patterns, "fit", 10, Slab(8.0, (3.0, 5.0)), photons=100_000)
    single, multiple = model.separated(0.25, 0.2, 0.3)
    start = Estimate(0.246, 0.17, 0.315, 1.0, 0.0, 10)
    est = fit_corrected(single, multiple, model, start, search=model, fit_blur=False)
    assert model.renders == 1  # never re-anchored
    assert est.sigma_t == pytest.approx(0.25, rel=1e-4) and est.albedo == pytest.approx(0.8, abs=1e-4)
    assert est.g == pytest.approx(0.3, abs=1e-4)


@pytest.fixture(scope="module")
def slab_analysis(tmp_path_factory):
    """A slab capture the project simulated (noise-free, its own Monte Carlo stream), analysed by the CLI."""
    from scatterscope.cli import main
    root = tmp_path_factory.mktemp("slab")
    assert main(["simulate", "--model", "slab", "--height", "4", "--sheet", "1.5,2.5", "--sigma-t", "0.5",
                 "--albedo", "0.8", "--g", "0.3", "--size", "40x30", "--no-noise", "--bits", "32", "--blur", "0",
                 "--projector-black", "0", "--photons", "3000000", "--out", str(root / "cap")]) == 0
    assert main(["analyze", str(root / "cap"), "--compare", "--out", str(root / "an")]) == 0
    return root


@pytest.mark.xdist_group("slab")
def test_simulated_slab_capture_records_its_tank(slab_analysis):
    truth = json.loads((slab_analysis / "cap" / "truth" / "truth.json").read_text())
    assert truth["model"] == "slab" and truth["slab"]["sheet_mm"] == [1.5, 2.5]
    assert "height_mm = 4.0" in (slab_analysis / "cap" / "capture.toml").read_text()


@pytest.mark.xdist_group("slab")
def test_slab_analysis_recovers_its_own_capture(slab_analysis):
    record = json.loads((slab_analysis / "an" / "result.json").read_text())
    assert record["model"] == "slab"
    ch = record["channels"][0]
    # The targets. Measured 0.5015 /mm, 0.7983, 0.3028 (the model's Monte Carlo, 2e6 photons,
    # and the capture's, 3e6, limit it: 8e6 gave 0.5012, 0.7985, 0.3025; docs/analysis.md)
    assert ch["sigma_t"] == pytest.approx(0.5, rel=0.005)
    assert ch["albedo"] == pytest.approx(0.8, abs=0.01) and ch["g"] == pytest.approx(0.3, abs=0.02)
    assert set(ch["compared"]) == {"plane"} and ch["compared"]["plane"]["albedo"] > ch["albedo"]


@pytest.mark.xdist_group("slab")
def test_slab_analysis_writes_light_fields_and_the_viewer(slab_analysis):
    import h5py
    an = slab_analysis / "an"
    with h5py.File(an / "lightfield.h5") as f:
        assert f["L"].shape == (4, 32, 30, 40) and f.attrs["phase"] == "henyey-greenstein 3-D"
    record = json.loads((an / "result.json").read_text())["channels"][0]
    page = (an / "viewer.html").read_text()
    data = json.loads(page.split('<script id="data" type="application/json">', 1)[1].split("</script>", 1)[0]
                      .replace("<\\/", "</"))
    assert data["model"] == "slab" and len(data["channels"]) == 1  # the viewer shows this fit, in 1/px
    assert data["channels"][0]["attrs"]["sigma_s"] == pytest.approx(record["sigma_s"] * 0.5, rel=1e-6)
    import imageio.v3 as iio
    assert min(iio.imread(an / "figures" / "lightfields.png").shape[:2]) > 300
    assert "plane model" in (an / "report.html").read_text()


def test_the_camera_seen_from_the_capture_on_its_grid_binned_or_not():
    from pathlib import Path

    from scatterscope.analysis import capture_slab
    from scatterscope.capture import Capture
    from scatterscope.capture._corrections import Rectify

    # camera_mm is on the medium grid's axes (mm from its origin) and above the board (the sheet's middle, 2 mm)
    rectify = Rectify(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (90, 70), (20.0, 15.0, 150.0))
    cap = Capture(Path("."), Geometry((4, 2, 84, 62), ((4.0, 12.0), (4.0, 52.0)), 0.0), 0.5, height_mm=4.0,
                  sheet_mm=(1.5, 2.5), rectify=rectify, shape=(70, 90))
    assert capture_slab(cap).camera == pytest.approx((40.0 - 4.0, 30.0 - 2.0, 4.0 + 300.0))
    factor, ox, oy = cap.binned(2).binning
    assert capture_slab(cap.binned(2)).camera == pytest.approx(((40.0 - ox) / 2, (30.0 - oy) / 2, 2.0 + 150.0))
    assert capture_slab(cap, overhead=True).camera is None


def test_a_tilted_cameras_capture_is_fitted_with_its_pose():
    # The wiring of the pose: a capture modelled through a camera 150 px away, tilted 15 deg toward the beam's
    # travel, fitted on its own paths with the camera recovers the medium exactly; viewed straight down instead, the
    # forward lean of the lines toward the camera reads as a faster decay and a stronger forward scattering.
    from scatterscope import Pattern
    from scatterscope.fit import Estimate, SlabCaptureModel, fit_corrected
    geo = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0)
    patterns = [Pattern(4.0, float(k)) for k in range(8)]
    a = math.radians(15.0)
    tilted = Slab(8.0, (3.0, 5.0), camera=(20.0 + 150 * math.sin(a), 15.0, 4.0 + 150 * math.cos(a)))
    start = Estimate(0.246, 0.17, 0.315, 1.0, 0.0, 10)
    model = SlabCaptureModel(geo, patterns, "fit", 10, tilted, photons=100_000)
    single, multiple = model.separated(0.25, 0.2, 0.3)  # anchored at the truth, and fitted on the same paths
    found = {"pose": fit_corrected(single, multiple, model, start, search=model, fit_blur=False)}
    straight = SlabCaptureModel(geo, patterns, "fit", 10, replace(tilted, camera=None), photons=100_000)
    found["overhead"] = fit_corrected(single, multiple, straight, start, search=straight, fit_blur=False)
    est = found["pose"]
    assert est.sigma_t == pytest.approx(0.25, rel=1e-4) and est.albedo == pytest.approx(0.8, abs=1e-4)
    assert est.g == pytest.approx(0.3, abs=1e-4)
    assert abs(found["overhead"].sigma_t / 0.25 - 1) > 0.005


def test_the_naive_fit_is_not_pulled_by_its_models_noise():
    # The paper's Eq. (10) on a capture the slab model made, with the slab model's few or many photons: the misfit
    # over two independent halves of them has no noise of its own in it. Squared instead, that noise pulled g from
    # 0.347 (3.2e5 photons) to 0.238 (2e4). One fit on 2e4 photons scatters by 0.05-0.07 in g over the model's
    # seeds, so the mean of eight is held to 0.06 of the many photons' (measured 0.372 against 0.340; a single
    # seed, as this test held before, met it or not by its draw), 2.5 of that mean's standard errors.
    from scatterscope import Pattern
    from scatterscope.fit import SlabCaptureModel
    from scatterscope.fit.naive import fit_naive
    geo = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0)
    patterns = [Pattern(4.0, float(k)) for k in range(8)]
    single, multiple = SlabCaptureModel(geo, patterns, "fit", 12, Slab(8.0, (3.0, 5.0)), photons=400_000,
                                        seed=7).separated(0.25, 0.2, 0.3)
    fit = lambda n, seed=0: fit_naive(single, multiple, 0.25, SlabCaptureModel(  # noqa: E731
        geo, patterns, "fit", 12, Slab(8.0, (3.0, 5.0)), photons=n, seed=seed))
    many, few = fit(320_000), [fit(20_000, seed) for seed in range(8)]
    assert np.mean([f.g for f in few]) == pytest.approx(many.g, abs=0.06)
    assert np.mean([f.albedo for f in few]) == pytest.approx(many.albedo, abs=0.04)
