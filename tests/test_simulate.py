"""The virtual lab: simulated captures read back, obey linearity, and match the Mitsuba single scattering."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import tifffile

from scatterscope import Medium
from scatterscope.capture import read_capture
from scatterscope.cli import main
from scatterscope.simulate import Rig, default_geometry, simulate

MEDIUM = Medium(0.25, 0.8, 0.3)  # 1/px: the milk-a medium with 0.5 mm pixels
GEO = default_geometry((40, 30))
CLEAN = Rig(projector_black=0.0, blur_px=0.0, bits=32, shot_noise=False, read_noise=0.0)


def rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_default_geometry_lights_the_wall_the_rays_come_from():
    assert default_geometry((80, 60)).entry == ((0.0, 10.0), (0.0, 50.0))
    assert default_geometry((80, 60), 90.0).entry == ((13.0, 0.0), (67.0, 0.0))
    assert default_geometry((80, 60), 180.0).entry[0] == (80.0, 10.0)
    assert default_geometry((80, 60), -90.0).entry[0] == (13.0, 60.0)


@pytest.mark.parametrize("kind, shifts, blur", [("stripes", 8, 0.0), ("stripes", 4, 1.5), ("sine", 3, 0.0), ("sine", 6, 1.0)])
def test_pattern_images_over_a_period_sum_to_the_full_image_times_the_duty_cycle(kind, shifts, blur):
    sim = simulate(MEDIUM, GEO, width=3, shifts=shifts, kind=kind, rig=replace(CLEAN, blur_px=blur))
    full = sim.bounces.sum(axis=0)
    assert rel(sim.clean.sum(axis=0), 0.5 * shifts * full) < 1e-4
    assert rel(sim.full.astype(float), full) < 1e-6  # float32 output, no noise


def test_projector_black_level_mixes_in_the_full_image():
    b = 0.05
    dark = simulate(MEDIUM, GEO, width=4, shifts=4, rig=replace(CLEAN, projector_black=b))
    sharp = simulate(MEDIUM, GEO, width=4, shifts=4, rig=CLEAN)
    # A black stripe lets through b of white: pattern k lights its own stripes fully and those of its
    # complement k + N/2 (lit where k is dark) with b. By superposition of the sharp renders, image k is
    # I_k + b I_(k+N/2), whatever the code does with the full image; the scale is the same in both.
    expect = sharp.clean + b * np.roll(sharp.clean, 2, axis=0)
    assert rel(dark.clean, expect) < 1e-5


def test_blur_washes_out_fine_stripes():
    contrast = []
    for blur in (0.0, 1.0, 3.0):
        sim = simulate(MEDIUM, GEO, width=2, shifts=4, rig=replace(CLEAN, blur_px=blur))
        near = sim.clean[:, 8:22, 1:4]
        contrast.append(((near.max(0) - near.min(0)) / near.max(0)).mean())
    assert contrast[0] > contrast[1] > contrast[2] and contrast[2] < 0.05


def test_noise_has_the_shot_and_read_variance_of_the_rig():
    rig = Rig(projector_black=0.0, blur_px=0.0, bits=16, full_well=20000.0, read_noise=20.0, seed=3)
    sim = simulate(MEDIUM, GEO, width=4, shifts=4, rig=rig)
    clean, raw = sim.clean, np.stack(sim.frames).astype(float) - rig.camera_black  # the pedestal: 4 read-noise sigmas
    assert rig.camera_black == math.ceil(4 * 20.0 * rig.gain)
    bright = clean > 300
    # Var(DN) = gain * signal + (gain * read)^2 + 1/12 of quantisation.
    expect = rig.gain * clean[bright] + (rig.gain * rig.read_noise) ** 2 + 1 / 12
    ratio = ((raw[bright] - clean[bright]) ** 2 / expect).mean()
    assert ratio == pytest.approx(1.0, abs=0.1)  # 2478 pixels: 1 sigma of the mean is 0.03; measured 1.005


def test_seeded_and_reproducible():
    a = simulate(MEDIUM, GEO, width=4, shifts=2, rig=Rig(seed=7))
    b = simulate(MEDIUM, GEO, width=4, shifts=2, rig=Rig(seed=7))
    c = simulate(MEDIUM, GEO, width=4, shifts=2, rig=Rig(seed=8))
    assert all(np.array_equal(x, y) for x, y in zip(a.frames, b.frames))
    assert not np.array_equal(a.frames[0], c.frames[0])


def test_bounces_are_rendered_until_they_converge():
    sim = simulate(MEDIUM, GEO, width=4, shifts=2, rig=CLEAN, tol=1e-5)
    energy = sim.bounces.sum(axis=(1, 2))
    assert energy[-1] <= 1e-5 * energy.sum() and energy[-2] > 1e-5 * energy[:-1].sum()


def test_simulate_then_read_gives_back_stack_geometry_and_truth(tmp_path, capsys):
    out = tmp_path / "sim"
    code = main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30",
                 "--direction", "15", "--camera-black", "100", "--no-noise", "--out", str(out)])
    assert code == 0 and "simulated 8 stripes images" in capsys.readouterr().out
    cap = read_capture(out)
    truth = json.loads((out / "truth" / "truth.json").read_text())
    rig = Rig(camera_black=100, shot_noise=False, read_noise=0.0)
    sim = simulate(MEDIUM, default_geometry((40, 30), 15.0), width=4, shifts=8, rig=rig)
    assert cap.geometry == sim.geometry and cap.unit == "1/mm" and cap.camera_black == 100
    assert cap.dtype == np.uint16 and cap.width_px == 4 and len(cap.images) == 8
    stack = cap.stack()[..., 0]
    assert np.abs(stack - sim.clean).max() <= 0.5 + 1e-3  # within quantisation
    np.testing.assert_allclose(tifffile.imread(out / "truth" / "single.tiff"), sim.single, rtol=1e-6)
    parts = [tifffile.imread(out / "truth" / f"{n}.tiff") for n in ("single", "multiple", "all")]
    np.testing.assert_allclose(parts[0] + parts[1], parts[2], rtol=1e-5, atol=1e-3)
    assert truth["sigma_t"] == pytest.approx(0.5) and truth["sigma_t_per_px"] == pytest.approx(0.25)
    assert truth["scale_dn_per_unit_light"] == pytest.approx(sim.scale)
    assert main(["info", str(out)]) == 0


def test_saturation_is_written_and_masked(tmp_path, capsys):
    out = tmp_path / "hot"
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30",
                 "--peak", "3", "--bits", "8", "--out", str(out)]) == 0
    cap = read_capture(out)
    assert cap.saturation == 255
    ext = cap.extrema()
    assert ext.saturated.any() and np.isnan(ext.max[ext.saturated]).all()
    main(["info", str(out)])
    assert "saturated; they are masked" in capsys.readouterr().out


def test_simulate_refuses_bad_rig_and_existing_output(tmp_path, capsys):
    base = ["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "20x20", "--out", str(tmp_path / "x")]
    assert main(base + ["--projector-black", "1.2"]) == 2
    assert "projector_black" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert main(base + ["--width", "-2"]) == 2
    assert main(base) == 0 and main(base) == 2 and "--force" in capsys.readouterr().err


def test_plane_single_scattering_matches_mitsuba_up_to_the_sheet_constant(mitsuba, tmp_path, capsys):
    out = tmp_path / "like"
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--like", str(mitsuba / "milk-a"),
                 "--no-noise", "--bits", "32", "--projector-black", "0", "--blur", "0", "--out", str(out)]) == 0
    scale = json.loads((out / "truth" / "truth.json").read_text())["scale_dn_per_unit_light"]
    ours = tifffile.imread(out / "truth" / "single.tiff") / scale
    theirs = tifffile.imread(mitsuba / "milk-a" / "truth" / "single.tiff")
    band = (slice(10, 50), slice(0, 16))  # lit rows, densely sampled columns
    const = (theirs[band] * ours[band]).sum() / (ours[band] ** 2).sum()
    # A 1 mm sheet at 1.5-2.5 mm in a 4 mm tank: the light scattered at height z climbs H - z to the
    # camera, so the 3-D render is the plane model times int exp(-sigma_t (H - z)) dz / pixel size.
    sigma_t, depth = 0.5, 4.0
    predicted = (math.exp(-sigma_t * (depth - 2.5)) - math.exp(-sigma_t * (depth - 1.5))) / sigma_t / 0.5
    assert const == pytest.approx(predicted, rel=0.005)  # measured 0.7453 against 0.7434
    assert rel(const * ours[band], theirs[band]) < 0.03  # measured 0.021: the render's own noise
