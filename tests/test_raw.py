"""Camera raw images (capture-format.md): decoded by LibRaw (rawpy) linearly, in the sensor's own DN, demosaiced to RGB
or left grey; each against the 16-bit images it was written from (DNG files written with tifffile's DNG tags)."""

import sys

import numpy as np
import pytest
import tifffile

from scatterscope.capture import CaptureError, read_capture
from scatterscope.capture._images import decode, probe
from scatterscope.cli import main
from scatterscope.store import write_toml

OFFSET = 600  # the raw files' black, DN above the PNGs'
WHITE = 60000  # the raw files' white level, DN

# the DNG tags LibRaw needs: versions, a camera name, black and white levels
_DNG = [(50706, "B", 4, (1, 4, 0, 0), True), (50707, "B", 4, (1, 1, 0, 0), True), (50708, "s", 0, "scatterscope test", True),
        (50714, "H", 1, OFFSET, True), (50717, "H", 1, WHITE, True)]
# a 2 x 2 RGGB colour filter (0 red, 1 green, 2 blue), an identity colour matrix, a neutral white
_CFA = [(33421, "H", 2, (2, 2), True), (33422, "B", 4, (0, 1, 1, 2), True),
        (50721, "2i", 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True), (50728, "2I", 3, (1, 1) * 3, True)]
RGGB = np.array([[0, 1], [1, 2]])


def write_dng(path, samples, colour, orientation=1):
    """A DNG of uint16 ``samples``: a Bayer mosaic when ``colour``, else a monochrome sensor (LinearRaw, one sample);
    ``orientation`` is TIFF's (6: to be turned 90 degrees clockwise for viewing)."""
    tags = _DNG + [(274, "H", 1, orientation, True)]
    if colour:
        tifffile.imwrite(path, samples, photometric=32803, extratags=tags + _CFA)  # CFA
        return
    tifffile.imwrite(path, samples, photometric="minisblack", extratags=tags)
    with tifffile.TiffFile(path, mode="r+b") as tif:  # tifffile writes LinearRaw with three samples only
        tif.pages[0].tags["PhotometricInterpretation"].overwrite(34892)


def sites(rows, cols):
    """The colour (0, 1, 2) each pixel of the RGGB mosaic measures."""
    return np.tile(RGGB, (rows // 2 + 1, cols // 2 + 1))[:rows, :cols]


@pytest.fixture(scope="module")
def png(tmp_path_factory):
    """A 16-bit PNG capture of 40 x 30 px (plane model; LibRaw reads nothing under 22 px a side)."""
    folder = tmp_path_factory.mktemp("png") / "cap"
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30", "--bits", "16",
                 "--shifts", "4", "--out", str(folder)]) == 0
    return read_capture(folder)


def as_raw(png, folder, colour):
    """``png``'s capture with every image a DNG ``OFFSET`` DN brighter (colour: mosaicked from three scaled copies)."""
    folder.mkdir()
    gains = np.array([1.0, 0.8, 0.6])
    for path in png.named_images():
        dn = tifffile.imread(path) if path.suffix == ".tiff" else decode(path, "k")
        samples = dn.astype(np.int64)
        if colour:
            rgb = np.rint(samples[..., None] * gains).astype(np.int64)
            samples = np.take_along_axis(rgb, sites(*dn.shape)[..., None], axis=2)[..., 0]
        write_dng(folder / f"{path.stem}.dng", (samples + OFFSET).astype(np.uint16), colour)
    description = {"format": "scatterscope-capture/1", **png.description()}
    description["patterns"] = {**description["patterns"], "images": [f"{p.stem}.dng" for p in png.images],
                               "full": f"{png.full.stem}.dng"}
    camera = {k: v for k, v in description["camera"].items() if k != "saturation"}  # the raw file's own, by default
    description["camera"] = {**camera, "black_level": png.camera_black + OFFSET}
    write_toml(folder / "capture.toml", description)
    return read_capture(folder)


def stack(cap):
    return np.stack([cap.read(p)[0] for p in cap.named_images()])


def test_a_monochrome_raw_reads_as_the_png_it_holds(png, tmp_path):
    raw = as_raw(png, tmp_path / "mono", colour=False)
    assert raw.channels == 1 and raw.dtype == np.uint16
    assert raw.saturation == WHITE  # without camera.saturation, the file's white level
    # the sensor's DN as they are: no scale, no gamma, the black level given in the same DN
    np.testing.assert_array_equal(stack(raw), stack(png))


def test_a_bayer_raw_is_demosaiced_linearly_keeping_each_pixels_own_sample(png, tmp_path):
    raw = as_raw(png, tmp_path / "bayer", colour=True)
    assert raw.channels == 3 and raw.saturation == WHITE
    got = stack(raw)
    want = stack(png)[..., 0]
    gains = np.array([1.0, 0.8, 0.6])
    own = np.take_along_axis(got, np.broadcast_to(sites(*png.shape)[None, ..., None], got.shape[:3] + (1,)), axis=3)[..., 0]
    scaled = np.rint((want + png.camera_black)[..., None] * gains) - png.camera_black
    expected = np.take_along_axis(scaled, np.broadcast_to(sites(*png.shape)[None, ..., None], got.shape[:3] + (1,)), axis=3)
    # each pixel's measured colour comes back unchanged (no white balance, scale or gamma); the others are LibRaw's
    # interpolation, between the neighbours' samples of that colour
    np.testing.assert_array_equal(own, expected[..., 0])
    assert np.all(got >= scaled.min() - 1) and np.all(got <= scaled.max() + 1)


def test_a_saturated_raw_pixel_is_masked_at_the_files_white_level(png, tmp_path):
    raw = as_raw(png, tmp_path / "mono", colour=False)
    first = raw.images[0]
    samples = tifffile.imread(first)
    samples[5, 7] = WHITE
    write_dng(first, samples, colour=False)
    image, saturated = read_capture(raw.folder).read(first)
    assert saturated[5, 7].all() and saturated.sum() == 1 and np.isnan(image[5, 7]).all()


def test_a_raw_files_orientation_is_applied_to_its_header_shape_and_its_samples(tmp_path):
    samples = (1000 + np.arange(30 * 40).reshape(30, 40)).astype(np.uint16)
    write_dng(tmp_path / "turned.dng", samples, colour=False, orientation=6)
    assert probe(tmp_path / "turned.dng", "k") == ((40, 30, 1), np.dtype(np.uint16))
    np.testing.assert_array_equal(decode(tmp_path / "turned.dng", "k"), np.rot90(samples, -1))


def test_raw_refusals_name_the_file(png, tmp_path, monkeypatch):
    raw = as_raw(png, tmp_path / "mono", colour=False)
    raw.images[1].write_bytes(b"II*\x00not a raw file")
    with pytest.raises(CaptureError, match=rf"{raw.images[1].name}: patterns.images: unreadable image"):
        read_capture(raw.folder)
    monkeypatch.setitem(sys.modules, "rawpy", None)  # rawpy not installed
    with pytest.raises(CaptureError, match=rf"{raw.images[0].name}: patterns.images: .*pip install 'scatterscope\[raw\]'"):
        read_capture(raw.folder)
