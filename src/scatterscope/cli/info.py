"""``scatterscope info``: check a capture and say what it holds and what to do about it."""

from __future__ import annotations

from ..analysis import analysis_binning
from ..capture import read_capture, survey
from ..report import centre_text


def add_parsers(sub):
    i = sub.add_parser("info", help="check a capture folder and summarise what it holds")
    i.add_argument("capture", help="capture folder (with capture.toml)")


def _survey_text(cap, surveys):
    """The summary ``info`` prints: what the capture holds and what to do about it.

    ``surveys`` holds ``(position_mm, Survey)`` per cross-section (one, at ``None``, unless swept).
    """
    geo = cap.geometry
    channels = {1: "grey", 3: "RGB"}[cap.channels]
    lines = [
        f"capture {cap.folder}: {len(cap.images)} {cap.kind} images (width {cap.width_px:g} px, step {cap.shift_px:g} px)"
        + (", full image" if cap.full else ", no full image"),
        f"  frames {cap.shape[1]} x {cap.shape[0]} px, {cap.bit_depth}-bit {cap.dtype.name}, {channels}"
        + (f", {cap.pixel_size_mm:g} mm per pixel" if cap.pixel_size_mm else ", no pixel size (coefficients per pixel)"),
        f"  region {list(geo.region)}, entry {[list(p) for p in geo.entry]}, direction {geo.direction_deg:g} deg, "
        f"beam {geo.beam_width:.4g} px wide over {surveys[0][1].beam_pixels} pixels",
        f"  camera black level {cap.camera_black:g}, saturation {cap.saturation}, projector black level {cap.projector_black:g}",
    ]
    fixes = ([f"dark frames ({len(cap.dark)})"] if cap.dark else []) + (["flat field"] if cap.flat else []) \
        + ([f"response {cap.response}"] if cap.response != "linear" else []) \
        + ([f"rectified from {cap.raw_shape[1]} x {cap.raw_shape[0]} raw px"] if cap.rectify else []) \
        + ([f"{centre_text(cap.rectify.camera_mm)} (the slab model sees each pixel along its line toward it)"]
           if cap.rectify and cap.rectify.camera_mm else [])
    if fixes:
        lines.append("  camera corrections: " + ", ".join(fixes))
    if cap.height_mm is not None:
        lines.append(f"  medium height {cap.height_mm:g} mm" + (f", light sheet {list(cap.sheet_mm)} mm" if cap.sheet_mm else ""))
    if cap.sweep is not None:
        lines.append(f"  swept: {len(cap.sweep)} cross-sections at {[pos for pos, _, _ in cap.sweep]} mm")
    else:
        factor = analysis_binning(cap)
        lines.append("  analyze fits every pixel of the region" if factor == 1 else
                     f"  analyze bins {factor} x {factor}: {geo.nx // factor} x {geo.ny // factor} px, stripes "
                     f"{cap.width_px / factor:.3g} px wide (--binning N to choose)")
    warn = []
    for pos, sv in surveys:
        where = "" if pos is None else f"at {pos:g} mm, "
        for c in range(cap.channels):
            name = f"{where}channel {c}" + (f" ({'RGB'[c]})" if cap.channels == 3 else "")
            lines.append(f"  {name}: " + _channel_text(sv, c, cap.projector_black))
            warn += [f"{name}: {w}" for w in _channel_warnings(sv, c, cap.projector_black)]
    return "\n".join(lines + [f"  warning: {w}" for w in warn] + (["  ok: no problems found"] if not warn else []))


def _channel_text(sv, c, black):
    ratio = "" if sv.mean_over_full is None else f", pattern mean / full {sv.mean_over_full[c]:.3f} (expected {(1 + black) / 2:.3f})"
    return (f"peak {sv.peak[c]:g}, {sv.dark[c]} dark and {sv.saturated[c]} saturated pixels, "
            f"stripe contrast {sv.contrast[c]:.3f}{ratio}")


def _channel_warnings(sv, c, black):
    if sv.saturated[c]:
        yield f"{sv.saturated[c]} pixels saturated; they are masked; lower the exposure to use them"
    if not sv.contrast[c] > 0.1:
        yield f"stripe contrast {sv.contrast[c]:.3f} is low; widen the stripes or refocus the projector"
    if sv.mean_over_full is not None and abs(sv.mean_over_full[c] - (1 + black) / 2) > 0.05:
        yield "pattern images do not average to half the full image; check the order, exposure or light.black_level"


def info(args):
    cap = read_capture(args.capture)
    print(_survey_text(cap, [(pos, survey(part)) for pos, part in cap.slices()]))
