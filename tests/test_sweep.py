"""The fast propagation kernel against a brute-force quadrature of the same integral."""

import numpy as np
import pytest

from scatterscope.transport import propagate, propagate_reference


def smooth_source(ny, nx):
    y, x = np.mgrid[0:ny, 0:nx] + 0.5
    return np.exp(-((x - 6) ** 2 + (y - 8) ** 2) / 18.0)


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 100.0, 200.0, 290.0])
def test_propagate_matches_reference(angle_deg):
    src = smooth_source(16, 20)[None]
    a = np.array([np.radians(angle_deg)])
    fast = propagate(src, a, 0.2)
    ref = propagate_reference(src, a, 0.2, samples=6, step=0.01)
    err = np.linalg.norm(fast - ref) / np.linalg.norm(ref)
    # Axis-aligned rays are exact for a piecewise-constant source; slanted ones
    # carry the shear's sub-pixel remapping (measured 0.8-1.3 % here).
    assert err < (2e-3 if angle_deg % 90 == 0 else 0.02)


def test_straight_ray_closed_form():
    # uniform source q on one row: mean of (1 - exp(-s x)) q / s over each pixel
    src = np.zeros((1, 3, 10))
    src[0, 1] = 2.0
    s = 0.3
    out = propagate(src, np.array([0.0]), s)
    j = np.arange(10)
    expect = 2.0 / s * (1 - (np.exp(-s * j) - np.exp(-s * (j + 1))) / s)
    np.testing.assert_allclose(out[0, 1], expect, rtol=1e-12)
    assert not out[0, 0].any() and not out[0, 2].any()


def test_float32_and_several_directions_at_once():
    src = np.repeat(smooth_source(12, 12)[None], 4, axis=0).astype(np.float32)
    a = np.radians([0.0, 30.0, 120.0, 250.0])
    out = propagate(src, a, 0.5)
    assert out.dtype == np.float32
    for m in range(4):
        np.testing.assert_allclose(out[m], propagate(src[m:m + 1].astype(float), a[m:m + 1], 0.5)[0], rtol=1e-5)
