"""``scatterscope init``: the geometry of simulated captures found from their images alone, and a whole rig's path
(an oblique camera, a checkerboard, calibrate, init, analyze) against the straight capture's analysis."""

import json
import shutil
import tomllib

import imageio.v3 as iio
import numpy as np
import pytest
import tifffile
from scipy.ndimage import gaussian_filter

from scatterscope.cli import main

MEDIUM = ["--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3"]


def images_only(cap, to):
    """A folder with ``cap``'s images and nothing else: what a camera leaves."""
    to.mkdir()
    for path in cap.glob("*.tiff"):
        shutil.copy(path, to / path.name)
    return to


@pytest.mark.parametrize("direction, extra", [(0, []), (20, []), (30, []), (-15, ["--width", "3", "--shifts", "4"]),
                                              (100, ["--kind", "sine", "--shifts", "4"])])
def test_init_finds_the_entry_direction_and_stripes_of_a_simulated_capture(tmp_path, capsys, direction, extra):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "40x30", "--direction", str(direction), *extra, "--out", str(cap)]) == 0
    truth = tomllib.loads((cap / "capture.toml").read_text())
    folder = images_only(cap, tmp_path / "lab")
    stem = "sine" if "sine" in extra else "stripe"
    assert main(["init", str(folder), "--images", f"{stem}_*.tiff", "--full", "full.tiff", "--pixel-size", "0.5"]) == 0
    found = tomllib.loads((folder / "capture.toml").read_text())
    # the targets: entry within 0.3 px, direction within 0.3 deg (found 0.05, 0.18, 0.01, 0.16, 0.13 at 0, 20,
    # 30, -15, 100; the fundamental's slope alone, pulled by multiple scattering's lagging stripes, gave 0.41 at 20 and
    # 0.34 at 30), width within 2 %
    np.testing.assert_allclose(found["light"]["entry"], truth["light"]["entry"], atol=0.3)
    assert found["light"]["direction_deg"] == pytest.approx(direction, abs=0.3)
    assert found["patterns"]["width_px"] == pytest.approx(truth["patterns"]["width_px"], rel=0.02)
    assert found["patterns"]["kind"] == truth["patterns"]["kind"] and found["patterns"]["images"] == truth["patterns"]["images"]
    assert "+-" in capsys.readouterr().out and (folder / "init_preview.png").is_file()


def test_init_finds_the_lit_span_and_width_of_a_blurred_capture(tmp_path):
    # a blur of 0.5 px (a camera's optics, a rectification's resampling), each pixel the mean of its blurred square:
    # the threshold's first lit pixel along the wall is then a partly lit one, whose neighbour still rises (the level
    # carried back from them put the span's end 0.36 px out), and the blur cuts the stripes at the span's ends
    # unevenly (fitted there too, the width came out 1.3 % wide, 4.05 px). Found now: 0.02 px, 3.999 px.
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "40x30", "--out", str(cap)]) == 0
    truth = tomllib.loads((cap / "capture.toml").read_text())
    black = truth["camera"]["black_level"]
    folder = tmp_path / "lab"
    folder.mkdir()
    for path in cap.glob("*.tiff"):
        light = np.repeat(np.repeat(tifffile.imread(path).astype(float) - black, 4, axis=0), 4, axis=1)
        light = gaussian_filter(light, 4 * 0.5, mode="constant").reshape(30, 4, 40, 4).mean(axis=(1, 3))
        tifffile.imwrite(folder / path.name, np.clip(np.rint(light + black), 0, 65535).astype(np.uint16))
    assert main(["init", str(folder), "--images", "stripe_*.tiff", "--full", "full.tiff", "--pixel-size", "0.5",
                 "--black-level", str(black)]) == 0
    found = tomllib.loads((folder / "capture.toml").read_text())
    entry, true_entry = np.array(found["light"]["entry"]), np.array(truth["light"]["entry"])
    np.testing.assert_allclose(entry[:, 1], true_entry[:, 1], atol=0.1)  # along the wall
    np.testing.assert_allclose(entry[:, 0], true_entry[:, 0], atol=0.3)  # across it the blur hides the wall's pixel
    assert found["patterns"]["width_px"] == pytest.approx(truth["patterns"]["width_px"], rel=0.005)


def test_init_puts_shuffled_names_in_shift_order(tmp_path):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "40x30", "--shifts", "4", "--out", str(cap)]) == 0
    folder = tmp_path / "lab"
    folder.mkdir()
    for k, name in enumerate(["c", "a", "d", "b"]):  # stripe_00 is "c.tiff", stripe_01 "a.tiff", ...
        shutil.copy(cap / f"stripe_{k:02d}.tiff", folder / f"{name}.tiff")
    assert main(["init", str(folder), "--images", "*.tiff", "--pixel-size", "0.5"]) == 0
    assert tomllib.loads((folder / "capture.toml").read_text())["patterns"]["images"] == ["c.tiff", "a.tiff", "d.tiff", "b.tiff"]


def test_init_refuses_with_one_line_and_writes_nothing(tmp_path, capsys):
    cap = tmp_path / "cap"
    assert main(["simulate", *MEDIUM, "--size", "40x30", "--out", str(cap)]) == 0
    blank, washed, mixed, mine = (images_only(cap, tmp_path / n) for n in ("blank", "washed", "mixed", "mine"))
    for path in blank.glob("stripe_*.tiff"):
        tifffile.imwrite(path, np.full((30, 40), 500, np.uint16))
    for path in washed.glob("stripe_*.tiff"):  # a room light 30 times the beam: the stripes' contrast is gone
        tifffile.imwrite(path, (tifffile.imread(path).astype(float) * 0.02 + 30000).astype(np.uint16))
    tifffile.imwrite(mixed / "stripe_03.tiff", tifffile.imread(mixed / "stripe_03.tiff")[:, :30])
    (mine / "capture.toml").write_text("# my own\n")
    for folder, argv, names in ((blank, [], "no beam found"), (washed, [], "not resolved at the entry: contrast"),
                                (mixed, [], "stripe_03.tiff"), (mine, [], "--force"), (mine, ["--force"], "kept"),
                                (blank, ["--images", "none_*.png"], "matches 0"),
                                (blank, ["--dark", "full.tiff", "--black-level", "3"], "not both")):
        images = [] if "--images" in argv else ["--images", "stripe_*.tiff"]
        assert main(["init", str(folder), *images, *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and names in err[0] and "Traceback" not in err[0], err
    assert (mine / "capture.toml").read_text() == "# my own\n"
    for folder in (blank, washed, mixed):
        assert not (folder / "capture.toml").exists() and not list(folder.glob(".init-*"))


# the rig: a camera whose homography takes raw pixels to the 32 x 24 grid of 0.5-mm pixels, rotated, foreshortened
# and in perspective, at about 2.5 raw px per grid px; raw frames 100 x 84
CAMERA = np.array([[0.38, 0.05, -4.0], [-0.03, 0.42, -3.0], [0.0004, 0.0006, 1.0]])


def _through_camera(grid_image, shape=(84, 100)):
    """What the camera records of an image on the grid, each grid pixel covering its square: every raw pixel the
    mean of the grid over its footprint (3 x 3 points), dark beyond the grid."""
    y, x = (np.mgrid[0:shape[0] * 3, 0:shape[1] * 3] + 0.5) / 3
    p = np.tensordot(CAMERA, np.stack([x, y, np.ones_like(x)]), axes=1)
    gx, gy = np.floor(p[0] / p[2]).astype(int), np.floor(p[1] / p[2]).astype(int)
    inside = (gx >= 0) & (gx < grid_image.shape[1]) & (gy >= 0) & (gy < grid_image.shape[0])
    seen = np.where(inside, grid_image[np.clip(gy, 0, grid_image.shape[0] - 1), np.clip(gx, 0, grid_image.shape[1] - 1)], 0.0)
    return seen.reshape(shape[0], 3, shape[1], 3).mean(axis=(1, 3))


def _board(shape=(84, 100)):
    """A checkerboard of 8 x 6 squares of 2 mm lying over the grid (its outer corner at the grid's origin), seen by
    the camera: 3 x 3 supersampled, defocused, 16-bit."""
    y, x = (np.mgrid[0:shape[0] * 3, 0:shape[1] * 3] + 0.5) / 3
    p = np.tensordot(CAMERA, np.stack([x, y, np.ones_like(x)]), axes=1)
    mm_x, mm_y = 0.5 * p[0] / p[2], 0.5 * p[1] / p[2]
    on = (mm_x >= 0) & (mm_x < 16) & (mm_y >= 0) & (mm_y < 12)
    dark = (np.floor(mm_x / 2) + np.floor(mm_y / 2)) % 2 == 0
    image = np.where(on & dark, 0.1, np.where(on, 0.9, 0.55))
    image = gaussian_filter(image.reshape(shape[0], 3, shape[1], 3).mean(axis=(1, 3)), 0.6)
    return np.clip(image * 65535, 0, 65535).astype(np.uint16)


@pytest.mark.parametrize("margin", [0, 1], ids=["board-is-grid", "1-mm-margin"])
def test_an_oblique_camera_calibrated_and_initialised_gives_the_straight_capture_s_medium(tmp_path, capsys, margin):
    # with a margin the grid reaches beyond the tank (2 px of 0.5 mm a side): the board's outline is the region
    straight = tmp_path / "straight"
    assert main(["simulate", *MEDIUM, "--size", "32x24", "--seed", "5", "--out", str(straight)]) == 0
    truth = tomllib.loads((straight / "capture.toml").read_text())
    black = truth["camera"]["black_level"]
    lab = tmp_path / "lab"
    lab.mkdir()
    iio.imwrite(lab / "board.png", _board())
    for path in sorted(straight.glob("*.tiff")):  # 16-bit PNG as the camera writes them, its black level kept
        raw = _through_camera(tifffile.imread(path).astype(float) - black) + black
        iio.imwrite(lab / f"cam_{path.stem}.png", np.clip(np.rint(raw), 0, 65535).astype(np.uint16))
    assert main(["calibrate", str(lab / "board.png"), "--board", "8x6", "--square-mm", "2", "--pixel-size", "0.5",
                 "--margin-mm", str(margin), "--out", str(tmp_path / "rig.toml")]) == 0
    calibrated = tomllib.loads((tmp_path / "rig.toml").read_text())
    rectify, shift = calibrated["camera"]["rectify"], 2 * margin
    assert rectify["size"] == [32 + 2 * shift, 24 + 2 * shift]
    assert calibrated["medium"]["region"] == [shift, shift, 32 + shift, 24 + shift]
    grid = np.array(rectify["matrix"]) @ np.array([[10.5, 20.5, 1.0], [70.5, 60.5, 1.0]]).T
    np.testing.assert_allclose((grid[:2] / grid[2]).T, [(CAMERA @ [x, y, 1])[:2] / (CAMERA @ [x, y, 1])[2] + shift
                                                         for x, y in ((10.5, 20.5), (70.5, 60.5))], atol=0.2)
    assert main(["init", str(lab), "--images", "cam_stripe_*.png", "--full", "cam_full.png", "--rectify",
                 str(tmp_path / "rig.toml"), "--black-level", str(black), "--projector-black", "0.01"]) == 0
    found = tomllib.loads((lab / "capture.toml").read_text())
    assert found["medium"]["region"] == [shift, shift, 32 + shift, 24 + shift]
    np.testing.assert_allclose(found["light"]["entry"], np.array(truth["light"]["entry"]) + shift, atol=0.5)
    # the 0.3 deg: found 0.13, 0.05, 0.08 for the noise of seeds 5-7 (the true direction on the rectified grid
    # 0.02); by the third harmonic alone, which the resampling's blur leaves weak on so small a grid, 0.36, -0.72, 0.09
    assert found["light"]["direction_deg"] == pytest.approx(0.0, abs=0.3)
    assert found["patterns"]["width_px"] == pytest.approx(4.0, rel=0.02)
    for folder, out in ((straight, tmp_path / "a1"), (lab, tmp_path / "a2")):
        assert main(["analyze", str(folder), "--no-report", "--out", str(out)]) == 0
    one, two = (json.loads((tmp_path / a / "result.json").read_text())["channels"][0] for a in ("a1", "a2"))
    for name in ("sigma_t", "albedo", "g"):  # the two agree within their 95 % intervals combined
        half = [(ch["intervals_95"][name][1] - ch["intervals_95"][name][0]) / 2 for ch in (one, two)]
        assert abs(one[name] - two[name]) <= np.hypot(*half), (name, one[name], two[name], half)
    capsys.readouterr()
