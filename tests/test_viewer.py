"""The interactive viewer: its data recombine as the analysis does, and the page in Chromium shows what Python computes."""

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from scatterscope import Geometry, Pattern
from scatterscope.fit import CaptureModel, SlabCaptureModel, separated_components
from scatterscope.transport.slab import Slab
from scatterscope.viewer import angular, read_viewer_data, recombine

from conftest import skip_or_fail

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


pytestmark = pytest.mark.xdist_group("milk")


@pytest.fixture
def analysis(milk_analysis):
    return milk_analysis


def test_bounce_shares_recombine_to_the_modelled_separation():
    """The fit estimator is linear, so the separation of the sum is the sum of the bounces' separations (Sec. 5.3)."""
    geo = Geometry(region=(0, 0, 24, 16), entry=((0, 2), (0, 14)), direction_deg=0.0)
    patterns = [Pattern(2, shift) for shift in range(4)]
    model = CaptureModel(geo, patterns, "fit", 6, supersample=1, n_angles=16)
    s_parts, m_parts = separated_components(model, 0.2, 0.4)
    for sigma_s in (0.05, 0.15):
        single, multiple = model.separated(0.2, sigma_s, 0.4)
        w = sigma_s ** np.arange(1, 7)
        assert np.allclose(np.tensordot(w, s_parts, axes=1), single, rtol=1e-5, atol=1e-6 * single.max())
        assert np.allclose(np.tensordot(w, m_parts, axes=1), multiple, rtol=1e-5, atol=1e-6 * multiple.max())
    full = model.unit_images(0.2, 0.4)  # each bounce's I1 + IM is that bounce under full illumination
    assert np.abs(s_parts + m_parts - full).max() <= 2e-3 * full.max()



def test_separated_components_are_kept_per_point_and_read_only():
    # The viewer's candidates are points of the landscape: asked again, the same arrays, which nobody may change;
    # another blur or g is another point.
    geo = Geometry(region=(0, 0, 24, 16), entry=((0, 2), (0, 14)), direction_deg=0.0)
    model = CaptureModel(geo, [Pattern(2, shift) for shift in range(4)], "fit", 4, supersample=1, n_angles=16)
    first = separated_components(model, 0.2, 0.4, 0.5)
    assert separated_components(model, 0.2, 0.4, 0.5)[0] is first[0] and not first[0].flags.writeable
    for other in (separated_components(model, 0.2, 0.4, 0.0), separated_components(model, 0.2, 0.3, 0.5)):
        assert np.abs(other[0] - first[0]).max() > 1e-3 * first[0].max()
    slab = SlabCaptureModel(geo, model.patterns, "fit", 4, Slab(6.0, (2.0, 4.0)), photons=20_000)
    slab.anchor(0.2, 0.4)
    kept = separated_components(slab, 0.2, 0.4)
    slab.anchor(0.21, 0.4)  # other paths: the same point anew
    assert np.abs(separated_components(slab, 0.2, 0.4)[1] - kept[1]).max() > 1e-4 * kept[1].max()


def test_viewer_residual_is_smallest_at_the_fitted_sigma_s(analysis):
    data = read_viewer_data(analysis / "viewer.h5")[0]
    a = data["attrs"]
    fitted = int(np.argmin(np.abs(data["g"] - a["g"])))
    at_fit = recombine(data, fitted, a["sigma_s"])
    assert at_fit["residual"] < 2e-4 and abs(at_fit["c"] / a["c"] - 1) < 1e-3
    scan = np.linspace(0.8, 1.2, 41) * a["sigma_s"]
    residuals = [recombine(data, fitted, s)["residual"] for s in scan]
    assert abs(scan[int(np.argmin(residuals))] / a["sigma_s"] - 1) <= 0.01
    others = [recombine(data, i, a["sigma_s"])["residual"] for i in range(len(data["g"])) if i != fitted]
    assert min(others) > 10 * at_fit["residual"]  # the other g candidates fit worse


def test_viewer_is_self_contained(analysis):
    page = (analysis / "viewer.html").read_text()
    assert "http://" not in page and "https://" not in page and "<script src" not in page
    assert "viewer.html" in (analysis / "report.html").read_text()


def _browser():
    if CHROMIUM is None:
        skip_or_fail("NO CHROMIUM: the viewer's browser test did not run (install Debian's chromium; .ci/run does)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        skip_or_fail("NO PLAYWRIGHT: the viewer's browser test did not run (pip install -e '.[test]')")
    return sync_playwright()


def _check_state(page, data, px_per_unit):
    state = page.evaluate("({s: viewer.state.sigmaS, g: viewer.state.gIndex, b: viewer.state.bounce, c: viewer.state.c,"
                          " r: viewer.state.residual, rm: viewer.state.residualMultiple,"
                          " image: Array.from(viewer.state.image), shown: document.getElementById('residual_multiple').textContent})")
    want = recombine(data, state["g"], state["s"] * px_per_unit, state["b"])
    assert state["c"] == pytest.approx(want["c"], rel=1e-9)
    assert state["r"] == pytest.approx(want["residual"], rel=1e-7)
    assert state["rm"] == pytest.approx(want["residual_multiple"], rel=1e-7)
    assert float(state["shown"]) == pytest.approx(want["residual_multiple"], abs=5e-5)
    assert np.allclose(np.array(state["image"]).reshape(want["image"].shape), want["image"], rtol=1e-9, atol=0)
    return state


def test_viewer_in_headless_chromium(analysis, tmp_path):
    data = read_viewer_data(analysis / "viewer.h5")[0]
    px_per_unit = 0.5  # simulate's default pixel size, mm: the slider is in 1/mm
    shots = Path(os.environ.get("SCATTERSCOPE_SCREENSHOTS", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    with _browser() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((analysis / "viewer.html").as_uri())
        page.wait_for_function("window.viewer && window.viewer.ready", timeout=30_000)
        first = _check_state(page, data, px_per_unit)
        assert first["s"] * px_per_unit == pytest.approx(data["attrs"]["sigma_s"], rel=2e-3)

        page.focus("#sigma_s")
        for _ in range(40):
            page.keyboard.press("ArrowLeft")  # the slider, moved as a user would
        moved = _check_state(page, data, px_per_unit)
        assert moved["s"] < first["s"] and moved["rm"] > 10 * first["rm"]

        page.select_option("#bounce", "3")
        page.select_option("#g", "0")
        _check_state(page, data, px_per_unit)
        page.screenshot(path=str(shots / "viewer.png"), full_page=True)

        box = page.locator("#image").bounding_box()
        ny, nx = data["single"].shape
        x, y = 7, 11
        page.mouse.click(box["x"] + (x + 0.5) * box["width"] / nx, box["y"] + (y + 0.5) * box["height"] / ny)
        picked = page.evaluate("({x: viewer.state.angular.x, y: viewer.state.angular.y, v: viewer.state.angular.values,"
                               " c: viewer.state.c, s: viewer.state.sigmaS})")
        assert (picked["x"], picked["y"]) == (x, y)
        want = angular(data, picked["c"], picked["s"] * px_per_unit, x, y)
        assert np.allclose(picked["v"], want, rtol=1e-9, atol=0)
        assert want.shape == (4, 32) and np.all(want.max(axis=1) > 0)
        page.screenshot(path=str(shots / "viewer_clicked.png"), full_page=True)

        page.goto((analysis / "report.html").as_uri())
        page.screenshot(path=str(shots / "report.png"), full_page=True)
        browser.close()
    assert not errors, errors
    assert math.isfinite(moved["r"])


@pytest.mark.parametrize("estimator", ["fit", "minmax"])
def test_the_landscape_is_the_misfit_at_each_point(estimator):
    # The landscape weighs one separation of the bounces by sigma_s^k for a linear estimator; each of its values
    # must be the objective's own misfit there (relative to the grid's minimum), for minmax computed point by point.
    from scatterscope.fit.corrected import landscape
    from scatterscope.fit.estimate import Estimate
    from scatterscope.fit.objective import Objective
    geo = Geometry(region=(0, 0, 24, 16), entry=((0, 2), (0, 14)), direction_deg=0.0)
    model = CaptureModel(geo, [Pattern(2, shift) for shift in range(4)], estimator, 6, supersample=1, n_angles=16)
    single, multiple = model.separated(0.2, 0.15, 0.4)
    rng = np.random.default_rng(0)
    single, multiple = (x * (1 + 0.05 * rng.normal(size=x.shape)) for x in (single, multiple))
    est = Estimate(0.2, 0.16, 0.35, 1.0, 0.0, 6)
    g, sigma_s, misfit = landscape(single, multiple, model, est, n_g=3, n_s=4, block=2)
    target = Objective(model, single, multiple, 0.0, block=2)
    direct = np.array([[np.sum(target.at(0.2, s, gi, 0.0)[1] ** 2) for s in sigma_s] for gi in g])
    np.testing.assert_allclose(misfit, direct / direct.min(), rtol=1e-5)
    assert misfit.min() == 1.0 and misfit.max() > 1.05
