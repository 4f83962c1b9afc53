"""A measured medium for a renderer: Mitsuba 3 (XML, a Python dict, JSON) and pbrt-v4 (``MakeNamedMedium``).

Both take the analysis' ``result.json`` record in 1/mm and carry a comment
with the 95 % intervals and the capture the estimates came from. Renderers
take one Henyey-Greenstein ``g``; a colour result's channels are averaged,
and ``Export.note`` says so when their intervals do not overlap.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from . import __version__

__all__ = ["FORMATS", "UNITS", "Export", "medium_of", "mitsuba_dict", "mitsuba_xml", "pbrt_statement", "export_text"]

FORMATS = ("mitsuba3", "pbrt-v4")
UNITS = {"mm": 1.0, "m": 1000.0}  # the scene unit, and the scale from 1/mm to its inverse


@dataclass(frozen=True)
class Export:
    """The exported medium: per channel ``sigma_t`` (1/mm) and ``albedo``, one ``g``, and the comment lines."""

    sigma_t: tuple[float, ...]
    albedo: tuple[float, ...]
    g: float
    scale: float
    comment: tuple[str, ...]
    note: str | None = None


def _g(channels):
    """One ``g`` for the renderer, and a note when the channels' 95 % intervals share no value."""
    values = [ch["g"] for ch in channels]
    g = sum(values) / len(values)
    lows, highs = [ch["intervals_95"]["g"][0] for ch in channels], [ch["intervals_95"]["g"][1] for ch in channels]
    if max(lows) > min(highs):
        return g, (f"the channels' g differ beyond their 95 % intervals ({', '.join(f'{v:.3f}' for v in values)}); "
                   f"the renderer takes one, their mean {g:.4f}")
    return g, None


def medium_of(record, unit="mm"):
    """The ``Export`` of an analysis' ``result.json`` record in the scene unit ``unit`` ("mm" or "m").

    Raises
    ------
    ValueError
        The record's coefficients are not in 1/mm (a capture without a pixel
        size), or the unit is unknown.
    """
    if unit not in UNITS:
        raise ValueError(f"--unit must be one of {', '.join(UNITS)}, got {unit!r}")
    if record.get("unit") != "1/mm":
        raise ValueError(f"its coefficients are in {record.get('unit')!r}, not 1/mm: the capture gives no pixel size "
                         "(camera.pixel_size_mm), so no renderer's unit can be given")
    channels = record["channels"]
    g, note = _g(channels)
    names = ["R", "G", "B"] if len(channels) == 3 else ["grey"]
    comment = [f"scatterscope {__version__}: the medium measured from the capture {record.get('capture')!r} "
               f"({record.get('model')} model), coefficients in 1/mm times scale {UNITS[unit]:g} for a scene in {unit}"]
    for name, ch in zip(names, channels):
        iv = ch["intervals_95"]
        comment.append(f"{name}: sigma_t {ch['sigma_t']:.5g} /mm [{iv['sigma_t'][0]:.5g}, {iv['sigma_t'][1]:.5g}], "
                       f"albedo {ch['albedo']:.4f} [{iv['albedo'][0]:.4f}, {iv['albedo'][1]:.4f}], "
                       f"g {ch['g']:.4f} [{iv['g'][0]:.4f}, {iv['g'][1]:.4f}] (95 %)")
    if note:
        comment.append(note)
    return Export(tuple(ch["sigma_t"] for ch in channels), tuple(ch["albedo"] for ch in channels), g, UNITS[unit],
                  tuple(comment), note)


def _spectrum(values):
    return values[0] if len(values) == 1 else {"type": "rgb", "value": list(values)}


def _mitsuba_sigma_t(medium):
    """``sigma_t`` and ``scale`` for Mitsuba 3, whose RGB values must lie in [0, 1]: a colour ``sigma_t`` over its
    largest channel, that channel in ``scale`` (``sigma_t * scale`` is the extinction in the scene unit)."""
    if len(medium.sigma_t) == 1:
        return medium.sigma_t, medium.scale
    top = max(medium.sigma_t)
    return tuple(t / top for t in medium.sigma_t), medium.scale * top


def mitsuba_dict(medium):
    """Mitsuba 3's ``homogeneous`` medium with an ``hg`` phase, for ``mitsuba.load_dict``."""
    sigma_t, scale = _mitsuba_sigma_t(medium)
    return {"type": "homogeneous", "sigma_t": _spectrum(sigma_t), "albedo": _spectrum(medium.albedo),
            "scale": scale, "phase": {"type": "hg", "g": medium.g}}


def _xml_value(name, values):
    if len(values) == 1:
        return f'<float name="{name}" value="{values[0]!r}"/>'
    return f'<rgb name="{name}" value="{", ".join(repr(v) for v in values)}"/>'


def _mitsuba_comment(medium):
    rgb = ["Mitsuba's RGB values lie in [0, 1]: sigma_t is over its largest channel, which scale carries"]
    return list(medium.comment) + (rgb if len(medium.sigma_t) == 3 else [])


def mitsuba_xml(medium, medium_id="scatterscope_medium"):
    """The same medium as a Mitsuba 3 XML fragment (its root a ``<medium>``, loadable by ``mitsuba.load_file``)."""
    comment = "\n".join(f"     {line.replace('--', '-')}" for line in _mitsuba_comment(medium))
    sigma_t, scale = _mitsuba_sigma_t(medium)
    return (f"<!--\n{comment}\n-->\n"
            f'<medium version="3.0.0" type="homogeneous" id="{medium_id}">\n'
            f"    {_xml_value('sigma_t', sigma_t)}\n"
            f"    {_xml_value('albedo', medium.albedo)}\n"
            f'    <float name="scale" value="{scale!r}"/>\n'
            f'    <phase type="hg">\n        <float name="g" value="{medium.g!r}"/>\n    </phase>\n'
            "</medium>\n")


def pbrt_statement(medium, name="scatterscope"):
    """pbrt-v4's ``MakeNamedMedium`` of a ``homogeneous`` medium: ``sigma_a``, ``sigma_s`` in 1/mm, ``g``, ``scale``."""
    rgb = [medium.sigma_t * 3, medium.albedo * 3] if len(medium.sigma_t) == 1 else [medium.sigma_t, medium.albedo]
    sigma_s = [t * a for t, a in zip(*rgb)]
    sigma_a = [t - s for t, s in zip(rgb[0], sigma_s)]

    def floats(values):
        return " ".join(repr(float(v)) for v in values)

    return ("".join(f"# {line}\n" for line in medium.comment)
            + f'MakeNamedMedium "{name}"\n    "string type" [ "homogeneous" ]\n'
            f'    "rgb sigma_a" [ {floats(sigma_a)} ]\n    "rgb sigma_s" [ {floats(sigma_s)} ]\n'
            f'    "float g" [ {medium.g!r} ]\n    "float scale" [ {medium.scale!r} ]\n')


def export_text(medium, fmt, suffix):
    """The file's text for format ``fmt`` and the output file's suffix (Mitsuba 3: .xml, .py or .json)."""
    if fmt == "pbrt-v4":
        return pbrt_statement(medium)
    if suffix == ".xml":
        return mitsuba_xml(medium)
    if suffix == ".json":
        return json.dumps({"scatterscope": _mitsuba_comment(medium), "medium": mitsuba_dict(medium)}, indent=1) + "\n"
    if suffix == ".py":
        return ("".join(f"# {line}\n" for line in _mitsuba_comment(medium))
                + f"# mitsuba.load_dict(MEDIUM), or MEDIUM as a shape's interior\nMEDIUM = {mitsuba_dict(medium)!r}\n")
    raise ValueError(f"--format mitsuba3 writes .xml, .py or .json, not {suffix or 'a file without a suffix'!r}")
