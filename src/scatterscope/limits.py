"""What an input may make scatterscope allocate or compute, checked before anything is allocated.

Each limit sits well above what a real rig or study needs and far below
what exhausts a workstation (docs/capture.md, "Limits"): a decoded image of
200 megapixels is 1.3 times the largest scientific camera's and a 20000 x
20000 decompression bomb is twice it. ``check_memory`` compares a run's
estimated peak with the memory the machine has free.
"""

from __future__ import annotations

import os

__all__ = ["LIMITS", "LimitError", "check", "check_memory", "available_memory"]

LIMITS = {
    "image_pixels": 200_000_000,  # rows x cols of one decoded image
    "images": 1024,  # pattern images of one capture (or one cross-section)
    "size_pixels": 200_000_000,  # --size WIDTHxHEIGHT of patterns (a projector's frame)
    "simulate_pixels": 16_777_216,  # --size of simulate and plan: 4096 x 4096
    "bounces": 500,  # --bounces: the 500th order of a medium of albedo 0.99 holds 0.7 % of the light
    "angles": 1024,  # --angles: direction bins of the plane solver
    "supersample": 16,  # --supersample: solver cells per pixel side
    "shifts": 256,  # --shifts: pattern images over one period
    "photons": 100_000_000,  # --photons: 1.5 min of render --method mc, 7 of simulate --model slab (2 cores)
    "blur": 100.0,  # --blur, px: beyond a few periods the stripes are washed out
    "sigma_t_px": 20.0,  # extinction per pixel: beyond it the beam dies within 1/20 px of the entry
    "g": 0.99,  # |g|: the phase function's tables resolve lobes down to about 1 degree
    "workers": 1024,  # batch --workers: local worker processes (each of them a Python process, ~150 MB)
    "threads": 1024,  # batch --threads-per-worker
    "analysis_pixels": 76_800,  # the region analyze fits, after its binning (320 x 240): 1.6 GB were measured at 160 x 120
    "binning": 256,  # analyze --binning: pixels per block side
}


class LimitError(ValueError):
    """An input beyond one of ``LIMITS``; the message names the option and the limit."""


def check(name, value, option):
    """Raise ``LimitError`` when ``value`` exceeds ``LIMITS[name]``; returns ``value``."""
    if value > LIMITS[name]:
        raise LimitError(f"{option}: {value:g} is beyond the limit of {LIMITS[name]:g}")
    return value


def available_memory():
    """Bytes of memory the machine has free now (``MemAvailable``), or ``None`` where it cannot tell."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(estimate, what):
    """Raise ``LimitError`` when ``estimate`` bytes exceed the memory free now."""
    free = available_memory()
    if free is not None and estimate > free:
        raise LimitError(f"{what} would need about {estimate / 2**30:.1f} GiB of memory; "
                         f"{free / 2**30:.1f} GiB are free")
