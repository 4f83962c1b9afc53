import numpy as np
import pytest

from scatterscope import Geometry, Medium, Pattern


def test_medium_derived_coefficients():
    m = Medium.from_sigma_s(0.5, 0.4, 0.3)
    assert m.albedo == pytest.approx(0.8)
    assert m.sigma_a == pytest.approx(0.1)
    assert m.scaled(0.5).sigma_t == pytest.approx(0.25)


@pytest.mark.parametrize("args, match", [
    ((0.0, 0.5, 0.0), "sigma_t must be > 0"),
    ((-1.0, 0.5, 0.0), "sigma_t must be > 0"),
    ((1.0, 1.2, 0.0), "albedo must lie in"),
    ((1.0, -0.1, 0.0), "albedo must lie in"),
    ((1.0, 0.5, 1.0), "g must lie in"),
    ((1.0, 0.5, -1.0), "g must lie in"),
    ((float("nan"), 0.5, 0.0), "sigma_t must be a finite number"),
    (("1", 0.5, 0.0), "sigma_t must be a finite number"),
])
def test_medium_refuses_bad_values(args, match):
    with pytest.raises(ValueError, match=match):
        Medium(*args)


def test_sigma_s_above_sigma_t_is_refused():
    with pytest.raises(ValueError, match="sigma_s must lie in"):
        Medium.from_sigma_s(0.5, 0.6)


def test_stripes_and_sine_patterns():
    u = np.arange(16) + 0.5
    np.testing.assert_array_equal(Pattern(4, 0).irradiance(u), [1, 1, 1, 1, 0, 0, 0, 0] * 2)
    np.testing.assert_array_equal(Pattern(4, 2).irradiance(u), [0, 0, 1, 1, 1, 1, 0, 0] * 2)
    sine = Pattern(4, 0, "sine").irradiance(np.array([0.0, 4.0, 2.0]))
    np.testing.assert_allclose(sine, [1.0, 0.0, 0.5], atol=1e-15)
    with pytest.raises(ValueError, match="width"):
        Pattern(0)


@pytest.mark.parametrize("kind, width, shift, blur", [("stripes", 4.0, 1.0, 1.0), ("stripes", 1.0, 0.5, 0.4),
                                                       ("stripes", 3.0, 0.0, 2.5), ("sine", 4.0, 1.0, 1.5)])
def test_blurred_pattern_is_the_sharp_pattern_convolved_with_a_gaussian_of_that_deviation(kind, width, shift, blur):
    from scipy import ndimage

    # the sharp pattern sampled at 1/200 px over 8 periods, convolved numerically (periodic ends). They agree to
    # 3e-6; a blur 5 % off is 6e-3 to 2e-2 away, so 1e-4 tells the deviation apart from any other width
    step = 1.0 / 200.0
    u = (np.arange(int(16 * width / step)) + 0.5) * step
    numeric = ndimage.gaussian_filter1d(Pattern(width, shift, kind).irradiance(u), blur / step, mode="wrap",
                                        truncate=8.0)
    np.testing.assert_allclose(Pattern(width, shift, kind, blur).irradiance(u), numeric, atol=1e-4)


def test_geometry_properties(tank):
    assert (tank.nx, tank.ny, tank.shape) == (80, 60, (60, 80))
    assert tank.beam_width == pytest.approx(40.0)
    slanted = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), 20.0)
    assert slanted.beam_width == pytest.approx(40 * np.cos(np.radians(20)))
    framed = Geometry((5, 4, 15, 10), ((5.0, 5.0), (5.0, 9.0)), 0.0, shape=(12, 20))
    img = framed.embed(np.ones((6, 10)))
    assert img.shape == (12, 20) and img.sum() == 60 and img[4, 5] == 1 and img[3, 5] == 0


@pytest.mark.parametrize("kwargs, match", [
    (dict(region=(0, 0, 0, 10), entry=((0, 1), (0, 5))), "empty"),
    (dict(region=(0, 0, -3, 10), entry=((0, 1), (0, 5))), "non-negative"),
    (dict(region=(0, 0, 10, 10), entry=((20, 1), (20, 5))), "does not touch"),
    (dict(region=(0, 0, 10, 10), entry=((0, 1), (0, 1))), "zero length"),
    (dict(region=(0, 0, 10, 10), entry=((0, 1), (0, 5)), direction_deg=90.0), "no width"),
    (dict(region=(0, 0, 10, 10), entry=((0, 1), (0, 5)), shape=(5, 5)), "outside the image"),
])
def test_geometry_refuses_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Geometry(**kwargs)
