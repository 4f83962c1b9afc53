"""Argument types and the checks every command shares."""

from __future__ import annotations

import argparse
import math

from ..limits import LIMITS
from ..medium import Medium


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def count(limit):
    """An integer from 1 to ``LIMITS[limit]`` (``1e6`` style accepted when whole)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not (math.isfinite(value) and value == int(value)):
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}")
        if value < 1:
            raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
        if value > LIMITS[limit]:
            raise argparse.ArgumentTypeError(f"{text} is beyond the limit of {LIMITS[limit]:g}")
        return int(value)

    parse.__name__ = "count"
    return parse


def size(limit="size_pixels"):
    """``WIDTHxHEIGHT`` of positive integers, at most ``LIMITS[limit]`` pixels."""
    def parse(text):
        try:
            w, h = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}") from None
        if w < 1 or h < 1:
            raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
        if w * h > LIMITS[limit]:
            raise argparse.ArgumentTypeError(f"{text} is {w * h:g} px, beyond the limit of {LIMITS[limit]:g}")
        return w, h

    parse.__name__ = "size"
    return parse


def number(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def stripe_width(text):
    """A stripe width along the entry in px: at least half a pixel (a pixel's footprint resolves no finer)."""
    value = number(text)
    if not 0.5 <= value <= LIMITS["size_pixels"] ** 0.5:
        raise argparse.ArgumentTypeError(f"must lie in [0.5, {LIMITS['size_pixels'] ** 0.5:g}] px, got {text}")
    return value


def blur(text):
    """A projector blur in px: a number from 0 to ``LIMITS["blur"]``."""
    value = number(text)
    if not 0.0 <= value <= LIMITS["blur"]:
        raise argparse.ArgumentTypeError(f"must lie in [0, {LIMITS['blur']:g}] px, got {text}")
    return value


def medium_args(p, required=True):
    p.add_argument("--sigma-t", type=number, required=required, help="extinction coefficient (1/mm with camera.pixel_size_mm, else 1/px)")
    p.add_argument("--albedo", type=number, required=required, help="single-scattering albedo sigma_s / sigma_t, in [0, 1]")
    p.add_argument("--g", type=number, required=required, help="Henyey-Greenstein mean cosine, in (-1, 1)")


def refractive_index(text):
    value = number(text)
    if not value >= 1.0:
        raise argparse.ArgumentTypeError(f"a refractive index is >= 1, got {text!r}")
    return value


def index_arg(p):
    p.add_argument("--refractive-index", type=refractive_index, default=1.0, metavar="N",
                   help="slab: the liquid's index under an air surface (Fresnel, total internal reflection); "
                        "default 1, index-matched (see docs/model.md)")


def _numbers(text, count, example):
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise argparse.ArgumentTypeError(f"expected {example}, got {text!r}")
    return values


def triple(text):
    """``SIGMA_T,ALBEDO,G`` as three numbers."""
    return _numbers(text, 3, "SIGMA_T,ALBEDO,G such as 0.5,0.8,0.3")


def pair(text):
    """``A,B`` as two numbers."""
    return _numbers(text, 2, "two numbers A,B such as 1.5,2.5")


def medium_in_px(info, sigma_t, albedo, g):
    """The medium in 1/px, refused (``UsageError``, naming the option) beyond what can be rendered."""
    try:
        medium = Medium(sigma_t, albedo, g).scaled(info.to_px(1.0))
    except ValueError as exc:
        raise UsageError(f"bad medium: {exc}") from None
    if medium.sigma_t > LIMITS["sigma_t_px"]:
        raise UsageError(f"--sigma-t {sigma_t:g} {info.unit} is {medium.sigma_t:g} per pixel, beyond the limit of "
                         f"{LIMITS['sigma_t_px']:g}: the beam would die within a fraction of a pixel")
    if albedo <= 0.0:
        raise UsageError(f"--albedo {albedo:g}: a medium that scatters nothing shows the camera nothing; give an albedo > 0")
    if abs(g) > LIMITS["g"]:
        raise UsageError(f"--g {g:g}: |g| is beyond the limit of {LIMITS['g']:g} (the phase function's tables "
                         "resolve lobes down to about a degree)")
    return medium


