"""I_1 against the closed form sigma_s p(pi/2) exp(-sigma_t d), integrated over each pixel."""

import math

import numpy as np
import pytest

from scatterscope import Geometry, Medium, Pattern, PlanePhase, beam_fluence, render_bounces


def closed_form_i1(medium, direction_deg, shape, entry_rows=(10.0, 50.0)):
    """Exact pixel integral on pixels whose four corners all lie in the beam (others NaN)."""
    ny, nx = shape
    c = np.cos(np.radians(direction_deg))
    tan = np.tan(np.radians(direction_deg))
    rate = medium.sigma_t / c  # d = x / cos for rays entering at x = 0
    j = np.arange(nx)
    col = (np.exp(-rate * j) - np.exp(-rate * (j + 1))) / rate
    y_corner = np.arange(ny + 1)[:, None] - tan * np.arange(nx + 1)[None, :]
    inside = (y_corner >= entry_rows[0]) & (y_corner <= entry_rows[1])
    full = inside[:-1, :-1] & inside[1:, :-1] & inside[:-1, 1:] & inside[1:, 1:]
    img = np.broadcast_to(medium.sigma_s * PlanePhase(medium.g).toward_camera * col, shape)
    return np.where(full, img, np.nan)


@pytest.mark.parametrize("direction", [0.0, 20.0, -35.0])
@pytest.mark.parametrize("sigma_t", [0.1, 0.25, 1.0])
def test_single_scattering_matches_closed_form(direction, sigma_t):
    geo = Geometry((0, 0, 80, 60), ((0.0, 10.0), (0.0, 50.0)), direction)
    m = Medium(sigma_t, 0.8, 0.4)
    i1 = render_bounces(m, geo, bounces=1).images(m.sigma_s)[0]
    expect = closed_form_i1(m, direction, i1.shape)
    full = np.isfinite(expect) & (expect > 1e-12)
    assert full.sum() > 200
    np.testing.assert_allclose(i1[full], expect[full], rtol=1e-3)


def test_beam_power_is_conserved_without_attenuation_limit():
    # sum of the pixel integrals of exp(-s d) over a beam that reaches the far wall
    geo = Geometry((0, 0, 30, 20), ((0.0, 5.0), (0.0, 15.0)), 0.0)
    s = 0.2
    total = beam_fluence(Medium(s, 1.0), geo).sum()
    assert total == pytest.approx(10 * (1 - np.exp(-s * 30)) / s, rel=1e-12)


def test_stripes_light_only_their_rows():
    geo = Geometry((0, 0, 20, 20), ((0.0, 0.0), (0.0, 16.0)), 0.0)
    phi = beam_fluence(Medium(0.1, 1.0), geo, pattern=Pattern(4, 2))
    lit_rows = np.flatnonzero(phi[:, 0] > 0)
    np.testing.assert_array_equal(lit_rows, [2, 3, 4, 5, 10, 11, 12, 13])


def test_region_offset_only_moves_the_image():
    at_origin = Geometry((0, 0, 20, 10), ((0.0, 2.0), (0.0, 8.0)), 10.0)
    offset = Geometry((7, 3, 27, 13), ((7.0, 5.0), (7.0, 11.0)), 10.0)
    np.testing.assert_allclose(beam_fluence(Medium(0.3, 1.0), offset), beam_fluence(Medium(0.3, 1.0), at_origin), rtol=1e-12)


@pytest.mark.parametrize("width, shifts, kind", [(4.0, 8, "stripes"), (1.0, 2, "stripes"), (2.5, 8, "stripes"),
                                                  (4 / 3, 4, "stripes"), (3.0, 5, "stripes"), (4.0, 4, "sine"),
                                                  (2.5, 3, "sine")])
def test_the_shifts_of_one_pattern_share_their_work_and_match_it_pattern_by_pattern(width, shifts, kind):
    """``irradiances`` of a set of shifts (each edge's erf once a ray, ``_shared``) against ``_lit``'s pattern by
    pattern, for blurs from a 30th of a pixel to beyond the stripes; a set it cannot share goes pattern by pattern."""
    from scatterscope.transport.beam import _lit, _shared, irradiances

    u = np.random.default_rng(3).uniform(-5.0, 75.0, 20_000)
    for blur in (0.03, 0.14, 0.5, 1.3, 4.0):
        patterns = [Pattern(width, 0.3 + k * 2 * width / shifts, kind, blur) for k in range(shifts)]
        assert _shared(patterns) is not None
        table = np.array([(float(p.code), p.width, p.shift, p.blur) for p in patterns])
        for slope in (False, True):
            each = np.empty((u.size, shifts))
            _lit(each, u, table, slope)
            np.testing.assert_allclose(irradiances(u, patterns, slope), each, rtol=0, atol=1e-12 / (blur if slope else 1))
    assert _shared([Pattern(width, 0.0, kind, 0.5), Pattern(width, 1.0, kind, 0.6)]) is None  # two blurs
    assert _shared([Pattern(4.0, 0.0, blur=0.5), Pattern(4.0, math.pi, blur=0.5)]) is None  # no lattice of edges


def test_compiled_irradiances_match_the_pattern():
    """The compiled irradiance (beam, photons) against ``Pattern.irradiance``; its blur slope against differences."""
    from scatterscope.transport.beam import irradiances

    u = np.linspace(-3.0, 45.0, 4001)
    patterns = [Pattern(4, 1.5), Pattern(4, 2.0, blur=0.05), Pattern(3, 0.7, blur=1.3), Pattern(4, 1.0, "sine", 0.8)]
    np.testing.assert_allclose(irradiances(u, patterns + [None]),
                               np.stack([p.irradiance(u) for p in patterns] + [np.ones_like(u)], axis=1), atol=1e-13)
    np.testing.assert_array_equal(irradiances(u, [None, None]), 1.0)  # full light alone
    np.testing.assert_array_equal(irradiances(u, [None], slope=True), 0.0)
    h = 1e-5
    for p in patterns[1:]:
        up, down = (Pattern(p.width, p.shift, p.kind, p.blur + s) for s in (h, -h))
        np.testing.assert_allclose(irradiances(u, [p], slope=True)[:, 0], (up.irradiance(u) - down.irradiance(u)) / (2 * h),
                                   atol=2e-6 / p.blur)
