"""``scatterscope analyze`` of the independent Mitsuba 3 captures, end to end, against their truth.

The targets are the project's (docs/analysis.md): ``sigma_t`` within 1 %,
the albedo within 0.01, ``g`` within 0.02 and ``sigma_s (1 - g)`` within 2 %
of ``truth/truth.json``, and the truth inside every 95 % interval. The captures were rendered by
another renderer (Mitsuba 3's volumetric path tracer) with their own
noise, so none of this repeats the project's own arithmetic. Beside the
shared captures, ``tests/data/mitsuba`` holds renders of the project's own
(``benchmarks/unseen_renders.py``, the same tank and renderer).
"""

import json
from pathlib import Path

import pytest

from scatterscope.analysis import NOISY_MODEL
from scatterscope.cli import main

OUTPUTS = {"result.json", "viewer.h5", "single.tiff", "multiple.tiff", "lightfield.h5", "capture_image.tiff",
           "bounce_1.tiff"}
REPORT = {"report.html", "viewer.html", "figures"}
OWN = Path(__file__).parent / "data" / "mitsuba"


@pytest.mark.parametrize("case", ["milk-a", "milk-b", "milk-sine", "forward"])
def test_analyze_recovers_the_mitsuba_medium(mitsuba, tmp_path, capsys, case):
    folder = OWN / case if (OWN / case).is_dir() else mitsuba / case
    out = tmp_path / case
    report = [] if case == "milk-a" else ["--no-report"]  # the report's own tests are test_report's
    assert main(["analyze", str(folder), *report, "--out", str(out)]) == 0
    written = {p.name for p in out.iterdir()}
    assert OUTPUTS <= written
    assert REPORT <= written if not report else not REPORT & written
    record = json.loads((out / "result.json").read_text())
    truth = json.loads((folder / "truth" / "truth.json").read_text())
    assert record["unit"] == "1/mm" and record["model"] == "slab"
    channel = record["channels"][0]
    want = {"sigma_t": truth["sigma_t_per_mm"], "albedo": truth["albedo"], "g": truth["g"],
            "reduced_sigma_s": truth["sigma_t_per_mm"] * truth["albedo"] * (1.0 - truth["g"])}
    assert channel["sigma_t"] == pytest.approx(want["sigma_t"], rel=0.01)
    assert channel["reduced_sigma_s"] == pytest.approx(want["reduced_sigma_s"], rel=0.02)
    assert channel["albedo"] == pytest.approx(want["albedo"], abs=0.01)
    assert channel["g"] == pytest.approx(want["g"], abs=0.02)
    for name, value in want.items():
        lo, hi = channel["intervals_95"][name]
        assert lo <= value <= hi, f"{case}: the truth {name} = {value} lies outside [{lo}, {hi}]"
    assert channel["at_bound"] == [] and channel["diagnostics"] == []
    # the final model's noise, as a share of J^T J in its noisiest direction (milk-a: 0.02), under NOISY_MODEL
    assert 0.0 < channel["fit"]["noise_share"] < NOISY_MODEL
