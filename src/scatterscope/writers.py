"""The output folders of the separation and of the analysis, written from their results (the CLI and
``scatterscope.batch`` call these; ``store`` holds the file formats and the atomic folder)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from . import __version__
from .report import build_report, result_record
from .separate import Separation
from .store import write_lightfield, write_png, write_tiff
from .viewer import viewer_arrays, write_viewer_data
from .viz import preview

__all__ = ["write_separation", "write_volume", "write_analysis", "capture_digest", "inputs_record"]


def _image(array):
    """(rows, cols, 1) to (rows, cols) for grey; RGB stays (rows, cols, 3)."""
    return array[..., 0] if array.shape[-1] == 1 else array


def _stacked(arrays):
    """Per-channel frames to one image: (rows, cols) for grey, (rows, cols, 3) for RGB."""
    return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)


def write_separation(folder, sep, stem=""):
    """``single``, ``multiple`` (float32 TIFF), their PNG previews and ``mask.tiff`` (1 = masked)."""
    for name, array in (("single", sep.single), ("multiple", sep.multiple)):
        write_tiff(folder / f"{stem}{name}.tiff", _image(array))
        write_png(folder / f"{stem}{name}.png", preview(_image(array)))
    write_tiff(folder / f"{stem}mask.tiff", _image(sep.mask).astype(np.float32))


def write_volume(folder, seps):
    """A swept capture: ``direct.tiff``, ``global.tiff`` and ``mask.tiff`` with one page per cross-section.

    The previews put the cross-sections side by side on one common scale.
    """
    for name, part in (("direct", "single"), ("global", "multiple")):
        pages = np.stack([_image(getattr(sep, part)) for sep in seps])
        write_tiff(folder / f"{name}.tiff", pages)
        write_png(folder / f"{name}.png", preview(np.concatenate(list(pages), axis=1)))
    write_tiff(folder / "mask.tiff", np.stack([_image(sep.mask) for sep in seps]).astype(np.float32))


def capture_digest(folder):
    """SHA-256 of every file of a capture folder, names and contents, in sorted order (hex)."""
    digest = hashlib.sha256()
    root = Path(folder)
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def inputs_record(capture, options):
    """What a result was made from: the capture's digest, the analysis options and the version (``result.json``'s
    ``inputs``; a batch skips a capture whose folder holds a result with the same)."""
    return {"capture_sha256": capture_digest(capture.folder), "options": dict(sorted(options.items())),
            "scatterscope": __version__}


def write_analysis(folder, result, capture, inputs=None, report=True):
    """The analysis folder of ``result`` (an ``analysis.Result`` of ``capture``); returns the ``result.json`` mapping.

    ``result.json``, the first captured image, the separation, ``bounce_k.tiff``, the light fields, the viewer's
    data, and with ``report`` the viewer's page, ``report.html`` and ``figures/`` (``report.build_report`` makes
    them later from the rest); ``inputs`` (``inputs_record``) is kept in ``result.json``.
    """
    record = result_record(result, capture)
    if inputs is not None:
        record["inputs"] = inputs
    (folder / "result.json").write_text(json.dumps(record, indent=1) + "\n")
    captured = capture.read(capture.images[0])[0]
    write_tiff(folder / "capture_image.tiff", _stacked([captured[..., c] for c in range(captured.shape[-1])]))
    channels = result.channels
    single = np.stack([ch.single for ch in channels], axis=-1)
    multiple = np.stack([ch.multiple for ch in channels], axis=-1)
    write_separation(folder, Separation(single, multiple, ~np.isfinite(single) | ~np.isfinite(multiple), result.estimator))
    images = [ch.bounce_images() for ch in channels]
    for k in range(max(len(i) for i in images)):
        # a channel whose series converged in fewer bounces has nothing left at order k: zero, not a shorter set
        write_tiff(folder / f"bounce_{k + 1}.tiff", _stacked([i[k] if k < len(i) else np.zeros_like(i[0]) for i in images]))
    for c, ch in enumerate(channels):
        if getattr(ch.bounces, "unit_lightfields", None) is None:
            continue
        name = "lightfield.h5" if len(channels) == 1 else f"lightfield_{'RGB'[c]}.h5"
        write_lightfield(folder / name, ch.bounces, ch.sigma_s_px, pixel_size=result.pixel_size,
                         attrs={"unit": result.unit, "method": "solver" if result.model == "plane" else "Monte Carlo",
                                "scale_c": ch.estimate.c, "note": "multiply L and images by scale_c for the capture's units",
                                "binning": record["grid"]["binning"], "window": record["grid"]["window"]})
    write_viewer_data(folder / "viewer.h5", [viewer_arrays(ch, ch.bounces.geometry) for ch in channels])
    if report:
        build_report(folder)
    return record
