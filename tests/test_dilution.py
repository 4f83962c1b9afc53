"""Dilution series: the weighted lines and their intervals against drawn series of known answer, and a series of a
preset simulated, analysed and fitted end to end, one concentration too dense to analyse."""

import json

import numpy as np
import pytest

from scatterscope.cli import main
from scatterscope.dilution import fit_series
from scatterscope.media import preset

Z = 1.959963984540054


def _record(sigma_s, sigma_a, g, errors, share=0.7):
    intervals = {n: [v - Z * e, v + Z * e] for n, v, e in zip(("sigma_s", "sigma_a", "g"), (sigma_s, sigma_a, g), errors)}
    return {"unit": "1/mm", "channels": [{"sigma_s": sigma_s, "sigma_a": sigma_a, "g": g, "intervals_95": intervals,
                                          "single_share": share}]}


def _drawn(rng, c, truth, errors, g_slope=0.0):
    s0, a0, aw, g = truth
    return [_record(s0 * ci + rng.normal(0, errors[0]), aw + a0 * ci + rng.normal(0, errors[1]),
                    g + g_slope * ci + rng.normal(0, errors[2]), errors) for ci in c]


def test_the_lines_recover_a_known_series_and_their_intervals_hold_95_percent():
    # 2000 series of 4 concentrations drawn about known lines with the errors their intervals state:
    # each interval should hold the truth in 95 % of them (binomial 2-sigma band 94.0-96.0 %)
    rng = np.random.default_rng(7)
    c, truth, errors = np.array([0.25, 0.5, 0.75, 1.0]), (0.5, 0.04, 0.003, 0.55), (0.004, 0.005, 0.004)
    held = {"sigma_s0": 0, "sigma_a0": 0, "water": 0, "g": 0}
    alarms, n = 0, 2000
    for _ in range(n):
        (s,) = fit_series(_drawn(rng, c, truth, errors), c)
        held["sigma_s0"] += s.scattering.slope_interval[0] <= truth[0] <= s.scattering.slope_interval[1]
        held["sigma_a0"] += s.absorption.slope_interval[0] <= truth[1] <= s.absorption.slope_interval[1]
        held["water"] += s.absorption.intercept_interval[0] <= truth[2] <= s.absorption.intercept_interval[1]
        held["g"] += s.g_interval[0] <= truth[3] <= s.g_interval[1]
        alarms += not s.g_constant
    for name, count in held.items():
        # the Birge scaling widens an interval whenever the points scatter more than they say, so it holds
        # at least 95 %; it may not reach 99 %
        assert 0.94 <= count / n <= 0.99, (name, count / n)
    assert 0.04 <= alarms / n <= 0.06  # g truly constant: the 5 % test's false alarms
    changing = [fit_series(_drawn(rng, c, truth, errors, g_slope=0.05), c)[0].g_constant for _ in range(200)]
    assert np.mean(changing) < 0.2  # g rising by 0.05 over the series (12 of its errors): found nearly always


def test_a_series_is_refused_where_it_cannot_be_fitted():
    rec = _record(0.25, 0.02, 0.5, (0.004, 0.005, 0.004))
    with pytest.raises(ValueError, match="at least 3"):
        fit_series([rec, rec, None], [0.5, 1.0, 2.0])
    with pytest.raises(ValueError, match="one per capture"):
        fit_series([rec, rec, rec], [0.5, 1.0])
    with pytest.raises(ValueError, match="1/mm"):
        fit_series([rec, rec, dict(rec, unit="1/px")], [0.5, 1.0, 2.0])
    dense = _record(1.0, 0.08, 0.5, (0.004, 0.005, 0.004), share=0.3)
    (s,) = fit_series([rec, _record(0.5, 0.04, 0.5, (0.004, 0.005, 0.004)), dense], [1.0, 2.0, 4.0])
    assert s.dominated.tolist() == [4.0]  # single scattering holds 30 % of the light there: flagged, still fitted
    assert s.scattering.slope == pytest.approx(0.25, rel=1e-9)


def test_a_preset_diluted_and_analysed_gives_back_its_undiluted_medium(tmp_path, capsys):
    # White Grapefruit Juice at four concentrations, 16 x 12 px RGB captures of the default rig (noise, blur, black
    # level); at c = 12 (sigma_t 6-10 /mm) the light dies within a pixel: too dense to analyse (paper Fig. 21).
    # (At c = 2 blue's beam falls to 1/e within 1.2 px, and its g comes out biased: the g test says NOT constant.)
    concentrations = ["0.5", "0.75", "1", "12"]
    folders = []
    for c in concentrations:
        folders.append(tmp_path / f"juice-{c}")
        assert main(["simulate", "--preset", "White Grapefruit Juice", "--concentration", c, "--size", "16x12",
                     "--seed", "3", "--out", str(folders[-1])]) == 0
    out = tmp_path / "series"
    assert main(["dilution", *map(str, folders), "--concentrations", *concentrations, "--out", str(out)]) == 0
    record = json.loads((out / "dilution.json").read_text())
    assert [c["status"] for c in record["captures"]] == ["analysed"] * 3 + ["refused"]
    assert "too dense" in record["captures"][3]["message"] and not (out / "juice-12").exists()
    juice = preset("White Grapefruit Juice")
    for k, ch in enumerate(record["channels"]):
        sc, ab, g = ch["scattering"], ch["absorption"], ch["g"]
        assert sc["sigma_s0_interval_95"][0] <= juice.sigma_s[k] <= sc["sigma_s0_interval_95"][1], ch["channel"]
        assert ab["sigma_a0_interval_95"][0] <= juice.sigma_a[k] <= ab["sigma_a0_interval_95"][1], ch["channel"]
        assert ab["sigma_a_water_interval_95"][0] <= 0.0 <= ab["sigma_a_water_interval_95"][1]  # simulated without water
        assert g["interval_95"][0] <= juice.g[k] <= g["interval_95"][1] and g["constant"]
        assert ch["undiluted"]["sigma_t"] == pytest.approx(juice.sigma_t[k], rel=0.02)
        shares = ch["points"]["single_share"]
        assert shares[0] > shares[1] > shares[2]  # single scattering's share falls as the medium thickens
        assert ch["single_not_dominant_at"] == [c for c, s in zip([0.5, 0.75, 1.0], shares) if s < 0.5]
    assert "left out" in capsys.readouterr().out
    assert "data:image/png;base64," in (out / "report.html").read_text() and (out / "figures" / "dilution.svg").is_file()
    assert json.loads((out / "juice-0.5" / "result.json").read_text())["channels"][0]["sigma_s"] > 0
    for argv, names in ((["--concentrations", "1", "2"], "one per capture"), (["--concentrations", "1", "2", "0", "4"], "> 0")):
        assert main(["dilution", *map(str, folders), *argv, "--out", str(tmp_path / "o")]) == 2
        assert names in capsys.readouterr().err and not (tmp_path / "o").exists()
