"""Reading capture folders: every format, streaming statistics, and every refusal of capture-format.md."""

import struct
import zlib

import imageio.v3 as iio
import numpy as np
import pytest
import tifffile

from scatterscope._png import read_png
from scatterscope.capture import CaptureError, read_capture, survey
from scatterscope.cli import main

SHAPE = (32, 44)
TOML = """format = "scatterscope-capture/1"
[camera]
pixel_size_mm = 0.5
black_level = 10
[medium]
region = [2, 1, 42, 31]
height_mm = 4.0
[light]
entry = [[2.0, 6.0], [2.0, 26.0]]
direction_deg = 0.0
black_level = 0.0
sheet_mm = [1.5, 2.5]
[patterns]
kind = "stripes"
width_px = 4
images = ["a.tiff", "b.tiff"]
full = "full.tiff"
"""


def frames(dtype=np.uint16, channels=1, n=2, seed=0):
    rng = np.random.default_rng(seed)
    shape = SHAPE if channels == 1 else SHAPE + (channels,)
    top = 240 if dtype == np.uint8 else 60000
    return [(rng.random(shape) * top + 10).astype(dtype) for _ in range(n + 1)]


def make(tmp_path, text=TOML, images=None, names=("a.tiff", "b.tiff", "full.tiff")):
    folder = tmp_path / "cap"
    folder.mkdir()
    (folder / "capture.toml").write_text(text)
    for name, image in zip(names, frames() if images is None else images):
        if name.endswith(".png"):
            iio.imwrite(folder / name, image)
        else:
            tifffile.imwrite(folder / name, image, photometric="rgb" if image.ndim == 3 else "minisblack")
    return folder


def png16_rgb(path, image, filters=(0,), interlace=0):
    """A 16-bit RGB PNG, the row filters cycling through ``filters`` (RFC 2083 Sec. 6), for the reader to undo."""
    data = image.astype(">u2").reshape(image.shape[0], -1).view(np.uint8).astype(np.int32)
    bpp, rows = 6, []
    for r, row in enumerate(data):
        kind = filters[r % len(filters)]
        up = data[r - 1] if r else np.zeros_like(row)
        left = np.concatenate([np.zeros(bpp, np.int32), row[:-bpp]])
        ul = np.concatenate([np.zeros(bpp, np.int32), up[:-bpp]])
        p = left + up - ul
        pa, pb, pc = abs(p - left), abs(p - up), abs(p - ul)
        paeth = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, up, ul))
        pred = {0: 0, 1: left, 2: up, 3: (left + up) // 2, 4: paeth}[kind]
        rows.append(bytes([kind]) + ((row - pred) % 256).astype(np.uint8).tobytes())

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    h, w = image.shape[:2]
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, interlace))
                     + chunk(b"IDAT", zlib.compress(b"".join(rows))) + chunk(b"IEND", b""))


# --- reading what the format allows -------------------------------------------------

@pytest.mark.parametrize("dtype, channels, ext", [
    (np.uint8, 1, "png"), (np.uint16, 1, "png"), (np.uint8, 3, "png"),
    (np.uint8, 1, "tiff"), (np.uint16, 1, "tiff"), (np.float32, 1, "tiff"), (np.uint16, 3, "tiff"),
])
def test_reads_each_allowed_format_exactly(tmp_path, dtype, channels, ext):
    images = frames(dtype, channels)
    names = [f"a.{ext}", f"b.{ext}", f"full.{ext}"]
    text = TOML.replace("a.tiff", names[0]).replace("b.tiff", names[1]).replace("full.tiff", names[2])
    cap = read_capture(make(tmp_path, text, images, names))
    assert cap.shape == SHAPE and cap.channels == channels and cap.dtype == dtype
    stack = cap.stack()
    assert stack.shape == (2,) + SHAPE + (channels,) and stack.dtype == np.float32
    np.testing.assert_array_equal(stack[1], images[1].reshape(SHAPE + (channels,)).astype(np.float32) - 10)
    assert cap.geometry.region == (2, 1, 42, 31) and cap.pixel_size_mm == 0.5 and cap.sheet_mm == (1.5, 2.5)


@pytest.mark.parametrize("filters", [(0,), (1,), (2,), (3,), (4,), (0, 1, 2, 3, 4)])
def test_png_reader_keeps_16_bit_rgb_through_every_filter(tmp_path, filters):
    # Pillow 13 reads a 16-bit RGB PNG as 8 bits; ours must keep every sample.
    image = np.random.default_rng(1).integers(0, 65536, (7, 9, 3)).astype(np.uint16)
    png16_rgb(tmp_path / "x.png", image, filters)
    out = read_png(tmp_path / "x.png")
    assert out.dtype == np.uint16 and np.array_equal(out, image)


def test_saturated_pixels_are_nan_and_masked(tmp_path):
    images = frames()
    images[0][5, 7] = 65535
    cap = read_capture(make(tmp_path, images=images))
    assert cap.saturation == 65535
    image, saturated = cap.read(cap.images[0])
    assert np.isnan(image[5, 7, 0]) and saturated[5, 7, 0] and saturated.sum() == 1
    ext = cap.extrema()
    assert np.isnan(ext.max[5, 7, 0]) and ext.saturated.sum() == 1


def test_saturation_key_sets_the_clip_level(tmp_path):
    text = TOML.replace("black_level = 10\n", "black_level = 10\nsaturation = 30000\n", 1)
    cap = read_capture(make(tmp_path, text))
    _, saturated = cap.read(cap.images[0])
    raw = tifffile.imread(cap.images[0])
    assert np.array_equal(saturated[..., 0], raw >= 30000)


def test_streaming_extrema_equal_the_stack(tmp_path):
    cap = read_capture(make(tmp_path, images=frames(n=5), names=[f"{c}.tiff" for c in "abcde"] + ["full.tiff"],
                            text=TOML.replace('["a.tiff", "b.tiff"]', str([f"{c}.tiff" for c in "abcde"]).replace("'", '"'))))
    stack = cap.stack()
    ext = cap.extrema()
    np.testing.assert_array_equal(ext.max, stack.max(axis=0))
    np.testing.assert_array_equal(ext.min, stack.min(axis=0))
    np.testing.assert_allclose(ext.sum, stack.astype(float).sum(axis=0))
    assert ext.count == 5


def test_survey_of_the_mitsuba_capture(mitsuba):
    cap = read_capture(mitsuba / "milk-b")
    sv = survey(cap)
    assert cap.projector_black == 0.03 and sv.saturated[0] == 0 and sv.beam_pixels == 40 * 80
    # The renderer mixed b = 0.03 of the full image into each stripe image: the mean is (1 + b) / 2 of it.
    assert sv.mean_over_full[0] == pytest.approx(0.515, abs=0.01)


def test_info_prints_a_summary_and_exits_0(tmp_path, capsys):
    folder = make(tmp_path)
    assert main(["info", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "2 stripes images" in out and "44 x 32 px" in out and "16-bit" in out and "stripe contrast" in out
    assert "analyze fits every pixel of the region" in out  # 1408 px: no binning


# --- every refusal of capture-format.md ------------------------------------------------

def edit(old, new):
    return lambda t: t.replace(old, new, 1)


REFUSALS = {
    "unknown top-level key": (edit('[camera]', 'colour = 1\n[camera]'), "colour"),
    "unknown key in a table": (edit('pixel_size_mm', 'pixel_sise_mm'), "camera.pixel_sise_mm"),
    "unknown format": (edit('capture/1', 'capture/9'), "format"),
    "missing format": (edit('format = "scatterscope-capture/1"\n', ''), "format"),
    "not TOML": (edit('[light]', '[light'), "not valid TOML"),
    "missing [medium]": (edit('[medium]\nregion = [2, 1, 42, 31]\nheight_mm = 4.0\n', ''), "[medium]"),
    "missing [patterns]": (lambda t: t[:t.index("[patterns]")], "[patterns]"),
    "missing region": (edit('region = [2, 1, 42, 31]\n', ''), "medium.region"),
    "region of wrong type": (edit('[2, 1, 42, 31]', '"all"'), "medium.region"),
    "region empty": (edit('[2, 1, 42, 31]', '[2, 1, 2, 31]'), "medium.region"),
    "region outside the image": (edit('[2, 1, 42, 31]', '[2, 1, 50, 31]'), "medium.region"),
    "missing entry": (edit('entry = [[2.0, 6.0], [2.0, 26.0]]\n', ''), "light.entry"),
    "entry of wrong type": (edit('[[2.0, 6.0], [2.0, 26.0]]', '[2.0, 6.0]'), "light.entry"),
    "entry off the region": (edit('[[2.0, 6.0], [2.0, 26.0]]', '[[60.0, 6.0], [60.0, 26.0]]'), "light.entry"),
    "missing direction": (edit('direction_deg = 0.0\n', ''), "light.direction_deg"),
    "direction of wrong type": (edit('direction_deg = 0.0', 'direction_deg = "east"'), "light.direction_deg"),
    "negative pixel size": (edit('pixel_size_mm = 0.5', 'pixel_size_mm = -0.5'), "camera.pixel_size_mm"),
    "negative camera black level": (edit('black_level = 10', 'black_level = -1'), "camera.black_level"),
    "saturation below black": (edit('black_level = 10\n', 'black_level = 10\nsaturation = 5\n'), "camera.saturation"),
    "projector black level 1": (edit('black_level = 0.0', 'black_level = 1.0'), "light.black_level"),
    "projector black level negative": (edit('black_level = 0.0', 'black_level = -0.1'), "light.black_level"),
    "negative height": (edit('height_mm = 4.0', 'height_mm = -4.0'), "medium.height_mm"),
    "sheet above the surface": (edit('[1.5, 2.5]', '[1.5, 4.5]'), "light.sheet_mm"),
    "sheet below the floor": (edit('[1.5, 2.5]', '[-0.5, 2.5]'), "light.sheet_mm"),
    "sheet without height": (edit('height_mm = 4.0\n', ''), "light.sheet_mm"),
    "sheet of wrong type": (edit('[1.5, 2.5]', '2.0'), "light.sheet_mm"),
    "unknown pattern kind": (edit('kind = "stripes"', 'kind = "checker"'), "patterns.kind"),
    "missing width": (edit('width_px = 4\n', ''), "patterns.width_px"),
    "zero width": (edit('width_px = 4', 'width_px = 0'), "patterns.width_px"),
    "width of wrong type": (edit('width_px = 4', 'width_px = "4"'), "patterns.width_px"),
    "missing images": (edit('images = ["a.tiff", "b.tiff"]\n', ''), "patterns.images"),
    "images of wrong type": (edit('["a.tiff", "b.tiff"]', '"a.tiff"'), "patterns.images"),
    "fewer than two images": (edit('["a.tiff", "b.tiff"]', '["a.tiff"]'), "at least 2"),
    "sine with two images": (edit('kind = "stripes"', 'kind = "sine"'), "at least 3"),
    "path leaving the folder": (edit('"b.tiff"]', '"../b.tiff"]'), "leaves the capture folder"),
    "absolute path": (edit('"b.tiff"]', '"/tmp/b.tiff"]'), "leaves the capture folder"),
    "missing image": (edit('"b.tiff"]', '"c.tiff"]'), "missing image"),
    "missing full image": (edit('full = "full.tiff"', 'full = "none.tiff"'), "patterns.full"),
    "not an image name": (edit('"b.tiff"]', '"capture.toml"]'), "not a PNG, TIFF, OpenEXR or camera raw"),
}


@pytest.mark.parametrize("name", REFUSALS)
def test_capture_toml_refusal(tmp_path, capsys, name):
    change, key = REFUSALS[name]
    folder = make(tmp_path, change(TOML))
    with pytest.raises(CaptureError) as exc:
        read_capture(folder)
    assert str(folder / "capture.toml") in str(exc.value) or str(folder) in str(exc.value)
    assert key in str(exc.value)
    assert main(["info", str(folder)]) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_missing_and_unreadable_capture_toml(tmp_path):
    with pytest.raises(CaptureError, match="missing capture.toml"):
        read_capture(tmp_path)
    (tmp_path / "capture.toml").write_bytes(b"\xff\xfe not utf-8")
    with pytest.raises(CaptureError, match="unreadable"):
        read_capture(tmp_path)


IMAGE_REFUSALS = {
    "unreadable image": (lambda f: (f / "b.tiff").write_bytes(b"not a tiff"), "b.tiff: patterns.images: unreadable"),
    "image of another shape": (lambda f: tifffile.imwrite(f / "b.tiff", np.zeros((32, 45), np.uint16)), "b.tiff"),
    "image of another type": (lambda f: tifffile.imwrite(f / "b.tiff", np.zeros(SHAPE, np.uint8)), "uint8"),
    "full image of another shape": (lambda f: tifffile.imwrite(f / "full.tiff", np.zeros((30, 44), np.uint16)), "patterns.full"),
    "float64 samples": (lambda f: [tifffile.imwrite(f / n, np.zeros(SHAPE)) for n in ("a.tiff", "b.tiff", "full.tiff")], "float64"),
    "four channels": (lambda f: [tifffile.imwrite(f / n, np.zeros(SHAPE + (4,), np.uint16))
                                 for n in ("a.tiff", "b.tiff", "full.tiff")], "RGB"),
}


@pytest.mark.parametrize("name", IMAGE_REFUSALS)
def test_image_refusal(tmp_path, capsys, name):
    change, key = IMAGE_REFUSALS[name]
    folder = make(tmp_path)
    change(folder)
    with pytest.raises(CaptureError, match=key.replace(".", r"\.")):
        read_capture(folder)
    assert main(["info", str(folder)]) == 2 and key in capsys.readouterr().err


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_float_image_with_nan_or_infinity_is_refused_when_decoded(tmp_path, capsys, bad):
    images = [f.astype(np.float32) for f in frames()]
    images[1][3, 3] = bad
    folder = make(tmp_path, images=images)
    cap = read_capture(folder)
    with pytest.raises(CaptureError, match=r"b\.tiff: patterns\.images: holds 1 NaN or infinite"):
        cap.stack()
    assert main(["info", str(folder)]) == 2 and "NaN" in capsys.readouterr().err


def test_multi_page_tiff_is_refused(tmp_path):
    folder = make(tmp_path)
    tifffile.imwrite(folder / "b.tiff", np.zeros((2,) + SHAPE, np.uint16))
    with pytest.raises(CaptureError, match="b.tiff"):
        read_capture(folder).stack()


def test_png_with_alpha_is_refused(tmp_path):
    folder = make(tmp_path, TOML.replace("a.tiff", "a.png"), names=("a.png", "b.tiff", "full.tiff"),
                  images=[np.zeros(SHAPE + (4,), np.uint8)] + frames()[1:])
    with pytest.raises(CaptureError, match="a.png: patterns.images: .*alpha"):
        read_capture(folder)


def test_interlaced_png_is_refused(tmp_path):
    folder = make(tmp_path, TOML.replace("a.tiff", "a.png"))
    png16_rgb(folder / "a.png", np.zeros((4, 4, 3), np.uint16), interlace=1)
    with pytest.raises(CaptureError, match="a.png: patterns.images: .*interlaced"):
        read_capture(folder)
