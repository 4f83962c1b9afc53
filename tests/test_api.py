"""The public API: what the package exports, documented (numpydoc Parameters for every argument)."""

import inspect
import re

import pytest

import scatterscope

API = ("analyze", "Result", "read_capture", "Capture", "separate", "simulate", "Slab", "render_slab", "render_bounces",
       "render_mc", "beam_fluence", "Estimate", "CaptureError", "AnalysisError", "LimitError", "OutputError")


def _documented(obj):
    """``(label, callable, docstring)`` of a public function, or a class and each public method of it."""
    if inspect.isfunction(obj):
        return [(obj.__name__, obj, obj.__doc__)]
    if issubclass(obj, Exception):
        return []
    methods = [(f"{obj.__name__}.{m}", f, f.__doc__) for m, f in vars(obj).items()
               if inspect.isfunction(f) and not m.startswith("_")]
    return [(obj.__name__, obj.__init__, obj.__doc__)] + methods


def _undocumented(f, doc):
    names = [p for p in inspect.signature(f).parameters if p not in ("self", "cls")]
    if not names:
        return []
    if not re.search(r"^\s*(Parameters|Attributes)\n\s*-+\n", doc or "", re.M):
        return names
    return [p for p in names if not re.search(rf"^\s*(\**\w+,\s*)*\**{p}\b.*(:|$)", doc, re.M)]


def test_the_package_exports_its_api():
    assert set(API) <= set(scatterscope.__all__)
    assert all(hasattr(scatterscope, name) for name in scatterscope.__all__)


@pytest.mark.parametrize("name", scatterscope.__all__)
def test_every_public_argument_is_documented(name):
    missing = {label: gaps for label, f, doc in _documented(getattr(scatterscope, name)) if (gaps := _undocumented(f, doc))}
    assert not missing


def test_the_renderers_take_medium_then_geometry_then_keywords():
    for render in (scatterscope.render_bounces, scatterscope.render_mc, scatterscope.render_slab, scatterscope.beam_fluence):
        params = list(inspect.signature(render).parameters.values())
        assert [p.name for p in params[:2]] == ["medium", "geometry"], render.__name__
        assert all(p.kind is p.KEYWORD_ONLY for p in params[2:]), render.__name__
