"""Writing results: atomic output folders, float TIFF images, HDF5 light fields."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

__all__ = ["MARKER", "OutputError", "OutputExistsError", "check_output", "completed", "output_folder", "check_output_file", "write_file",
           "write_tiff", "write_png", "write_toml", "toml_text", "write_lightfield"]


MARKER = ".scatterscope-output"  # in every folder output_folder makes: what --force may replace
_completed = []  # every output folder and file completed in this process, in order


def completed():
    """The output folders and files completed in this process so far, in order (``output_folder``,
    ``write_file``): what an interrupt after them leaves in place."""
    return tuple(_completed)


class OutputError(ValueError):
    """An output folder that cannot be written as asked; the message names it."""


class OutputExistsError(OutputError, FileExistsError):
    """The output folder exists and ``force`` was not given."""


def _absolute(path):
    """``path`` made absolute through its parents' links, its own name kept (``.`` and ``..`` resolved)."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        return path.resolve()
    return path.parent.resolve() / path.name


def _apart(path, target, inputs, kind):
    """Refuse an output that is, lies inside or contains one of ``inputs`` (also through links)."""
    for given in inputs:
        source = Path(given).resolve()
        for candidate in {target, target.resolve()}:
            if candidate == source or source in candidate.parents:
                raise OutputError(f"{path}: --out is or lies inside the input {given}; choose a {kind} outside it")
            if candidate in source.parents:
                raise OutputError(f"{path}: --out contains the input {given}; replacing it would delete the input")


def check_output(path, *, force=False, inputs=()):
    """Refuse an output folder that would harm an input or something scatterscope did not write.

    ``path`` may not be, contain or lie inside any of ``inputs`` (also through
    links); an existing ``path`` is replaced only with ``force``, and only when
    it is a folder holding ``MARKER``, which ``output_folder`` writes.

    Raises
    ------
    OutputError
    """
    target = _absolute(path)
    _apart(path, target, inputs, "folder")
    for parent in reversed(target.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"{path}: --out runs through {parent}, which is a file, not a folder")
    if target.is_symlink():
        raise OutputError(f"{path}: --out is a symbolic link; scatterscope replaces only folders it wrote")
    if not target.exists():
        return target
    if not target.is_dir():
        raise OutputError(f"{path}: --out is an existing file; scatterscope replaces only folders it wrote")
    if not force:
        raise OutputExistsError(f"{path}: --out exists; use --force to replace it")
    if not (target / MARKER).is_file():
        raise OutputError(f"{path}: --force replaces only a folder scatterscope wrote (it holds {MARKER}); "
                          "this one does not, and is kept")
    return target


def check_output_file(path, *, force=False, signature, inputs=()):
    """Refuse an output file that would harm an input or something scatterscope did not write.

    ``path`` may not lie inside any of ``inputs``; an existing file is
    replaced only with ``force`` and only when its first 400 characters hold
    ``signature``, which every file of that kind the tool writes carries.

    Raises
    ------
    OutputError
    """
    target = _absolute(path)
    _apart(path, target, inputs, "file")
    if not target.parent.is_dir():
        raise OutputError(f"{path}: --out's folder {target.parent} does not exist")
    if target.is_dir():
        raise OutputError(f"{path}: --out is a folder; give a file name")
    if target.exists():
        if not force:
            raise OutputExistsError(f"{path}: --out exists; use --force to replace it")
        if target.is_symlink() or signature not in target.read_text(errors="replace")[:400]:
            raise OutputError(f"{path}: --force replaces only a file scatterscope wrote; this one is kept")
    return target


def write_file(path, data):
    """``path`` holds ``data`` (text or bytes) or is left as it was: written beside it, then renamed over it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
        os.replace(tmp, path)
        _completed.append(path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def mark(folder, written_by="scatterscope"):
    """Write ``MARKER`` into ``folder``: scatterscope wrote it, so ``--force`` may replace it."""
    (Path(folder) / MARKER).write_text(json.dumps({"format": "scatterscope-output/1", "written_by": written_by}) + "\n")


@contextmanager
def output_folder(path, *, force=False, inputs=()):
    """Yield a temporary folder that becomes ``path`` only if the block succeeds.

    ``check_output`` is applied first. Nothing half-written is ever left at
    ``path``: the temporary folder (and any parent folder made for it) is
    removed on every exit but success, an interrupt included. An existing
    ``path`` is replaced only after the new one is complete.
    """
    target = check_output(path, force=force, inputs=inputs)
    made = [p for p in reversed(target.parents) if not p.exists()]
    tmp = old = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
        yield tmp
        mark(tmp)
        if target.exists():
            old = target.with_name(f".{target.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            target.rename(old)
        tmp.rename(target)
        tmp = None
        _completed.append(target)
    finally:
        if old is not None and old.exists():  # an interrupt between the renames puts the previous one back
            if target.exists():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.rename(target)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            for parent in reversed(made):
                with contextlib.suppress(OSError):
                    parent.rmdir()


def write_tiff(path, image, rgb=False):
    """Write a float32, linear TIFF: grey pages, or one RGB image ``(rows, cols, 3)`` with ``rgb``."""
    import tifffile

    tifffile.imwrite(path, np.asarray(image, dtype=np.float32), photometric="rgb" if rgb else "minisblack")


def write_png(path, image):
    """Write an 8- or 16-bit PNG exactly as given (no gamma, no resampling)."""
    import imageio.v3 as iio

    iio.imwrite(path, np.ascontiguousarray(image))


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def write_toml(path, mapping):
    """Write ``toml_text(mapping)`` to ``path``."""
    Path(path).write_text(toml_text(mapping), encoding="utf-8")


def toml_text(mapping, comment=()):
    """Numbers, strings, lists of them and tables (nested: ``[camera.rectify]``) as TOML, ``None`` values left out,
    after the ``comment`` lines."""
    def lines(items):
        return [f"{k} = {_toml_value(v)}" for k, v in items if v is not None and not isinstance(v, dict)]

    def tables(prefix, items):
        out = []
        for name, table in items:
            if isinstance(table, dict):
                out += ["", f"[{prefix}{name}]"] + lines(table.items()) + tables(f"{prefix}{name}.", table.items())
        return out

    text = [f"# {line}" for line in comment] + lines(mapping.items()) + tables("", mapping.items())
    return "\n".join(text).lstrip("\n") + "\n"


def write_lightfield(path, bounces, sigma_s, *, pixel_size=1.0, attrs=None):
    """Write the bounce light fields ``L_k`` of a ``Bounces`` result to HDF5.

    Datasets: ``L`` (bounce, theta, y, x), float32, radiance averaged over
    each pixel and direction bin, per unit beam irradiance; ``theta`` (rad),
    ``x`` and ``y`` (pixel-centre coordinates of the camera image, px),
    ``bounce`` (1..K), ``images`` (bounce, y, x), and ``beam`` (fluence of ``L_0``;
    the plane model's). A slab's ``L`` is its azimuthal fluence (``SlabBounces``).
    ``sigma_s`` is 1/px, the models' unit; attribute ``pixel_size`` is a
    pixel's length in the length of ``attrs["unit"]`` (mm for 1/mm).
    """
    import h5py

    geo = bounces.geometry
    x0, y0, x1, y1 = geo.region
    with h5py.File(path, "w") as f:
        d = f.create_dataset("L", data=bounces.lightfields(sigma_s), compression="gzip", shuffle=True)
        d.attrs["axes"] = ["bounce", "theta", "y", "x"]
        d.attrs["units"] = ("radiance per unit beam irradiance, averaged over pixel and direction bin (1/(px rad))"
                            if hasattr(bounces, "beam") else "fluence per unit beam irradiance, integrated over the "
                            "depth and the polar angle, per radian of azimuth, averaged over each pixel (1/rad)")
        f.create_dataset("theta", data=bounces.angles).attrs["units"] = "rad, travel direction, 0 = +x, pi/2 = +y"
        f.create_dataset("x", data=np.arange(x0, x1) + 0.5).attrs["units"] = "px, pixel-centre column coordinate"
        f.create_dataset("y", data=np.arange(y0, y1) + 0.5).attrs["units"] = "px, pixel-centre row coordinate"
        f.create_dataset("bounce", data=np.arange(1, bounces.n_bounces + 1))
        f.create_dataset("images", data=bounces.images(sigma_s).astype(np.float32)).attrs["units"] = \
            "I_k integrated over each pixel, unit beam irradiance per px of width"
        f.attrs["region"] = list(geo.region)
        f.attrs["sigma_t_per_px"] = bounces.sigma_t
        f.attrs["sigma_s_per_px"] = float(sigma_s)
        if hasattr(bounces, "beam"):  # the plane model's
            f.create_dataset("beam", data=bounces.beam.astype(np.float32)).attrs["units"] = \
                "px^2, fluence of L_0 integrated over each pixel"
            f.attrs["g"], f.attrs["phase"] = bounces.phase.g, bounces.phase.variant
        else:
            f.attrs["g"], f.attrs["phase"] = bounces.g, "henyey-greenstein 3-D"
        f.attrs["pixel_size"] = pixel_size
        for key, value in (attrs or {}).items():
            f.attrs[key] = value
