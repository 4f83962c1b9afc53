"""The camera's corrections of capture-format.md: dark frames, a flat field, the response, and rectification onto
the medium grid; each against the clean capture it was made from, and each refusal."""

import tomllib

import numpy as np
import pytest
import tifffile

from scatterscope.capture import CaptureError, read_capture, write_capture
from scatterscope.cli import main
from scatterscope.separate import separate
from scatterscope.store import write_toml


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A noise-free float capture of 24 x 18 px (plane model) and its images, black level 0."""
    folder = tmp_path_factory.mktemp("clean") / "cap"
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "24x18", "--no-noise",
                 "--bits", "32", "--blur", "0", "--out", str(folder)]) == 0
    cap = read_capture(folder)
    return cap, {p: tifffile.imread(p) for p in cap.named_images()}


def variant(tmp_path, clean, images, camera, extra=None):
    """``clean``'s capture with other ``images`` (by name) and extra ``[camera]`` keys, and any ``extra`` files."""
    cap, _ = clean
    folder = tmp_path / "cap"
    folder.mkdir(parents=True)
    for path, image in images.items():
        tifffile.imwrite(folder / path.name, np.asarray(image, np.float32))
    for name, image in (extra or {}).items():
        tifffile.imwrite(folder / name, np.asarray(image, np.float32))
    description = {"format": "scatterscope-capture/1", **cap.description()}
    base = {k: v for k, v in description["camera"].items() if k != "black_level" or "dark" not in camera}
    description["camera"] = {**base, **camera}
    write_toml(folder / "capture.toml", description)
    return folder


def frames(folder):
    return np.stack([image for _, image, _ in read_capture(folder).frames()])


def test_dark_frames_and_a_flat_field_give_back_the_clean_images(tmp_path, clean):
    cap, images = clean
    y, x = np.mgrid[0:18, 0:24]
    room = 0.02 * (1 + x / 24 + 0.5 * y / 18) * images[cap.images[0]].max()  # room light, uneven
    vignetting = 1.0 - 0.3 * ((x - 12) ** 2 + (y - 9) ** 2) / 225.0
    seen = {p: im * vignetting + room for p, im in images.items()}
    darks = {"dark_00.tiff": room * 0.9, "dark_01.tiff": room * 1.1}  # their mean is the room light
    flat = 5000.0 * vignetting + room  # a white target, the room light on it too
    folder = variant(tmp_path, clean, seen, {"dark": list(darks), "flat": "flat.tiff"}, {**darks, "flat.tiff": flat})
    ratio = frames(folder) / frames(cap.folder)
    beam = cap.geometry.beam_mask()
    # divided by the flat normalised to mean 1: the clean images times the vignetting's mean, everywhere
    np.testing.assert_allclose(ratio[:, beam], vignetting.mean(), rtol=1e-5)
    kept = read_capture(folder)
    assert kept.dark == tuple(folder / n for n in darks) and kept.flat == folder / "flat.tiff"
    with pytest.raises(CaptureError, match="camera.flat: .* zero or negative"):  # a flat darker than the room
        read_capture(variant(tmp_path / "b", clean, seen, {"dark": list(darks), "flat": "flat.tiff"},
                             {**darks, "flat.tiff": room * 0.5})).read(cap.images[0])


def test_srgb_and_gamma_responses_are_linearised(tmp_path, clean):
    cap, images = clean
    top = max(im.max() for im in images.values())
    light = {p: 0.9 * im / top for p, im in images.items()}  # in [0, 0.9]: nothing at the saturation value
    srgb = {p: np.rint(255 * np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)).astype(np.uint8)
            for p, v in light.items()}
    gamma = {p: np.rint(65535 * v ** (1 / 2.2)).astype(np.uint16) for p, v in light.items()}
    for name, encoded, response, step in (("s", srgb, "srgb", 1 / 255), ("g", gamma, 2.2, 1 / 65535)):
        folder = tmp_path / name
        folder.mkdir()
        for path, image in encoded.items():
            tifffile.imwrite(folder / path.name, image)
        description = {"format": "scatterscope-capture/1", **cap.description()}
        description["camera"] = {**description["camera"], "response": response}
        write_toml(folder / "capture.toml", description)
        got = frames(folder)[..., 0]
        want = np.stack([light[p] for p in cap.images])
        # within half an encoding step, carried through the transfer function's slope (steepest near white)
        slope = 2.4 if response == "srgb" else 2.2
        assert np.abs(got - want).max() <= 0.5 * step * slope * 1.01 + 1e-7, name
        assert read_capture(folder).response == response


def test_rectification_puts_each_raw_pixel_where_the_homography_says(tmp_path, clean):
    cap, images = clean
    # the camera sees the 24 x 18 grid obliquely: a 40 x 32 raw frame, grid = H (raw)
    matrix = np.array([[0.55, 0.04, 1.0], [-0.03, 0.6, 0.5], [0.004, 0.002, 1.0]])
    raw = np.zeros((32, 40), np.float32)
    raw[20, 25] = 1000.0
    folder = tmp_path / "oblique"
    folder.mkdir()
    for path in images:
        tifffile.imwrite(folder / path.name, raw)
    description = {"format": "scatterscope-capture/1", **cap.description()}
    description["camera"] = {**description["camera"], "rectify": {"matrix": matrix.tolist(), "size": [24, 18]}}
    write_toml(folder / "capture.toml", description)
    rect = read_capture(folder)
    assert rect.shape == (18, 24) and rect.raw_shape == (32, 40)
    image, _ = rect.read(rect.images[0])
    assert image.shape == (18, 24, 1)
    gx, gy, gw = matrix @ [25.5, 20.5, 1.0]  # the raw pixel's centre on the grid
    peak = np.unravel_index(np.nanargmax(image[..., 0]), image.shape[:2])
    assert abs(peak[1] + 0.5 - gx / gw) <= 0.5 and abs(peak[0] + 0.5 - gy / gw) <= 0.5
    # what the raw frame does not see is NaN, never zero
    corner = np.linalg.inv(matrix) @ [23.5, 17.5, 1.0]
    seen = 0 <= corner[0] / corner[2] < 40 and 0 <= corner[1] / corner[2] < 32
    assert seen == np.isfinite(image[17, 23, 0])
    assert tomllib.loads((folder / "capture.toml").read_text())["camera"]["rectify"]["size"] == [24, 18]
    out = tmp_path / "again"
    out.mkdir()
    write_capture(out, rect, {p: raw for p in rect.named_images()})  # written back as it was read
    assert read_capture(out).rectify == rect.rectify


def test_a_rectified_capture_separates_as_the_straight_one(tmp_path, clean):
    cap, images = clean
    # raw frames made from the clean grid at twice its resolution through a known homography
    from scipy.ndimage import map_coordinates

    matrix = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])  # 2 raw px per grid px
    y, x = np.mgrid[0:36, 0:48] + 0.5
    points = np.stack([0.5 * y - 0.5, 0.5 * x - 0.5])
    folder = tmp_path / "twice"
    folder.mkdir()
    for path, image in images.items():
        tifffile.imwrite(folder / path.name, map_coordinates(image, points, order=0, mode="nearest").astype(np.float32))
    description = {"format": "scatterscope-capture/1", **cap.description()}
    description["camera"] = {**description["camera"], "rectify": {"matrix": matrix.tolist(), "size": [24, 18]}}
    write_toml(folder / "capture.toml", description)
    rect = read_capture(folder)
    straight = separate((im for _, im, _ in cap.frames()), cap.patterns(), cap.geometry)
    oblique = separate((im for _, im, _ in rect.frames()), rect.patterns(), rect.geometry)
    beam = cap.geometry.beam_mask()
    # nearest-neighbour doubling, then bilinear back at the grid centres: the same values exactly
    np.testing.assert_allclose(oblique.single[beam], straight.single[beam], rtol=1e-5)
    np.testing.assert_allclose(oblique.multiple[beam], straight.multiple[beam], rtol=1e-5)


@pytest.mark.parametrize("camera, extra, key, message", [
    ({"dark": ["d.tiff"], "black_level": 0.0}, {"d.tiff": np.zeros((18, 24))}, "camera.dark", "not both"),
    ({"dark": ["d.tiff"]}, {"d.tiff": np.zeros((10, 24))}, "camera.dark", "the images are 24 x 18"),
    ({"flat": "f.tiff"}, {"f.tiff": np.ones((18, 20))}, "camera.flat", "the images are 24 x 18"),
    ({"dark": ["missing.tiff"]}, {}, "camera.dark", "missing image"),
    ({"response": "log"}, {}, "camera.response", "positive number"),
    ({"response": -2.2}, {}, "camera.response", "positive number"),
    ({"response": "srgb"}, {}, "camera.response", "8-bit"),
    ({"rectify": {"matrix": [[1, 0], [0, 1]], "size": [24, 18]}}, {}, "camera.rectify.matrix", "3 x 3"),
    ({"rectify": {"matrix": [[1, 2, 0], [2, 4, 0], [0, 0, 1]], "size": [24, 18]}}, {}, "camera.rectify.matrix", "singular"),
    ({"rectify": {"matrix": [[1, 0, 0], [0, 1, 0], [0.1, 0, 1]], "size": [24, 18]}}, {}, "camera.rectify.matrix", "behind"),
    ({"rectify": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "size": [24, 0]}}, {}, "camera.rectify.size", "positive"),
    ({"rectify": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "size": [24, 18], "order": 1}}, {},
     "camera.rectify.order", "unknown key"),
    ({"rectify": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "size": [24, 18], "camera_mm": [5, 5, -100]}}, {},
     "camera.rectify.camera_mm", "above the board > 0"),
])
def test_corrections_refused_with_the_key(tmp_path, clean, camera, extra, key, message):
    cap, images = clean
    folder = variant(tmp_path, clean, images, camera, extra)
    with pytest.raises(CaptureError) as err:
        read_capture(folder)
    assert f"{key}:" in str(err.value) and message in str(err.value) and str(folder) in str(err.value)  # file and key


@pytest.mark.parametrize("precision", ["half", "float"])
def test_openexr_images_read_as_the_float_tiffs_they_hold(tmp_path, clean, precision):
    import OpenEXR

    cap, images = clean
    folder = tmp_path / "exr"
    folder.mkdir()
    kind = np.float16 if precision == "half" else np.float32
    for path, image in images.items():
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                          {"Y": image.astype(kind)}) as f:
            f.write(str(folder / f"{path.stem}.exr"))
    description = {"format": "scatterscope-capture/1", **cap.description()}
    description["patterns"] = {**description["patterns"], "images": [f"{p.stem}.exr" for p in cap.images],
                               "full": f"{cap.full.stem}.exr"}
    write_toml(folder / "capture.toml", description)
    got, want = frames(folder), frames(cap.folder)
    # float: exact; half: within its 11-bit significand
    np.testing.assert_allclose(got, want, rtol=0 if precision == "float" else 2.0**-11, atol=0)
    rgb = tmp_path / "two.exr"
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.zeros((4, 4), np.float32), "A": np.ones((4, 4), np.float32)}) as f:
        f.write(str(rgb))
    from scatterscope.capture._images import probe

    with pytest.raises(CaptureError, match="OpenEXR channels"):
        probe(rgb, "patterns.images")


def test_the_resampling_matches_scipy_and_the_table_the_formula():
    """``Rectify.resample`` (OpenCV's warp) against ``resample_reference`` (SciPy's map_coordinates): a tilted,
    rotated homography whose grid runs past the raw frame, a shift by whole pixels, a grid coarser than the raw
    pixels (each grid pixel the mean of 3 x 3 points), one, two and three channels, saturated pixels; and the
    linearising table of integer images against the formula on every value."""
    from scatterscope.capture._corrections import Rectify, _formula, linearise

    rng = np.random.default_rng(4)
    image = rng.uniform(0.0, 1000.0, (37, 53, 2)).astype(np.float32)
    image[rng.random(image.shape) < 0.02] = np.nan  # saturated
    a = np.radians(7.0)
    for matrix, size, samples in (
            (np.array([[np.cos(a), -np.sin(a), 4.0], [np.sin(a), np.cos(a), -3.0], [2e-3, -1e-3, 1.0]]), (60, 40), 1),
            (np.array([[1.0, 0.0, -2.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]]), (60, 40), 1),  # whole pixels: weights 0
            (np.array([[0.4, 0.1, 1.0], [-0.1, 0.4, 6.0], [1e-3, 0.0, 1.0]]), (24, 20), 3)):  # raw px finer: by area
        rect = Rectify(tuple(map(tuple, matrix)), size)
        assert rect.samples == samples
        for planes in (image, image[..., :1], np.concatenate([image, image[..., :1]], axis=2)):  # 2, 1 and 3 channels
            out, clipped = rect.resample(planes)
            want, want_clipped = rect.resample_reference(planes)
            assert np.isnan(want).any() and want_clipped.any() and not want_clipped.all()  # leaves the frame, meets NaN
            np.testing.assert_array_equal(np.isnan(out), np.isnan(want))
            np.testing.assert_allclose(out[~np.isnan(out)], want[~np.isnan(want)], rtol=1e-6, atol=1e-4)
            np.testing.assert_array_equal(clipped, want_clipped)
    for dtype, response in ((np.uint8, "srgb"), (np.uint16, 2.2), (np.uint16, "srgb")):
        values = np.arange(np.iinfo(dtype).max + 1).astype(dtype)
        full = float(np.iinfo(dtype).max)
        np.testing.assert_array_equal(linearise(values, response, full), _formula(values, response, full))


@pytest.mark.parametrize("dtype, response", [(np.uint8, "srgb"), (np.uint16, 2.2), (np.uint16, "linear"), (np.float32, "linear")])
def test_the_compiled_correction_is_numpys_step_by_step(dtype, response):
    """``correct`` (one compiled pass for integer images) gives ``correct_reference``'s numbers bit for bit: the table,
    a dark frame, one black value or one a channel, a flat or none, saturated values NaN."""
    from scatterscope.capture._corrections import correct, correct_reference

    rng = np.random.default_rng(5)
    full = 1.0 if dtype == np.float32 else float(np.iinfo(dtype).max)
    raw = (rng.uniform(0, full, (29, 31, 3))).astype(dtype)
    frame = rng.uniform(0.0, 0.02, raw.shape).astype(np.float32) * (1.0 if response != "linear" else full)
    flat = rng.uniform(0.7, 1.3, raw.shape).astype(np.float32)
    per_channel = np.array([[[0.01, 0.02, 0.03]]], np.float32) * (1.0 if response != "linear" else full)
    for black, divide, saturation in ((frame, flat, 0.95 * full), (np.float32(0.01 * full), None, None),
                                      (per_channel, flat, 0.9 * full)):
        got, got_saturated = correct(raw, response, full, black, divide, saturation)
        want, want_saturated = correct_reference(raw, response, full, black, divide, saturation)
        np.testing.assert_array_equal(got, want)  # NaN where saturated, in both
        np.testing.assert_array_equal(got_saturated, want_saturated)
        assert got_saturated.any() == (saturation is not None) and np.isnan(got).any() == (saturation is not None)
