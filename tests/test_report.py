"""Figures and the HTML report: they write valid files, and they plot the result's own data."""

import json
from html import escape

import imageio.v3 as iio
import numpy as np
import pytest
import tifffile

from scatterscope import Geometry, viz
from scatterscope.cli import main

pytestmark = pytest.mark.xdist_group("milk")


@pytest.fixture
def analysis(milk_analysis):
    return milk_analysis


def test_analyze_writes_a_self_contained_report(analysis):
    html = (analysis / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 5 and "http://" not in html and "https://" not in html
    record = json.loads((analysis / "result.json").read_text())
    assert f"<p>Intervals: {escape(record['interval_method'])}.</p>" in html and "jackknife" in record["interval_method"]
    for stem in ("separation", "attenuation", "bounce_profiles", "lightfields", "landscape"):
        png = iio.imread(analysis / "figures" / f"{stem}.png")
        assert png.ndim == 3 and min(png.shape[:2]) > 300
        assert (analysis / "figures" / f"{stem}.svg").read_text().lstrip().startswith("<?xml")


def test_report_rebuilds_from_saved_results(analysis, capsys):
    # from the saved files alone, the same page: every figure and number of the first one, byte for byte
    first = (analysis / "report.html").read_text()
    (analysis / "report.html").unlink()
    assert main(["report", str(analysis)]) == 0 and (analysis / "report.html").read_text() == first
    assert main(["report", str(analysis / "figures")]) == 2 and "result.json" in capsys.readouterr().err


def test_figures_plot_the_results_arrays(analysis, tmp_path):
    record = json.loads((analysis / "result.json").read_text())
    ch = record["channels"][0]
    prof = ch["attenuation"]["profile"]
    data = viz.plot_attenuation(prof["distance_px"], prof["mean_single"], ch["attenuation"]["sigma_t"] * 0.5,
                                ch["attenuation"]["c"], [v * 0.5 for v in ch["attenuation"]["interval_95"]], tmp_path / "a")
    np.testing.assert_array_equal(data["profile"], prof["mean_single"])
    geo = Geometry(**{k: (tuple(map(tuple, v)) if k == "entry" else v) for k, v in record["geometry"].items()})
    bounces = np.stack([tifffile.imread(analysis / f"bounce_{k}.tiff") for k in range(1, 5)])
    d, profiles = viz.bounce_profiles(bounces, geo)
    drawn = viz.plot_bounce_profiles(d, profiles, tmp_path / "b")
    np.testing.assert_array_equal(drawn["profiles"], profiles)
    assert drawn["peaks"] == sorted(drawn["peaks"])  # the peak of bounce k moves inward as k grows
    assert drawn["peaks"][0] < drawn["peaks"][-1]
    single = tifffile.imread(analysis / "single.tiff")
    sep = viz.plot_separation(single, single, tifffile.imread(analysis / "multiple.tiff"), tmp_path / "s")
    np.testing.assert_array_equal(sep["single"], single)
    land = ch["landscape"]
    grid = viz.plot_landscape(land["g"], land["sigma_s"], np.array(land["relative_misfit"]), (ch["g"], ch["sigma_s"]), tmp_path / "l")
    i, j = np.unravel_index(np.argmin(grid["misfit"]), grid["misfit"].shape)
    assert abs(grid["g"][i] - ch["g"]) <= 0.04 and abs(grid["sigma_s"][j] / ch["sigma_s"] - 1) <= 0.04


def test_figures_keep_every_label_on_the_canvas_and_off_the_other_panels(analysis, tmp_path, monkeypatch):
    # the report's figures have fixed margins (viz._margins): no label may fall off the figure or onto another panel
    import shutil

    from scatterscope.report import _figures

    folder = shutil.copytree(analysis, tmp_path / "copy")
    drawn = []
    monkeypatch.setattr(viz, "_save", lambda fig, stem: drawn.append((stem.name, fig)))
    _figures(folder, json.loads((folder / "result.json").read_text()))
    assert [name for name, _ in drawn] == ["separation", "attenuation", "bounce_profiles", "lightfields", "landscape"]
    for name, fig in drawn:
        renderer = fig.canvas.get_renderer()
        fig.draw_without_rendering()
        boxes = [ax.get_tightbbox(renderer) for ax in fig.axes if ax.get_visible()]
        page = fig.bbox
        for box in boxes:
            assert page.x0 - 1 <= box.x0 and box.x1 <= page.x1 + 1 and page.y0 - 1 <= box.y0 and box.y1 <= page.y1 + 1, name
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                overlap = min(a.x1, b.x1) - max(a.x0, b.x0), min(a.y1, b.y1) - max(a.y0, b.y0)
                assert min(overlap) <= 1, (name, a, b)


def test_light_field_glyphs_are_directional_at_low_orders(analysis, tmp_path):
    import h5py
    with h5py.File(analysis / "lightfield.h5") as f:
        images, fields, theta = f["images"][:], f["L"][:], f["theta"][:]
    glyphs = viz.plot_lightfields(images, fields, theta, tmp_path / "lf")
    # Anisotropy max/mean of the angular distribution at a point on the beam: falls with the order.
    x, y = sorted({(k[1], k[2]) for k in glyphs})[4]
    aniso = [glyphs[(k, x, y)].max() / glyphs[(k, x, y)].mean() for k in (1, 2, 3, 4)]
    assert aniso[0] > aniso[3]
    np.testing.assert_array_equal(glyphs[(1, x, y)], fields[0, :, y, x])


def test_the_cameras_centre_is_recorded_and_summarised():
    from types import SimpleNamespace

    from scatterscope.capture._corrections import Rectify
    from scatterscope.report import camera_record, summary_text

    rectify = Rectify(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (40, 30), (10.0, 7.5, 150.0))
    seen = {}
    for model, overhead in (("slab", False), ("slab", True), ("plane", False)):
        result = SimpleNamespace(model=model, options={"overhead": overhead})
        seen[model, overhead] = camera_record(result, SimpleNamespace(rectify=rectify))
    assert seen["slab", False] == {"centre_mm": [10.0, 7.5, 150.0], "model_views": "along its line toward the centre"}
    assert seen["slab", True]["model_views"] == seen["plane", False]["model_views"] == "straight down"
    assert camera_record(SimpleNamespace(model="slab", options={}), SimpleNamespace(rectify=None))["centre_mm"] is None
    record = {"capture": "cap", "unit": "1/mm", "estimator": "fit", "model": "slab", "seconds": {}, "grid": {"binning": 1},
              "channels": [], "camera": seen["slab", False]}
    assert ("the camera's centre at 10, 7.5 mm on the grid, 150 mm above the board: the model viewed every pixel "
            "along its line toward the centre") in summary_text(record)


def _pid_job(path):
    import os

    def job():
        path.write_text(str(os.getpid()))
    return job


def test_the_figures_drawn_beside_a_fork_are_those_drawn_one_by_one(analysis, tmp_path):
    import shutil

    from scatterscope.report import _beside_a_fork, _figures

    record = json.loads((analysis / "result.json").read_text())
    folders = [shutil.copytree(analysis, tmp_path / name) for name in ("alone", "forked")]
    for folder in folders:
        shutil.rmtree(folder / "figures")
    _figures(folders[0], record)
    _figures(folders[1], record, draw=_beside_a_fork)
    for stem in ("separation", "attenuation", "bounce_profiles", "lightfields", "landscape"):
        assert (folders[1] / "figures" / f"{stem}.png").read_bytes() == (folders[0] / "figures" / f"{stem}.png").read_bytes()


def test_every_other_figure_is_drawn_in_a_child_and_the_rest_here(tmp_path):
    import os

    from scatterscope.report import _beside_a_fork

    paths = [tmp_path / f"job{i}" for i in range(5)]
    _beside_a_fork([_pid_job(p) for p in paths], beside=[_pid_job(tmp_path / "beside")])
    pids = [int(p.read_text()) for p in paths]
    here = os.getpid()
    assert pids[1] == pids[3] == here == int((tmp_path / "beside").read_text())
    assert pids[0] == pids[2] == pids[4] != here


def test_a_childs_failed_figures_are_drawn_again_here(tmp_path):
    import os

    from scatterscope.report import _beside_a_fork

    here = os.getpid()

    def fails_in_a_child():
        if os.getpid() != here:
            raise RuntimeError("a child's figure failed")
        (tmp_path / "drawn").write_text("here")

    _beside_a_fork([fails_in_a_child, _pid_job(tmp_path / "other")])
    assert (tmp_path / "drawn").read_text() == "here"


def test_a_failure_here_ends_the_child_first(tmp_path):
    import os
    import time

    from scatterscope.report import _beside_a_fork

    def slow():
        time.sleep(30)
        (tmp_path / "late").write_text("the child outlived its parent's failure")

    def fails():
        raise ValueError("a figure failed")

    with pytest.raises(ValueError, match="a figure failed"):
        _beside_a_fork([slow, fails])
    with pytest.raises(ChildProcessError):  # the child was killed and reaped: no process of this one is left
        os.waitpid(-1, os.WNOHANG)
    assert not (tmp_path / "late").exists()


def test_a_child_that_draws_on_too_long_is_ended_and_its_figures_drawn_here(tmp_path, monkeypatch):
    import os
    import time

    from scatterscope import report

    monkeypatch.setattr(report, "CHILD_PATIENCE", 0.5)
    here = os.getpid()

    def stuck_in_a_child():
        if os.getpid() != here:
            time.sleep(60)  # a hang, as far as the parent can tell
        (tmp_path / "drawn").write_text(str(os.getpid()))

    report._beside_a_fork([stuck_in_a_child, _pid_job(tmp_path / "other")])
    assert int((tmp_path / "drawn").read_text()) == here
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)


def test_the_figures_are_drawn_one_by_one_where_a_fork_fails(tmp_path, monkeypatch):
    import os

    from scatterscope import report

    def refused():
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(os, "fork", refused)
    paths = [tmp_path / f"job{i}" for i in range(3)]
    report._beside_a_fork([_pid_job(p) for p in paths])
    assert {int(p.read_text()) for p in paths} == {os.getpid()}


def test_a_result_from_before_reduced_scattering_still_reports(analysis, tmp_path):
    # reduced_sigma_s = sigma_s (1 - g) came in scatterscope-result/1 later: an older result.json lacks it, and
    # its report and batch rows must still build, without the row (the table) or with NaN (the batch's columns)
    import math
    import shutil

    from scatterscope.batch import _rows

    record = json.loads((analysis / "result.json").read_text())
    ch = record["channels"][0]
    assert ch["reduced_sigma_s"] == pytest.approx(ch["sigma_s"] * (1 - ch["g"]), rel=1e-12)
    lo, hi = ch["intervals_95"]["reduced_sigma_s"]
    assert lo < ch["reduced_sigma_s"] < hi
    assert f"<td>reduced_sigma_s</td><td>{ch['reduced_sigma_s']:.4f}</td>" in (analysis / "report.html").read_text()
    old = tmp_path / "old"
    shutil.copytree(analysis, old)
    for part in (ch, ch["naive"], ch["intervals_95"]):
        del part["reduced_sigma_s"]
    (old / "result.json").write_text(json.dumps(record))
    assert main(["report", str(old)]) == 0
    html = (old / "report.html").read_text()
    assert "<td>sigma_a</td>" in html and "reduced_sigma_s" not in html
    row = _rows(record, "capture", old, "done", 1.0)[0]
    assert math.isnan(row["reduced_sigma_s"]) and math.isnan(row["reduced_sigma_s_lo"]) and row["g"] == ch["g"]


def test_a_deterministic_fit_records_no_noise_share(analysis):
    # the plane model has no Monte Carlo noise: null, not a number (the slab's: test_mitsuba_analysis)
    ch = json.loads((analysis / "result.json").read_text())["channels"][0]
    assert "noise_share" in ch["fit"] and ch["fit"]["noise_share"] is None
