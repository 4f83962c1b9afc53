"""Bad inputs and careless outputs: one line, exit 2 (3: a capture that cannot be analysed), nothing written,
nothing lost. The corpus is built here: decompression bombs, header-only bombs, a beam outside the tank, bad
full images, out-of-limit arguments, outputs that are or hold the input, and interrupts."""

import hashlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import tifffile

from scatterscope._png import read_png
from scatterscope.cli import main
from scatterscope.limits import LIMITS
from scatterscope.store import MARKER


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """A small noise-free float capture with a full image (40 x 30 px, plane model)."""
    folder = tmp_path_factory.mktemp("corpus") / "cap"
    assert main(["simulate", "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--size", "40x30", "--bits", "32",
                 "--no-noise", "--shifts", "4", "--out", str(folder)]) == 0
    return folder


def copy_capture(capture, where):
    import shutil

    shutil.copytree(capture, where)
    return where


def tree_hash(folder):
    digest = hashlib.sha256()
    for path in sorted(Path(folder).rglob("*")):
        digest.update(str(path.relative_to(folder)).encode())
        if path.is_file():
            digest.update(path.read_bytes())
    return digest.hexdigest()


def refused(capsys, args, code=2, names=None, out=None):
    """Run ``args``; assert the exit code, one line on stderr naming ``names``, and nothing at or beside ``out``."""
    before = set(out.parent.iterdir()) if out is not None and out.parent.exists() else None
    start = time.perf_counter()
    assert main([str(a) for a in args]) == code
    assert time.perf_counter() - start < 20.0  # refused up front, not after the work
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if not line.startswith("analyze: ")]  # progress lines aside
    assert len(lines) == 1 and lines[0].startswith("scatterscope: ") and "Traceback" not in err, err
    if names is not None:
        assert names in lines[0], lines[0]
    if out is not None:
        assert not out.exists()
        if before is not None:
            assert set(out.parent.iterdir()) == before  # no temporary folder, no parent made
    return lines[0]


def png_chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)


def png(path, width, height, rows):
    """A grey 8-bit PNG whose header says ``width x height``, its data the filtered ``rows`` (bytes, streamed)."""
    packer = zlib.compressobj(9)
    data = b"".join(packer.compress(row) for row in rows) + packer.flush()
    head = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", head) + png_chunk(b"IDAT", data) + png_chunk(b"IEND", b""))
    return path


def png_capture(root, first, second):
    folder = root / "pngcap"
    folder.mkdir()
    (folder / "capture.toml").write_text(
        'format = "scatterscope-capture/1"\n[medium]\nregion = [0, 0, 40, 30]\n[light]\nentry = [[0.0, 5.0], [0.0, 25.0]]\n'
        'direction_deg = 0.0\n[patterns]\nwidth_px = 4\nimages = ["a.png", "b.png"]\n')
    first(folder / "a.png")
    second(folder / "b.png")
    return folder


def small_png(path):
    return png(path, 40, 30, (b"\x00" + b"\x10" * 40 for _ in range(30)))


def test_a_decompression_bomb_is_refused_from_its_header(tmp_path, capsys):
    side = 20000  # 400 MP decoded from a file of about 400 KB
    bomb = lambda p: png(p, side, side, (b"\x00" * (side + 1) for _ in range(side)))  # noqa: E731
    cap = png_capture(tmp_path, bomb, small_png)
    assert (cap / "a.png").stat().st_size < 1_000_000
    for command in ("info", "separate", "analyze"):
        out = tmp_path / f"out-{command}"
        extra = [] if command == "info" else ["--out", out]
        line = refused(capsys, [command, cap, *extra], names="a.png", out=out if extra else None)
        assert "patterns.images" in line and f"{LIMITS['image_pixels'] / 1e6:g} megapixels" in line


def test_a_header_only_bomb_and_a_stream_larger_than_its_header(tmp_path, capsys):
    header_only = lambda p: png(p, 100000, 100000, [b"\x00" * 11])  # noqa: E731
    cap = png_capture(tmp_path, small_png, header_only)
    for command in ("info", "separate", "analyze"):
        out = tmp_path / f"out-{command}"
        refused(capsys, [command, cap] + ([] if command == "info" else ["--out", out]), names="b.png",
                out=None if command == "info" else out)
    # a 40 x 30 header over 400 MB of data: decoded as its header says (libpng stops at its last row)
    flood = lambda p: png(p, 40, 30, (b"\x00" * 100_001 for _ in range(4000)))  # noqa: E731
    (tmp_path / "f").mkdir()
    cap = png_capture(tmp_path / "f", small_png, flood)
    image = read_png(cap / "b.png")
    assert image.shape == (30, 40) and image.dtype == np.uint8 and not image.any()


def test_a_beam_that_misses_the_tank_is_refused_by_every_reader(capture, tmp_path, capsys):
    cap = copy_capture(capture, tmp_path / "cap")
    toml = cap / "capture.toml"
    toml.write_text(toml.read_text().replace("direction_deg = 0.0", "direction_deg = 180.0"))
    for args in (["info", cap], ["separate", cap, "--out", tmp_path / "o1"], ["analyze", cap, "--out", tmp_path / "o2"],
                 ["render", cap, "--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3", "--out", tmp_path / "o3"]):
        out = args[-1] if args[0] != "info" else None
        assert "light.direction_deg" in refused(capsys, args, names="capture.toml", out=out)


@pytest.mark.parametrize("damage", ["nan", "inf", "truncated"])
def test_a_bad_full_image_is_refused_by_every_reader(capture, tmp_path, capsys, damage):
    cap = copy_capture(capture, tmp_path / "cap")
    full = cap / "full.tiff"
    if damage == "truncated":
        full.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    else:
        image = tifffile.imread(full)
        image[3, 4] = np.nan if damage == "nan" else np.inf
        tifffile.imwrite(full, image, photometric="minisblack")
    for args in (["info", cap], ["separate", cap, "--out", tmp_path / "o1"], ["analyze", cap, "--out", tmp_path / "o2"]):
        line = refused(capsys, args, names="full.tiff", out=None if args[0] == "info" else args[-1])
        assert "patterns.full" in line


MEDIUM = ["--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.3"]
SLAB = ["--model", "slab", "--height", "4"]


@pytest.mark.parametrize("args, option", [
    (["--size", "100000x100000"], "--size"),
    (["--shifts", "1000000000"], "--shifts"),
    (["--shifts", "1"], "--shifts"),
    (["--width", "0"], "--width"),
    (["--blur", "1e9"], "--blur"),
    (["--blur", "nan"], "--blur"),
    (["--blur", "-1"], "--blur"),
    ([*SLAB, "--photons", "1e12"], "--photons"),
    (["--pixel-size", "-1"], "--pixel-size"),
    (["--direction", "nan"], "--direction"),
    (["--model", "slab"], "--height"),
])
def test_simulate_refuses_arguments_beyond_its_limits(tmp_path, capsys, args, option):
    out = tmp_path / "sim"
    refused(capsys, ["simulate", *MEDIUM, *args, "--out", out], names=option, out=out)


@pytest.mark.parametrize("medium, option", [
    (["--sigma-t", "1e308", "--albedo", "0.8", "--g", "0.3"], "--sigma-t"),
    (["--sigma-t", "0.5", "--albedo", "0", "--g", "0.3"], "--albedo"),
    (["--sigma-t", "0.5", "--albedo", "0.8", "--g", "0.9999999"], "--g"),
])
def test_media_beyond_what_can_be_rendered_are_refused(tmp_path, capsys, medium, option):
    out = tmp_path / "sim"
    refused(capsys, ["simulate", *medium, "--out", out], names=option, out=out)


@pytest.mark.parametrize("args, option", [
    (["--bounces", "1000000000"], "--bounces"),
    (["--angles", "1000000000"], "--angles"),
    (["--supersample", "1000000"], "--supersample"),
    (["--method", "mc", "--photons", "1000000000000"], "--photons"),
])
def test_render_refuses_arguments_beyond_its_limits(capture, tmp_path, capsys, args, option):
    out = tmp_path / "r"
    refused(capsys, ["render", capture, *MEDIUM, *args, "--out", out], names=option, out=out)


@pytest.mark.parametrize("args, option", [
    (["--size", "100000x100000"], "--size"),
    (["--shifts", "1000000000"], "--shifts"),
    (["--width", "0"], "--width"),
])
def test_patterns_refuses_arguments_beyond_its_limits(tmp_path, capsys, args, option):
    out = tmp_path / "p"
    base = {"--width": "4", "--shifts": "8"}
    base.update(dict(zip(args[::2], args[1::2])))
    refused(capsys, ["patterns", *[x for kv in base.items() for x in kv], "--out", out], names=option, out=out)


@pytest.mark.parametrize("args, option", [(["--blur", "-1"], "--blur"), (["--blur", "nan"], "--blur")])
def test_analyze_refuses_a_bad_blur(capture, tmp_path, capsys, args, option):
    out = tmp_path / "an"
    refused(capsys, ["analyze", capture, *args, "--out", out], names=option, out=out)


def test_analyze_slab_without_a_height_is_refused(capture, tmp_path, capsys):
    out = tmp_path / "an"
    refused(capsys, ["analyze", capture, "--model", "slab", "--out", out], code=3, names="medium.height_mm", out=out)


def test_a_run_that_cannot_be_analysed_leaves_no_parent_folder(capture, tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "an"
    refused(capsys, ["analyze", capture, "--model", "slab", "--out", out], code=3, out=out)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("where", ["capture", "parent", "inside", "dot", "file", "symlink", "through-file"])
@pytest.mark.parametrize("command", ["separate", "analyze"])
def test_out_never_harms_the_capture(capture, tmp_path, capsys, monkeypatch, where, command):
    root = tmp_path / "root"
    root.mkdir()
    cap = copy_capture(capture, root / "cap")
    (tmp_path / "a-file").write_text("mine")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere")
    out = {"capture": cap, "parent": root, "inside": cap / "sub", "dot": Path("."), "file": tmp_path / "a-file",
           "symlink": tmp_path / "link", "through-file": cap / "capture.toml" / "x"}[where]
    monkeypatch.chdir(cap if where == "dot" else tmp_path)
    digest = tree_hash(cap)
    for force in ([], ["--force"]):
        refused(capsys, [command, cap, "--out", out, *force], names="--out")
        assert tree_hash(cap) == digest
    assert (tmp_path / "a-file").read_text() == "mine" and (tmp_path / "link").is_symlink()
    assert not list(tmp_path.glob(".*")) and not list(root.glob(".*"))


def test_simulate_like_never_writes_over_its_model(capture, tmp_path, capsys):
    cap = copy_capture(capture, tmp_path / "cap")
    digest = tree_hash(cap)
    for out in (cap, cap / "sub", tmp_path):
        refused(capsys, ["simulate", *MEDIUM, "--like", cap / "capture.toml", "--out", out, "--force"], names="--out")
    assert tree_hash(cap) == digest


def test_force_keeps_the_old_result_when_the_new_run_fails(capture, tmp_path, capsys):
    out = tmp_path / "sep"
    assert main(["separate", str(capture), "--out", str(out)]) == 0
    assert (out / MARKER).is_file()
    digest = tree_hash(out)
    bad = copy_capture(capture, tmp_path / "bad")
    (bad / "full.tiff").write_bytes(b"II*\x00broken")
    refused(capsys, ["separate", bad, "--out", out, "--force"], names="full.tiff")
    assert tree_hash(out) == digest and not list(tmp_path.glob(".sep*"))


def wait_for(predicate, timeout, step=0.1):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step)
    return False


def _signalled(capture, tmp_path, sig, moment, attempts=3):
    """Run ``analyze --force`` over a previous result and send ``sig`` at ``moment``; returns (exit code, stderr).

    The writing is seconds long, but a test process starved on a loaded host can send the signal after the result
    is in place (seen once under CI): that run says nothing of the interrupt, so it is run again, ``attempts`` in all.
    """
    for _ in range(attempts):
        out = tmp_path / "an"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        (out / MARKER).write_text("{}")
        (out / "result.json").write_text("the previous result")
        returncode, err = _signal_once(capture, tmp_path, out, sig, moment)
        if moment != "writing" or (out / "result.json").read_text() == "the previous result":
            break
    assert not list(tmp_path.glob(".an*"))
    assert (out / "result.json").read_text() == "the previous result"
    return returncode, err


def _signal_once(capture, tmp_path, out, sig, moment):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "scatterscope", "analyze", str(capture), "--out", str(out), "--force"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env, text=True)
    head = ""
    if moment == "fitting":  # the longest stage of the analysis, before anything is written
        for line in proc.stderr:
            head += line
            if "refining at full resolution" in line:
                break
    else:  # the result's temporary folder exists: the writing has begun (it takes seconds: figures, light fields)
        assert wait_for(lambda: list(tmp_path.glob(".an.*")), 120, step=0.01), "the analysis never wrote"
    assert proc.poll() is None, f"the analysis ended before the signal: {head}"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, head + err


def test_an_interrupt_between_the_renames_puts_the_previous_result_back(tmp_path, monkeypatch):
    # The previous result is set aside before the new one takes its name: an interrupt between the two renames
    # once left the folder missing and the previous result hidden in ".an.old".
    from pathlib import Path

    from scatterscope.store import output_folder

    out = tmp_path / "an"
    out.mkdir()
    (out / MARKER).write_text("{}")
    (out / "result.json").write_text("the previous result")
    rename = Path.rename

    def interrupted(self, target):
        if self.name.startswith(".an.") and self.name != ".an.old":  # the new result taking its name
            raise KeyboardInterrupt
        return rename(self, target)

    monkeypatch.setattr(Path, "rename", interrupted)
    with pytest.raises(KeyboardInterrupt), output_folder(out, force=True) as tmp:
        (tmp / "result.json").write_text("the new result")
    assert (out / "result.json").read_text() == "the previous result"
    assert [p.name for p in tmp_path.iterdir()] == ["an"]


@pytest.mark.parametrize("sig, code, moment", [(signal.SIGTERM, 143, "writing"), (signal.SIGINT, 130, "writing"),
                                             (signal.SIGINT, 130, "fitting")])
def test_an_interrupted_analysis_leaves_nothing_behind(capture, tmp_path, sig, code, moment):
    returncode, err = _signalled(capture, tmp_path, sig, moment)
    assert returncode == code
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(f"scatterscope: interrupted ({sig.name})")


def test_an_interrupt_after_the_result_is_in_place_says_it_was_written(capture, tmp_path, monkeypatch, capsys):
    # The output folder has taken its name when the closing line is printed: an interrupt there once said
    # "nothing was written" beside a complete result.
    from scatterscope.cli import separation

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(separation, "print", interrupted, raising=False)
    out = tmp_path / "sep"
    assert main(["separate", str(capture), "--out", str(out)]) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == f"scatterscope: interrupted (SIGINT); {out.parent.resolve() / out.name} was written in full before it"
    assert (out / "single.tiff").is_file() and (out / MARKER).is_file()
