"""``scatterscope calibrate``: a checkerboard seen obliquely by a camera of known homography, found and rectified."""

import tomllib

import imageio.v3 as iio
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from scatterscope.cli import main

COLS, ROWS, SQUARE = 9, 6, 5.0
TRUE = np.array([[6.0, 0.8, 20.0], [-0.5, 5.5, 30.0], [0.0008, 0.0012, 1.0]])  # board mm -> raw px, a tilted camera


def board_image(matrix=TRUE, shape=(240, 320), seed=0):
    """A 16-bit photograph of the board through ``matrix``: 3 x 3 supersampled, defocused 0.7 px, 1 % noise."""
    h, w = shape
    y, x = (np.mgrid[0:h * 3, 0:w * 3] + 0.5) / 3
    p = np.tensordot(np.linalg.inv(matrix), np.stack([x, y, np.ones_like(x)]), axes=1)
    bx, by = p[0] / p[2], p[1] / p[2]
    on = (bx >= 0) & (bx < COLS * SQUARE) & (by >= 0) & (by < ROWS * SQUARE)
    dark = (np.floor(bx / SQUARE) + np.floor(by / SQUARE)) % 2 == 0
    image = np.where(on & dark, 0.1, np.where(on | (np.hypot(bx - 22, by - 15) < 40), 0.9, 0.5))
    image = gaussian_filter(image.reshape(h, 3, w, 3).mean(axis=(1, 3)), 0.7)
    image += np.random.default_rng(seed).normal(0, 0.01, image.shape)
    return np.clip(image * 65535, 0, 65535).astype(np.uint16)


def test_the_homography_puts_the_board_on_its_grid(tmp_path, capsys):
    iio.imwrite(tmp_path / "board.png", board_image())
    out = tmp_path / "rig.toml"
    assert main(["calibrate", str(tmp_path / "board.png"), "--board", f"{COLS}x{ROWS}", "--square-mm", "5",
                 "--pixel-size", "0.25", "--margin-mm", "2", "--out", str(out)]) == 0
    table = tomllib.loads(out.read_text())["camera"]
    assert table["pixel_size_mm"] == 0.25 and table["rectify"]["size"] == [(45 + 4) * 4, (30 + 4) * 4]
    matrix = np.array(table["rectify"]["matrix"])
    # every point of the board, through the true camera and back through the fitted homography, lands on its grid
    # place: the grid is the board in mm, shifted by the margin, at 4 px per mm
    mm = np.stack(np.meshgrid(np.linspace(0, 45, 10), np.linspace(0, 30, 7)), axis=-1).reshape(-1, 2)
    raw = TRUE @ np.vstack([mm.T, np.ones(len(mm))])
    grid = matrix @ raw
    error_mm = np.hypot(*(grid[:2] / grid[2] - ((mm + 2.0) * 4).T)) / 4
    assert error_mm.max() < 0.05  # measured 0.031 mm at the board's corners; a raw px is 0.17 mm here
    printed = capsys.readouterr().out
    assert "40 inner corners" in printed and "px RMS" in printed
    rms = float(out.read_text().split("reprojection error ")[1].split(" px RMS")[0])
    assert rms < 0.3  # the detector's sub-pixel accuracy on a defocused, noisy image
    picture = iio.imread(tmp_path / "rig.png")
    assert picture.ndim == 3 and picture.shape[1] > 320 + 196  # the raw image and the rectified board side by side


def test_calibrate_refuses_with_one_line_and_keeps_what_is_not_its_own(tmp_path, capsys):
    iio.imwrite(tmp_path / "board.png", board_image())
    iio.imwrite(tmp_path / "blank.png", np.full((120, 160), 30000, np.uint16))
    mine = tmp_path / "mine.toml"
    mine.write_text("[camera]\n")
    ok = ["--square-mm", "5", "--pixel-size", "0.25"]
    for argv, names in (([str(tmp_path / "board.png"), "--board", "8x6", *ok, "--out", str(tmp_path / "a.toml")], "a 9x6 one is"),
                        ([str(tmp_path / "blank.png"), "--board", "9x6", *ok, "--out", str(tmp_path / "b.toml")], "no 9x6 checkerboard"),
                        ([str(tmp_path / "board.png"), "--board", "9x6", *ok, "--out", str(mine)], "--force"),
                        ([str(tmp_path / "board.png"), "--board", "9x6", *ok, "--out", str(mine), "--force"], "kept"),
                        ([str(tmp_path / "board.png"), "--board", "9", *ok, "--out", str(tmp_path / "c.toml")], "--board"),
                        ([str(tmp_path / "board.png"), "--board", "9x6", "--square-mm", "0", "--pixel-size", "0.25",
                          "--out", str(tmp_path / "d.toml")], "--square-mm")):
        assert main(["calibrate", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and names in err[0], err
    assert mine.read_text() == "[camera]\n" and sorted(p.name for p in tmp_path.iterdir()) == ["blank.png", "board.png", "mine.toml"]


def test_a_distorting_lens_is_refused_by_its_reprojection_error(tmp_path, capsys):
    # barrel distortion of 12 % at 200 px from the centre: the best homography leaves 0.73 px RMS (1.7 px at worst),
    # against 0.18 px without it and the limit of 0.5
    image = board_image(shape=(240, 320)).astype(float)
    from scipy.ndimage import map_coordinates

    y, x = np.mgrid[0:240, 0:320].astype(float)
    r2 = ((x - 160) ** 2 + (y - 120) ** 2) / 200.0**2
    warped = map_coordinates(image, [120 + (y - 120) * (1 + 0.12 * r2), 160 + (x - 160) * (1 + 0.12 * r2)], order=1, mode="nearest")
    iio.imwrite(tmp_path / "lens.png", warped.astype(np.uint16))
    assert main(["calibrate", str(tmp_path / "lens.png"), "--board", "9x6", "--square-mm", "5", "--pixel-size", "0.25",
                 "--out", str(tmp_path / "rig.toml")]) == 2
    err = capsys.readouterr().err
    assert "reprojection error" in err and "beyond 0.5 px" in err and not (tmp_path / "rig.toml").exists()


@pytest.mark.parametrize("seed", [1, 2])
def test_the_rectified_grid_reads_as_a_capture(tmp_path, seed):
    # the calibration's tables pasted into a capture.toml: the reader takes them as they are
    from scatterscope.capture import read_capture

    iio.imwrite(tmp_path / "board.png", board_image(seed=seed))
    assert main(["calibrate", str(tmp_path / "board.png"), "--board", "9x6", "--square-mm", "5", "--pixel-size", "0.5",
                 "--out", str(tmp_path / "rig.toml")]) == 0
    rectify = tomllib.loads((tmp_path / "rig.toml").read_text())["camera"]["rectify"]
    cap = tmp_path / "cap"
    cap.mkdir()
    for k in range(2):
        iio.imwrite(cap / f"s{k}.png", board_image(seed=seed))
    matrix = ", ".join("[" + ", ".join(repr(v) for v in row) + "]" for row in rectify["matrix"])
    (cap / "capture.toml").write_text(
        'format = "scatterscope-capture/1"\n[camera]\npixel_size_mm = 0.5\n[camera.rectify]\n'
        f"matrix = [{matrix}]\nsize = {rectify['size']}\n[medium]\nregion = [0, 0, 90, 60]\n"
        '[light]\nentry = [[0.0, 10.0], [0.0, 50.0]]\ndirection_deg = 0.0\n[patterns]\nwidth_px = 4\nimages = ["s0.png", "s1.png"]\n')
    grid = read_capture(cap)
    image, _ = grid.read(grid.images[0])
    assert grid.shape == (60, 90) and image.shape == (60, 90, 1)
    # the board's squares on the grid: 10 px each; the centre of the first (dark) and second (light) squares
    assert image[5, 5, 0] < 0.3 * 65535 and image[5, 15, 0] > 0.7 * 65535


def pinhole(centre, focal_px, shape):
    """Board mm -> raw px of a pinhole at ``centre`` (mm: on the board's axes, and its height above it) looking at the
    board's middle, the raw x axis along the board's, principal point at the image's centre."""
    h, w = shape
    c = np.array([centre[0], centre[1], -centre[2]])  # the board's frame: z = x cross y, away from the camera
    forward = np.array([COLS * SQUARE / 2, ROWS * SQUARE / 2, 0.0]) - c
    forward /= np.linalg.norm(forward)
    right = np.array([1.0, 0.0, 0.0]) - forward[0] * forward
    right /= np.linalg.norm(right)
    turn = np.stack([right, np.cross(forward, right), forward])
    lens = np.array([[focal_px, 0.0, w / 2], [0.0, focal_px, h / 2], [0.0, 0.0, 1.0]])
    matrix = lens @ np.column_stack([turn[:, 0], turn[:, 1], -turn @ c])
    return matrix / matrix[2, 2]


@pytest.mark.parametrize("focal", [True, False], ids=["focal-given", "focal-fitted"])
def test_the_pinhole_fit_finds_the_cameras_centre(tmp_path, capsys, focal):
    # a camera 120 mm from the board's middle, tilted 20 deg toward -y; the grid's origin is the board's corner
    centre = (22.5, 15.0 - 120 * np.sin(np.radians(20)), 120 * np.cos(np.radians(20)))
    iio.imwrite(tmp_path / "board.png", board_image(pinhole(centre, 500.0, (240, 320))))
    out = tmp_path / "rig.toml"
    assert main(["calibrate", str(tmp_path / "board.png"), "--board", f"{COLS}x{ROWS}", "--square-mm", "5",
                 "--pixel-size", "0.5", "--out", str(out), *(["--focal-px", "500"] if focal else [])]) == 0
    found = np.array(tomllib.loads(out.read_text())["camera"]["rectify"]["camera_mm"])
    # from the board's middle: the direction within 1.5 deg, the distance within 3 % with the focal length given (the
    # detected corners' errors, up to 0.66 px, put it 0.9 deg and 0.1 % off; the true corners 0.01 deg), 25 % fitted
    offset = found - (22.5, 15.0, 0.0)
    angle = np.degrees(np.arccos(offset @ (np.array(centre) - (22.5, 15.0, 0.0)) / 120.0 / np.linalg.norm(offset)))
    assert angle < 1.5 and abs(np.linalg.norm(offset) / 120 - 1) < (0.03 if focal else 0.25), (angle, offset)
    assert "camera's centre (camera_mm)" in capsys.readouterr().out


def test_a_board_square_to_the_camera_gives_no_pose_without_the_focal_length(tmp_path, capsys):
    iio.imwrite(tmp_path / "board.png", board_image(pinhole((22.5, 15.0, 120.0), 500.0, (240, 320))))
    out = tmp_path / "rig.toml"
    assert main(["calibrate", str(tmp_path / "board.png"), "--board", f"{COLS}x{ROWS}", "--square-mm", "5",
                 "--pixel-size", "0.5", "--out", str(out)]) == 0
    assert "camera_mm" not in tomllib.loads(out.read_text())["camera"]["rectify"]
    assert "pose not found" in capsys.readouterr().out


def test_info_names_the_cameras_centre(tmp_path, capsys):
    centre = (22.5, 15.0 - 120 * np.sin(np.radians(20)), 120 * np.cos(np.radians(20)))
    image = board_image(pinhole(centre, 500.0, (240, 320)))
    iio.imwrite(tmp_path / "board.png", image)
    assert main(["calibrate", str(tmp_path / "board.png"), "--board", f"{COLS}x{ROWS}", "--square-mm", "5",
                 "--pixel-size", "0.5", "--focal-px", "500", "--out", str(tmp_path / "rig.toml")]) == 0
    rectify = tomllib.loads((tmp_path / "rig.toml").read_text())["camera"]["rectify"]
    cap = tmp_path / "cap"
    cap.mkdir()
    for k in range(2):
        iio.imwrite(cap / f"s{k}.png", image)
    matrix = ", ".join("[" + ", ".join(repr(v) for v in row) + "]" for row in rectify["matrix"])
    (cap / "capture.toml").write_text(
        'format = "scatterscope-capture/1"\n[camera]\npixel_size_mm = 0.5\n[camera.rectify]\n'
        f"matrix = [{matrix}]\nsize = {rectify['size']}\ncamera_mm = {rectify['camera_mm']}\n[medium]\n"
        'region = [0, 0, 90, 60]\n[light]\nentry = [[0.0, 10.0], [0.0, 50.0]]\ndirection_deg = 0.0\n[patterns]\n'
        'width_px = 4\nimages = ["s0.png", "s1.png"]\n')
    capsys.readouterr()
    main(["info", str(cap)])
    assert "the camera's centre at {:g}, {:g} mm on the grid".format(*rectify["camera_mm"][:2]) in capsys.readouterr().out
