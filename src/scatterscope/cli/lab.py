"""The virtual lab: ``scatterscope simulate`` and ``scatterscope plan``."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..capture import Capture, read_capture, write_capture
from ..limits import LIMITS
from ..media import preset
from ..plan import width_study
from ..separate import ESTIMATORS
from ..simulate import Rig, default_geometry, simulate_colour, simulate_sweep
from ..store import check_output, output_folder, write_tiff
from ..viz import plot_width_study
from ._args import UsageError, blur, count, index_arg, medium_args, medium_in_px, number, pair, size, stripe_width, triple


def add_parsers(sub):
    sm = sub.add_parser("simulate", help="simulate a capture folder (and its truth/) with the plane or slab model and a realistic rig")
    medium_args(sm, required=False)
    pr = sm.add_argument_group("a published medium instead (an RGB capture; `scatterscope media list`)")
    pr.add_argument("--preset", help='preset name, e.g. "White Grapefruit Juice"; --g overrides its g (needed for Jensen et al.)')
    pr.add_argument("--concentration", type=number, default=1.0,
                    help="volume fraction of the preset in water: sigma_s and sigma_a scale with it (default 1, undiluted)")
    tank = sm.add_argument_group("the forward model")
    tank.add_argument("--model", choices=("plane", "slab"), default="plane",
                      help="the paper's plane (default) or the finite-height tank, by Monte Carlo")
    tank.add_argument("--height", type=number, help="slab: depth of the liquid, mm (medium.height_mm; default from --like)")
    tank.add_argument("--sheet", type=pair, metavar="Z0,Z1",
                      help="slab: heights between which the light enters, mm (light.sheet_mm; default the whole depth)")
    tank.add_argument("--photons", type=count("photons"), default=4_000_000,
                      help=f"slab: Monte Carlo photons for all the images (default 4e6, at most {LIMITS['photons']:g})")
    index_arg(tank)
    sw = sm.add_argument_group("a swept 3-D object instead of one medium (paper Sec. 4.2)")
    sw.add_argument("--slice", type=triple, action="append", metavar="SIGMA_T,ALBEDO,G",
                    help="one cross-section of the object; repeat for each (replaces --sigma-t/--albedo/--g)")
    sw.add_argument("--slice-spacing", type=number, default=1.0, help="distance between cross-sections, mm (default 1)")
    _simulate_args(sm)
    sm.add_argument("--out", type=Path, required=True, help="output capture folder")
    sm.add_argument("--force", action="store_true", help="replace an existing output folder")

    pl = sub.add_parser("plan", help="stripe-width study (paper Fig. 10): simulate, separate and score widths 1..11 px")
    medium_args(pl)
    _geometry_args(pl)
    _rig_args(pl)
    pl.add_argument("--widths", type=count("shifts"), nargs="+", default=list(range(1, 12)), help="stripe widths, px (default 1..11)")
    pl.add_argument("--estimator", choices=ESTIMATORS, default="minmax", help="separation estimator to plan for (default minmax)")
    pl.add_argument("--out", type=Path, required=True, help="output folder (plan.json, width_study.png/.svg)")
    pl.add_argument("--force", action="store_true", help="replace an existing output folder")
    pl.set_defaults(width=None, shifts=None, kind=None)


def _simulate_args(p):
    g = _geometry_args(p)
    g.add_argument("--width", type=stripe_width, help="lit stripe width along the entry, px (default 4; at least 0.5)")
    g.add_argument("--shifts", type=count("shifts"), help=f"pattern images over one period (default 8, at most {LIMITS['shifts']})")
    g.add_argument("--kind", choices=("stripes", "sine"), help="pattern kind (default stripes)")
    _rig_args(p)


def _geometry_args(p):
    g = p.add_argument_group("capture geometry (default: an 80x60 tank of 0.5 mm pixels lit from the left, like the Mitsuba captures)")
    g.add_argument("--like", type=Path, help="copy geometry, pixel size and patterns from this capture (its capture.toml)")
    g.add_argument("--size", type=size("simulate_pixels"), default=(80, 60),
                   help=f"frame WIDTHxHEIGHT in pixels (default 80x60, at most {LIMITS['simulate_pixels']:g} px)")
    g.add_argument("--pixel-size", type=number, default=0.5, help="mm per pixel (default 0.5); 0 for coefficients per pixel")
    g.add_argument("--direction", type=number, help="ray direction, degrees (0 = +x, 90 = +y; default 0)")
    return g


def _rig_args(p):
    r = p.add_argument_group("rig (each effect switchable)")
    r.add_argument("--projector-black", type=number, default=Rig.projector_black,
                   help="light in black stripes, fraction of white (default 0.01)")
    r.add_argument("--blur", type=blur, default=Rig.blur_px,
                   help=f"projector defocus, Gaussian sigma across the stripes, px (default 0.5, at most {LIMITS['blur']:g})")
    r.add_argument("--peak", type=number, default=Rig.peak,
                   help="brightest full-illumination pixel, fraction of the camera range (default 0.8; > 1 saturates)")
    r.add_argument("--bits", type=int, choices=(8, 16, 32), default=Rig.bits,
                   help="8- or 16-bit integer, or 32-bit float TIFF (default 16)")
    r.add_argument("--full-well", type=number, default=Rig.full_well, help="electrons at full range (default 20000)")
    r.add_argument("--read-noise", type=number, default=Rig.read_noise, help="read noise, electrons rms (default 5)")
    r.add_argument("--camera-black", type=number, default=None,
                   help="raw value of a black pixel, DN (default: a pedestal of 4 read-noise deviations, so that "
                        "the read noise of dark pixels is not clipped at 0)")
    r.add_argument("--no-noise", action="store_true", help="no shot or read noise")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def _rig(args):
    try:
        return Rig(args.projector_black, args.blur, args.peak, args.bits, args.full_well, not args.no_noise,
                   0.0 if args.no_noise else args.read_noise, args.camera_black, args.seed)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None


def _described_capture(args, rig, slices=1):
    """The capture ``simulate`` will write: geometry from ``--like`` or ``--size``, the rig's camera.

    With ``slices > 1`` it is swept: ``slices`` stripe sets ``--slice-spacing`` mm apart.
    """
    like = read_capture(args.like, images=False) if args.like else None
    if like is not None and args.direction is not None:
        raise UsageError("simulate: --direction conflicts with --like (the capture fixes the geometry)")
    if args.pixel_size < 0:
        raise UsageError(f"simulate: --pixel-size must be >= 0 mm, got {args.pixel_size}")
    try:
        geometry = like.geometry if like else default_geometry(args.size, args.direction or 0.0)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None
    kind = args.kind or (like.kind if like else "stripes")
    shifts = args.shifts or (len(like.images) if like else 8)
    if shifts < (3 if kind == "sine" else 2):
        raise UsageError(f"simulate: --shifts {shifts}: {kind} need at least {3 if kind == 'sine' else 2} images per period")
    if not geometry.beam_mask().any():
        raise UsageError(f"simulate: rays at --direction {geometry.direction_deg:g} deg cross no pixel of the tank")
    stem = "stripe" if kind == "stripes" else "sine"
    prefix = [f"s{i:02d}_" for i in range(slices)] if slices > 1 else [""]
    sets = [(tuple(args.out / f"{p}{stem}_{k:02d}.tiff" for k in range(shifts)), args.out / f"{p}full.tiff") for p in prefix]
    sweep = None if slices == 1 else tuple((i * args.slice_spacing, *s) for i, s in enumerate(sets))
    return Capture(
        args.out, geometry, like.pixel_size_mm if like else (args.pixel_size or None),
        camera_black=rig.camera_black, saturation=None if rig.bits == 32 else rig.range,
        projector_black=rig.projector_black, height_mm=_given(args, "height", like, "height_mm"),
        sheet_mm=_given(args, "sheet", like, "sheet_mm"), kind=kind,
        width_px=args.width if args.width is not None else (like.width_px if like else 4.0),
        images=sets[0][0], full=sets[0][1], source="patterns" if sweep is None else "sweep", sweep=sweep)


def _given(args, name, like, key):
    """A tank dimension from the command line, else from ``--like``, else ``None``."""
    value = getattr(args, name, None)
    return value if value is not None else (getattr(like, key) if like else None)


def _tank(args, described):
    """The ``Slab`` of ``--model slab`` in px (``None`` for the plane), refused where the capture cannot say it."""
    if getattr(args, "model", "plane") == "plane":
        return None
    if described.height_mm is None or described.pixel_size_mm is None:
        raise UsageError("simulate: --model slab needs --height (mm) and a pixel size (--pixel-size > 0), or --like a capture with them")
    from ..analysis import capture_slab

    try:
        return capture_slab(described, args.refractive_index)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc} (--height {described.height_mm:g} mm, --sheet {described.sheet_mm})") from None


def _write_simulation(folder, described, sims, media, rig, seconds, slab=None, photons=None, preset=None):
    """The capture folder and its ``truth/``: parameters and true images in DN above black.

    A swept capture's truth images are multi-page TIFFs, one page per cross-section. A colour
    capture (``preset``: its name and concentration) has one simulation of three channels,
    ``media`` R, G, B, and truth per channel.
    """
    images = {}
    for (_, part), sim in zip(described.slices(), sims):
        images.update(zip(part.images, sim.frames))
        images[part.full] = sim.full
    write_capture(folder, described, images)
    truth = folder / "truth"
    truth.mkdir()
    sim = sims[0]
    if len(sims) == 1:
        for k, image in enumerate(sim.bounces[:6], start=1):
            write_tiff(truth / f"bounce_{k}.tiff", image, rgb=preset is not None)
    for name in ("single", "multiple", "all"):
        pages = [s.bounces.sum(axis=0) if name == "all" else getattr(s, name) for s in sims]
        write_tiff(truth / f"{name}.tiff", pages[0] if len(pages) == 1 else np.stack(pages), rgb=preset is not None)
    record = {
        "format": "scatterscope-truth/1", "model": "plane" if slab is None else "slab",
        "phase": "paper" if slab is None else "henyey-greenstein 3-D", "unit": described.unit,
        **(_medium_record(media[0], described.to_px(1.0)) if preset is None else
           {"preset": preset, "channels": [{"channel": c, **_medium_record(m, described.to_px(1.0))} for c, m in zip("RGB", media)]}),
        "scale_dn_per_unit_light": sim.scale, "bounces_rendered": int(sim.bounces.shape[0]),
        "energy_per_bounce": (sim.bounces.sum(axis=(1, 2)) / sim.bounces.sum(axis=(0, 1, 2))).tolist(),
        "rig": asdict(rig),
        "patterns": {"kind": described.kind, "width_px": described.width_px, "shift_px": described.shift_px,
                     "shifts": [p.shift for p in sim.patterns]},
        "truth_files": {"bounce_k.tiff": "light scattered exactly k times (k <= 6), full illumination, noise-free",
                        "single.tiff": "= bounce_1", "multiple.tiff": "all orders >= 2", "all.tiff": "all orders"},
        "seconds": round(seconds, 3),
    }
    if slab is not None:
        record["slab"] = {"height_mm": described.height_mm, "sheet_mm": described.sheet_mm, "refractive_index": slab.index,
                          "photons": photons,
                          "note": "truth images carry the Monte Carlo's noise"}
    if described.sweep is not None:
        record["sweep"] = [{"position_mm": pos, **_medium_record(m, described.to_px(1.0))}
                           for (pos, _, _), m in zip(described.sweep, media)]
        record["truth_files"] = {"single.tiff, multiple.tiff, all.tiff": "one page per cross-section, in sweep order"}
    (truth / "truth.json").write_text(json.dumps(record, indent=1) + "\n")


def _medium_record(medium, per_unit):
    return {**{name: getattr(medium, name) / per_unit for name in ("sigma_t", "sigma_s", "sigma_a", "reduced_sigma_s")},
            "albedo": medium.albedo, "g": medium.g,
            **{f"{name}_per_px": getattr(medium, name) for name in ("sigma_t", "sigma_s", "sigma_a")}}


def _inputs(args):
    """The capture folder of ``--like``, which no output may touch."""
    return [] if args.like is None else [args.like.parent if args.like.suffix == ".toml" else args.like]


def plan_widths(args):
    check_output(args.out, force=args.force, inputs=_inputs(args))
    rig = _rig(args)
    described = _described_capture(args, rig)
    medium = medium_in_px(described, args.sigma_t, args.albedo, args.g)
    start = time.perf_counter()
    try:
        study = width_study(medium, described.geometry, rig, args.widths, estimator=args.estimator)
    except ValueError as exc:
        raise UsageError(f"plan: {exc}") from None
    with output_folder(args.out, force=args.force, inputs=_inputs(args)) as tmp:
        plot_width_study(study, tmp / "width_study", blur=rig.blur_px)
        record = {"format": "scatterscope-plan/1", "unit": described.unit, "sigma_t": args.sigma_t, "albedo": args.albedo,
                  "g": args.g, "rig": asdict(rig), "estimator": args.estimator,
                  "widths_px": study.widths.tolist(), "single_error": study.single_error.tolist(),
                  "multiple_error": study.multiple_error.tolist(), "single_bias": study.single_bias.tolist(),
                  "recommended_width_px": study.recommended,
                  "seconds": round(time.perf_counter() - start, 3)}
        (tmp / "plan.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"stripe-width study, {args.estimator} separation, blur {rig.blur_px:g} px (relative L2 over the beam):")
    print(" width px   I1 error   IM error   mean    I1 bias")
    for w, e1, em, e, b in zip(study.widths, study.single_error, study.multiple_error, study.error, study.single_bias):
        mark = "  <- recommended" if w == study.recommended else ""
        print(f" {w:8g}   {e1:8.3f}   {em:8.3f}   {e:5.3f}   {b:+7.3f}{mark}")
    print(" (I1 bias < 0: blur washes the stripes out; > 0: the stripe's own multiple scattering leaks in)")
    print(f"recommended stripe width: {study.recommended:g} px; wrote plan.json and width_study.png/.svg to {args.out}")


def _preset_media(args, described):
    """The R, G, B media of ``--preset`` at ``--concentration``, 1/px."""
    if args.slice or args.sigma_t is not None or args.albedo is not None:
        raise UsageError("simulate: --preset gives the medium; drop --slice, --sigma-t and --albedo (--g may override its g)")
    if described.pixel_size_mm is None:
        raise UsageError("simulate: --preset's coefficients are in 1/mm; give --pixel-size > 0 mm")
    try:
        chosen = preset(args.preset)
    except KeyError as exc:
        raise UsageError(f"simulate: --preset: {exc.args[0]}") from None
    if chosen.g is None and args.g is None:
        raise UsageError(f"simulate: --preset {args.preset!r}: Jensen et al. publish only sigma_s (1 - g), so g is "
                         "not known; give --g")
    try:
        media = chosen.media(args.concentration, args.g)
    except ValueError as exc:
        raise UsageError(f"simulate: --preset / --concentration: {exc}") from None
    in_px = []
    for name, m in zip("RGB", media):
        if m.albedo <= 0:
            raise UsageError(f"simulate: --preset {args.preset!r}: its {name} channel scatters nothing (sigma_s = 0), "
                             "so the camera would see nothing there")
        try:
            in_px.append(medium_in_px(described, m.sigma_t, m.albedo, m.g))
        except UsageError as exc:
            raise UsageError(f"simulate: --preset {args.preset!r} at --concentration {args.concentration:g}, "
                             f"channel {name}: {exc}") from None
    return in_px


def _media(args):
    """The coefficients of each cross-section: ``--slice`` values, or the one medium."""
    given = [v is not None for v in (args.sigma_t, args.albedo, args.g)]
    if args.slice and any(given):
        raise UsageError("simulate: give --slice for a swept object or --sigma-t/--albedo/--g for one medium, not both")
    if not args.slice and not all(given):
        raise UsageError("simulate: needs --sigma-t, --albedo and --g (or --slice for each cross-section of an object)")
    if args.slice and args.slice_spacing <= 0:
        raise UsageError(f"simulate: --slice-spacing must be > 0 mm, got {args.slice_spacing}")
    return args.slice or [(args.sigma_t, args.albedo, args.g)]


def simulate_capture(args, inner=None):
    """``scatterscope simulate``; with ``inner`` the capture is written to ``--out/inner`` inside a new ``--out``."""
    rig = _rig(args)
    values = None if args.preset else _media(args)
    inputs = _inputs(args)
    check_output(args.out, force=args.force, inputs=inputs)
    described = _described_capture(args, rig, slices=1 if values is None else len(values))
    media = _preset_media(args, described) if values is None else [medium_in_px(described, *v) for v in values]
    slab = _tank(args, described)
    options = {"width": described.width_px, "shifts": len(described.images), "kind": described.kind, "rig": rig, "slab": slab,
               "photons": args.photons}
    try:
        start = time.perf_counter()
        sims = [simulate_colour(media, described.geometry, **options)] if values is None else \
            simulate_sweep(media, described.geometry, **options)
    except ValueError as exc:
        raise UsageError(f"simulate: {exc}") from None
    with output_folder(args.out, force=args.force, inputs=inputs) as tmp:
        if inner is not None:
            (tmp / inner).mkdir()
        _write_simulation(tmp if inner is None else tmp / inner, described, sims, media, rig,
                         seconds=time.perf_counter() - start, slab=slab, photons=args.photons,
                         preset=None if values is not None else {"name": preset(args.preset).name,
                                                                  "concentration": args.concentration})
    where = f" at {len(sims)} cross-sections" if len(sims) > 1 else ""
    print(f"simulated {len(sims[0].frames)} {described.kind} images{where} ({sims[0].bounces.shape[0]} bounces, "
          f"scale {sims[0].scale:.4g} DN per unit light) into {args.out}; truth in {args.out / 'truth'}")
