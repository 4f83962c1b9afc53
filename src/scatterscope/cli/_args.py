"""Argument types and the checks every command shares."""

from __future__ import annotations

import argparse

from ..medium import Medium


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return w, h


def number(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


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
    try:
        return Medium(sigma_t, albedo, g).scaled(info.to_px(1.0))
    except ValueError as exc:
        raise UsageError(f"bad medium: {exc}") from None


