"""The stripe-width study (paper Fig. 10): the recommended width and both failure modes."""

import json

import imageio.v3 as iio
import numpy as np

from scatterscope.cli import main
from scatterscope.plan import WidthStudy
from scatterscope.viz import plot_width_study


def test_defocused_rig_recommends_the_papers_widths(tmp_path, capsys):
    # Milk-like medium (mean free path 4 px), projector blur 1 px, default camera noise. Measured:
    # I1 bias -0.98 at 1 px (blur kills the contrast), -0.003 at 4 px, +0.48 at 11 px (the stripe's
    # own multiple scattering leaks into Imax - Imin); recommended 4 px. With 0.5 px of blur it is 3 px.
    # The paper's experiment found three to five px (Sec. 4.2, Fig. 10): that, not this code, is the range asked.
    out = tmp_path / "plan"
    assert main(["plan", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--blur", "1.0", "--out", str(out)]) == 0
    record = json.loads((out / "plan.json").read_text())
    assert 3 <= record["recommended_width_px"] <= 5
    assert f"recommended stripe width: {record['recommended_width_px']:g} px" in capsys.readouterr().out
    bias, error = np.array(record["single_bias"]), np.array(record["single_error"])
    assert bias[0] < -0.5 and bias[-1] > 0.3  # too fine: washed out; too coarse: leak
    best = int(np.argmin(error))
    assert error[0] > 3 * error[best] and error[-1] > 3 * error[best]
    assert (out / "width_study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (out / "width_study.svg").read_bytes()[:500]


def test_plot_draws_the_study_data(tmp_path):
    study = WidthStudy(np.arange(1.0, 5.0), np.array([0.9, 0.2, 0.1, 0.3]), np.array([2.0, 0.5, 0.2, 0.6]),
                       np.array([-0.9, -0.1, 0.0, 0.2]))
    data = plot_width_study(study, tmp_path / "w")
    assert study.recommended == 3.0
    np.testing.assert_array_equal(data["I1 (single)"][1], study.single_error)
    np.testing.assert_array_equal(data["mean"][1], 0.5 * (study.single_error + study.multiple_error))
    assert iio.imread(tmp_path / "w.png").shape[:2] == (480, 720)


def test_plan_refuses_a_bad_rig(tmp_path, capsys):
    assert main(["plan", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--blur", "-1", "--out", str(tmp_path / "p")]) == 2
    assert "--blur" in capsys.readouterr().err and not (tmp_path / "p").exists()
