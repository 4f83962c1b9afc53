"""Binning before the analysis (``Capture.binned``, ``analyze(binning=)``): what a binned capture reads, where its
blocks lie, the factor ``analyze`` chooses, and estimates that agree with the unbinned analysis in the capture's unit."""

import json
from dataclasses import replace

import numpy as np
import pytest

from scatterscope import analyze
from scatterscope.analysis import ANALYSIS_PIXELS, analysis_binning
from scatterscope.capture import read_capture
from scatterscope.cli import main
from scatterscope.geometry import Geometry
from scatterscope.limits import LIMITS, LimitError

MEDIUM = ["--sigma-t", "0.3", "--albedo", "0.8", "--g", "0.3"]


def simulated(folder, *extra):
    assert main(["simulate", *MEDIUM, "--size", "48x36", "--width", "4", "--shifts", "8", "--seed", "3", *extra,
                 "--out", str(folder)]) == 0
    return read_capture(folder)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """A noisy 16-bit plane-model capture of 48 x 36 px, with a pixel size (0.5 mm) and without one."""
    root = tmp_path_factory.mktemp("binning")
    return simulated(root / "mm"), simulated(root / "px", "--pixel-size", "0")


def test_a_binned_capture_reads_the_mean_of_each_block_from_the_entrys_wall(captures, tmp_path):
    cap = captures[0]
    binned = cap.binned(5)  # 48 x 36 -> 9 x 7 blocks; the entry is on the left wall, so columns 45-47 go
    assert binned.window == (0, 0, 45, 35) and binned.shape == (7, 9) and binned.geometry.region == (0, 0, 9, 7)
    assert binned.width_px == pytest.approx(0.8) and binned.pixel_size_mm == pytest.approx(2.5)
    with pytest.raises(ValueError, match="binned from"):  # its geometry is not its images'
        binned.description()
    (ax, ay), (bx, by) = cap.geometry.entry
    assert binned.geometry.entry == ((ax / 5, ay / 5), (bx / 5, by / 5))
    for path in (cap.images[0], cap.images[3]):
        image, _ = cap.read(path)
        want = image[:35, :45].reshape(7, 5, 9, 5, 1).mean(axis=(1, 3))
        np.testing.assert_allclose(binned.read(path)[0], want, rtol=1e-6)
    # an entry on the right wall keeps its wall: the blocks start there, the first columns go
    right = cap.geometry
    mirrored = replace(cap, geometry=Geometry(right.region, ((48.0, ay), (48.0, by)), 180.0, right.shape))
    assert mirrored.binned(5).window[::2] == (3, 48) and mirrored.binned(5).geometry.entry[0][0] == pytest.approx(9.0)


def test_a_block_with_a_saturated_pixel_is_saturated(captures, tmp_path):
    cap = captures[0]
    clipped = replace(cap, saturation=float(np.nanmax(cap.read(cap.images[0])[0])) + cap.camera_black)
    image, saturated = clipped.read(clipped.images[0])
    hot = np.argwhere(saturated[:35, :45, 0])
    assert len(hot) >= 1
    binned, blocked = clipped.binned(5).read(clipped.images[0])
    i, j = hot[0] // 5
    assert blocked[i, j, 0] and np.isnan(binned[i, j, 0]) and blocked.sum() == len({tuple(v) for v in hot // 5})


def test_the_chosen_factor_bins_a_large_region_while_its_stripes_stay_2_px_wide(captures):
    cap = captures[0]
    assert analysis_binning(cap) == 1  # 48 x 36 fits
    big = replace(cap, geometry=Geometry((0, 0, 512, 512), ((0.0, 100.0), (0.0, 400.0))), shape=(512, 512), width_px=40.0)
    factor = analysis_binning(big)
    assert (512 // factor) ** 2 <= ANALYSIS_PIXELS < (512 // (factor - 1)) ** 2
    assert analysis_binning(replace(big, width_px=4.0)) == 2  # stripes of 2 px after it
    # unless that leaves more than the limit: 4096 x 3000 with 4-px stripes is binned to 320 x 240 or fewer
    camera = replace(big, geometry=Geometry((0, 0, 4096, 3000), ((0.0, 100.0), (0.0, 2900.0))), shape=(3000, 4096), width_px=4.0)
    factor = analysis_binning(camera)
    assert (4096 // factor) * (3000 // factor) <= LIMITS["analysis_pixels"] < (4096 // (factor - 1)) * (3000 // (factor - 1))


@pytest.fixture(scope="module")
def analysed(captures):
    """``analyze`` of a capture (0: per mm, 1: per px) at a binning, each made once for the module."""
    made = {}

    def get(which, binning):
        if (which, binning) not in made:
            made[which, binning] = analyze(captures[which], binning=binning, strict=False)
        return made[which, binning]

    return get


@pytest.mark.parametrize("which", [0, 1], ids=["1/mm", "1/px"])
def test_binning_by_2_agrees_with_the_full_grid_in_the_captures_unit(analysed, tmp_path, which):
    full, binned = analysed(which, 1), analysed(which, 2)
    assert binned.capture.shape == (18, 24) and binned.pixel_size == 2 * full.pixel_size
    f, b = full.channels[0].estimate, binned.channels[0].estimate
    truth = {"sigma_t": 0.3, "sigma_s": 0.24, "g": 0.3}  # per mm, or per camera px without a pixel size
    for name in ("sigma_t", "sigma_s", "g"):
        (lo, hi), (flo, fhi) = b.interval(name), f.interval(name)
        # the binned grid has 0.3 extinctions per px, where the plane solver's discretisation biases sigma_s by -0.45 %
        # (6 seeds: -0.2 to -1.1 %, against +0.0 % unbinned): the truth within the interval and 1 % of it
        assert abs(getattr(b, name) - truth[name]) <= (hi - lo) / 2 + 0.01 * truth[name], (name, (lo, hi))
        # and the two analyses agree within their intervals
        assert abs(getattr(b, name) - getattr(f, name)) <= (hi - lo) / 2 + (fhi - flo) / 2, (name, (lo, hi), (flo, fhi))
    record = binned.save(tmp_path / "an", report=False)
    assert record["grid"] == {"binning": 2, "pixel_size": 2 * full.pixel_size, "window": [0, 0, 48, 36], "medium_shape": [36, 48],
                              "stripe_width_px": 2.0}
    assert json.loads((tmp_path / "an" / "result.json").read_text())["geometry"]["shape"] == [18, 24]


def test_stripes_binned_under_2_px_are_named_in_every_channels_diagnostics(analysed):
    # 4-px stripes become 1.3 px
    assert analysed(0, 3).channels[0].diagnostics[0].startswith("binned by 3, the stripes are 1.3 px wide")
    assert not any("binned" in d for d in analysed(0, 2).channels[0].diagnostics)


def test_a_region_beyond_the_limit_after_binning_is_refused_before_it_is_read(captures, tmp_path, capsys, monkeypatch):
    cap = captures[0]
    monkeypatch.setitem(LIMITS, "analysis_pixels", 500)  # 48 x 36 = 1728 px; binned by 2, 432
    with pytest.raises(LimitError, match="after binning by 1 \\(--binning\\)"):
        analyze(cap, binning=1)

    class Started(Exception):
        pass

    def started(fraction, message):
        raise Started(message)

    with pytest.raises(Started, match="separating"):  # binned by 2 it passes the check and begins
        analyze(cap, binning=2, progress=started)
    assert main(["analyze", str(cap.folder), "--binning", "1", "--out", str(tmp_path / "an")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--binning" in err[0] and not (tmp_path / "an").exists()
