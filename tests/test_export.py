"""``scatterscope export``: a result's medium for Mitsuba 3 (loaded and rendered by Mitsuba itself) and pbrt-v4."""

import json
import os
import re

import numpy as np
import pytest

from scatterscope import Geometry, Medium
from scatterscope.cli import main
from scatterscope.transport.slab import Slab, render_slab, slab_orders

from conftest import skip_or_fail

GREY = {"sigma_t": 0.5, "albedo": 0.8, "g": 0.3, "intervals_95": {"sigma_t": [0.49, 0.51], "albedo": [0.79, 0.81], "g": [0.28, 0.32]}}


def result_folder(tmp_path, channels, unit="1/mm"):
    """An analysis folder holding only the result.json export reads."""
    folder = tmp_path / "an"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps({"format": "scatterscope-result/1", "unit": unit, "capture": "milk",
                                                    "model": "slab", "channels": channels}))
    return folder


def export(folder, out, *options):
    return main(["export", str(folder), "--out", str(out), *options])


@pytest.fixture(scope="module")
def mi():
    try:
        import mitsuba
    except ImportError:
        skip_or_fail("Mitsuba 3 is not installed (pip install mitsuba, the test extra); the export was not loaded")
    mitsuba.set_variant("scalar_rgb")  # needs no LLVM
    if os.environ.get("PYTEST_XDIST_WORKER"):  # one thread per worker, as the compiled kernels (conftest.py)
        import drjit

        drjit.set_thread_count(1)
    return mitsuba


def test_the_mitsuba_export_loads_with_the_estimates_in_every_form(tmp_path, mi):
    rgb = [dict(GREY, sigma_t=t, albedo=a, g=g) for t, a, g in ((0.52, 0.97, 0.55), (0.55, 0.96, 0.54), (0.81, 0.93, 0.56))]
    for name, channels in (("grey", [GREY]), ("rgb", rgb)):
        folder = result_folder(tmp_path / name, channels)
        for suffix in (".xml", ".json", ".py"):
            out = tmp_path / f"{name}{suffix}"
            assert export(folder, out, "--format", "mitsuba3", "--unit", "m") == 0
            text = out.read_text()
            if suffix == ".xml":
                medium = mi.load_file(str(out))
            elif suffix == ".json":
                medium = mi.load_dict(json.loads(text)["medium"])
            else:
                space = {}
                exec(compile(text, str(out), "exec"), space)
                medium = mi.load_dict(space["MEDIUM"])
            assert "[0.49, 0.51]" in text and "'milk'" in text  # the intervals and the capture, in the comment
            p = mi.traverse(medium)
            sigma_t = np.ravel(np.array(p["sigma_t.value.value"])) * p["scale"]  # 1/m: 1000 x the 1/mm estimates
            np.testing.assert_allclose(sigma_t, [1000 * ch["sigma_t"] for ch in channels], rtol=1e-6, err_msg=suffix)
            np.testing.assert_allclose(np.ravel(np.array(p["albedo.value.value"])), [ch["albedo"] for ch in channels], rtol=1e-6)
            assert p["phase_function.g"] == pytest.approx(np.mean([ch["g"] for ch in channels]), rel=1e-6)


def _tank(mi, medium, depth, spp):
    """A 20 x 15 x 4 mm tank of ``medium`` lit along +x through a slit y in [2.5, 12.5] mm, seen from above (40 x 30 px)."""
    t = mi.ScalarTransform4f

    def plate(y0, y1):  # black, at x = -1 mm, across the whole depth
        return {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 0.0},
                "to_world": t().translate([-1.0, (y0 + y1) / 2, 0.0]) @ t().rotate([0, 1, 0], 90) @ t().scale([50, (y1 - y0) / 2, 1])}

    return mi.load_dict({
        "type": "scene", "integrator": {"type": "volpath", "max_depth": depth, "rr_depth": 1000},
        "sensor": {"type": "orthographic", "to_world": t().look_at(origin=[10, 7.5, 10], target=[10, 7.5, 0], up=[0, 1, 0])
                   @ t().scale([10, 10, 1]),
                   "film": {"type": "hdrfilm", "width": 40, "height": 30, "rfilter": {"type": "box"}, "pixel_format": "luminance"},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "tank": {"type": "cube", "to_world": t().translate([10, 7.5, 2]) @ t().scale([10, 7.5, 2]), "bsdf": {"type": "null"},
                 "interior": medium},
        "sun": {"type": "directional", "direction": [1, 0, 0], "irradiance": 1.0},
        "left": plate(-50, 2.5), "right": plate(12.5, 80)})


def _shares(single, total):
    """Multiple over single scattering in the lit rows, over the tank and over the beam's first 5 mm, and the share
    of single scattering in those 5 mm."""
    s, m = single[5:25], total[5:25] - single[5:25]
    return m.sum() / s.sum(), m[:, :10].sum() / s[:, :10].sum(), s[:, :10].sum() / s.sum()


def test_mitsuba_renders_the_exported_medium_as_scatterscope_does(tmp_path, mi):
    out = tmp_path / "milk.xml"
    assert export(result_folder(tmp_path, [GREY]), out, "--format", "mitsuba3") == 0
    medium = mi.load_file(str(out))
    # Mitsuba: single scattering (max_depth 2) and every order at 1024 samples per pixel (three seed pairs: 1.479-1.502
    # and 1.299-1.320, within 1.2 % of ours); scatterscope: the same tank in px (0.5 mm), I_1 exact, orders to 1e-5
    single, total = (np.array(mi.render(_tank(mi, medium, depth, 1024), seed=seed))[..., 0] for depth, seed in ((2, 1), (-1, 2)))
    m = Medium(0.5 * 0.5, 0.8, 0.3)
    geo, slab = Geometry((0, 0, 40, 30), ((0.0, 5.0), (0.0, 25.0)), 0.0), Slab(8.0)
    ours = render_slab(m, geo, slab=slab, bounces=slab_orders(m, geo, slab=slab, tol=1e-5, most=200), photons=500_000,
                       seed=5).images(m.sigma_s)
    theirs, mine = _shares(single, total), _shares(ours[0], ours.sum(axis=0))
    assert theirs[0] == pytest.approx(mine[0], rel=0.025)  # 1.50 in both; albedo 0.82: 1.58, g 0.35: 1.64, g 0.25: 1.38
    assert theirs[1] == pytest.approx(mine[1], rel=0.025)  # 1.31 near the entry
    assert theirs[2] == pytest.approx(mine[2], abs=0.005)  # 0.917: exp(-sigma_t 5 mm) of the beam's first half


def _pbrt_statements(text):
    """A parser of pbrt-v4's scene syntax, for the test: ``[(directive, name, {"type name": [values]})]``."""
    tokens = re.findall(r'"[^"]*"|\[|\]|[^\s\[\]"]+', re.sub(r"#[^\n]*", "", text))
    statements, i = [], 0
    while i < len(tokens):
        directive, name, params = tokens[i], tokens[i + 1].strip('"'), {}
        i += 2
        while i < len(tokens) and tokens[i].startswith('"'):
            key, i = tokens[i].strip('"'), i + 1
            if tokens[i] == "[":
                end = tokens.index("]", i)
                values, i = tokens[i + 1:end], end + 1
            else:
                values, i = [tokens[i]], i + 1
            kind = key.split()[0]
            params[key] = [v.strip('"') if kind == "string" else float(v) for v in values]
        statements.append((directive, name, params))
    return statements


def test_the_pbrt_export_is_the_statement_a_person_would_write(tmp_path):
    out = tmp_path / "milk.pbrt"
    assert export(result_folder(tmp_path, [GREY]), out, "--format", "pbrt-v4", "--unit", "m") == 0
    expected = '''
        MakeNamedMedium "scatterscope" "string type" "homogeneous"
            "rgb sigma_a" [0.1 0.1 0.1] "rgb sigma_s" [0.4 0.4 0.4]
            "float g" 0.3 "float scale" 1000
    '''
    text = out.read_text()
    assert text.startswith("# scatterscope") and "sigma_t 0.5 /mm [0.49, 0.51]" in text
    (ours,), (theirs,) = _pbrt_statements(text), _pbrt_statements(expected)
    assert ours[:2] == theirs[:2] and ours[2].keys() == theirs[2].keys()
    for key, values in theirs[2].items():
        assert ours[2][key] == (values if key.startswith("string") else pytest.approx(values, rel=1e-12)), key


def test_export_refuses_what_it_cannot_write_and_keeps_what_is_not_its_own(tmp_path, capsys):
    folder = result_folder(tmp_path, [GREY, dict(GREY, g=0.6, intervals_95=dict(GREY["intervals_95"], g=[0.58, 0.62])),
                                      GREY])
    out = tmp_path / "m.pbrt"
    assert export(folder, out, "--format", "pbrt-v4") == 0
    assert "differ beyond their 95 % intervals" in capsys.readouterr().out and "their mean 0.4000" in out.read_text()
    mine = tmp_path / "mine.pbrt"
    mine.write_text("my scene\n")
    for argv, names in (([str(folder), "--out", str(out)], "--force"),
                        ([str(folder), "--out", str(mine), "--force"], "kept"),
                        ([str(folder), "--out", str(folder / "m.pbrt")], "inside the input"),
                        ([str(tmp_path), "--out", str(tmp_path / "n.pbrt")], "result.json")):
        assert main(["export", *argv, "--format", "pbrt-v4"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and names in err[0], err
    assert mine.read_text() == "my scene\n" and not (folder / "m.pbrt").exists()
    assert export(folder, out, "--format", "pbrt-v4", "--force") == 0  # its own file: replaced
    assert export(folder, tmp_path / "m.obj", "--format", "mitsuba3") == 2
    per_px = result_folder(tmp_path / "px", [GREY], unit="1/px")
    assert export(per_px, tmp_path / "p.xml", "--format", "mitsuba3") == 2
    assert "pixel size" in capsys.readouterr().err and not (tmp_path / "p.xml").exists()
