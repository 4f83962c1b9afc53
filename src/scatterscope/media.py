"""Published coefficients of real media (presets), and the medium of a preset at a concentration.

Two sources, both in 1/mm, RGB:

- Narasimhan, Gupta, Donner, Ramamoorthi, Nayar & Jensen, *Acquiring
  Scattering Properties of Participating Media by Dilution*, SIGGRAPH 2006,
  Table 1: extinction ``sigma_t``, absorption ``sigma_a`` (in 1e-2 /mm) and
  Henyey-Greenstein ``g`` of each medium measured diluted, ``V`` ml of it in
  23,000 ml of water. The undiluted medium (concentration 1) is the diluted
  one times ``23000 / V``: single scattering is linear in the concentration,
  the premise of the method. The table here is pbrt-v2's transcription of
  Table 1 (``core/volume.cpp``) with the ``g`` of Mitsuba 0.6
  (``subsurface/mdata.h``); ``V`` is the ratio of pbrt-v4's undiluted
  ``sigma_a`` (``media.cpp``) to the diluted one, and every entry's reduced
  scattering ``sigma_s (1 - g)`` agrees with pbrt-v4's to its 4 to 5 digits
  (``tests/test_media.py`` holds both). The 35 of the paper's 40 media that
  the renderers carry; for the powders ``V`` may stand for another quantity
  than millilitres (the paper's), so their concentrations are the renderers'.
  Neither source gives water's own absorption, so none is added on dilution.
- Jensen, Marschner, Levoy & Hanrahan, *A Practical Model for Subsurface
  Light Transport*, SIGGRAPH 2001: only the reduced scattering coefficient
  ``sigma_s (1 - g)`` and ``sigma_a`` are published, so ``g`` is not known
  and must be given to build a medium. pbrt-v4 and Mitsuba 0.6 carry the same
  12 entries, except Chicken1 and Chicken2, where Mitsuba's red ``sigma_a``
  is a tenth of pbrt's; pbrt's is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .medium import Medium

__all__ = ["Preset", "PRESETS", "CHANNELS", "preset", "Match", "nearest", "SCALES", "NEAR"]

CHANNELS = ("R", "G", "B")
NARASIMHAN = "Narasimhan et al., Acquiring Scattering Properties of Participating Media by Dilution, SIGGRAPH 2006, Table 1"
JENSEN = "Jensen et al., A Practical Model for Subsurface Light Transport, SIGGRAPH 2001 (reduced scattering only)"
WATER_ML = 23000.0  # Narasimhan et al.: the medium is diluted in 23 litres of water

# name | V, ml in 23,000 ml of water | sigma_t (1e-2 /mm) R G B | sigma_a (1e-2 /mm) R G B | g R G B
_DILUTED = """
Lowfat Milk | 16 | 0.9126 1.0748 1.2500 | 0.0002 0.0004 0.0008 | 0.932 0.902 0.859
Reduced Milk | 18 | 1.0750 1.2213 1.3941 | 0.0002 0.0004 0.0010 | 0.819 0.797 0.746
Regular Milk | 15 | 1.1874 1.3296 1.4602 | 0.0001 0.0003 0.0013 | 0.750 0.714 0.681
Espresso | 8 | 0.4376 0.5115 0.6048 | 0.1669 0.2287 0.3078 | 0.907 0.896 0.880
Mint Mocha Coffee | 6 | 0.1900 0.2600 0.3500 | 0.0984 0.1519 0.2040 | 0.910 0.907 0.914
Lowfat Soy Milk | 16 | 0.1419 0.1625 0.2740 | 0.0001 0.0005 0.0025 | 0.850 0.853 0.842
Regular Soy Milk | 12 | 0.2434 0.2719 0.4597 | 0.0001 0.0005 0.0034 | 0.873 0.858 0.832
Lowfat Chocolate Milk | 10 | 0.4282 0.5014 0.5791 | 0.0005 0.0016 0.0068 | 0.934 0.927 0.916
Regular Chocolate Milk | 16 | 0.7359 0.9172 1.0688 | 0.0007 0.0030 0.0100 | 0.862 0.838 0.806
Coke | 1600 | 0.7143 1.1688 1.7169 | 0.6966 1.1480 1.7169 | 0.965 0.972 0
Pepsi | 1600 | 0.6433 0.9990 1.4420 | 0.6375 0.9849 1.4420 | 0.926 0.979 0
Sprite | 15000 | 0.1299 0.1283 0.1395 | 0.1230 0.1194 0.1306 | 0.943 0.953 0.952
Gatorade | 1500 | 0.4009 0.4185 0.4324 | 0.1617 0.1258 0.0579 | 0.933 0.933 0.935
Chardonnay | 3300 | 0.1577 0.1748 0.3512 | 0.1547 0.1701 0.3443 | 0.914 0.958 0.975
White Zinfandel | 3300 | 0.1763 0.2370 0.2913 | 0.1732 0.2322 0.2847 | 0.919 0.943 0.972
Merlot | 1500 | 0.7639 1.6429 1.9196 | 0.7586 1.6429 1.9196 | 0.974 0 0
Budweiser Beer | 2900 | 0.1486 0.3210 0.7360 | 0.1449 0.3141 0.7286 | 0.917 0.956 0.982
Coors Light Beer | 1000 | 0.0295 0.0663 0.1521 | 0.0268 0.0608 0.1521 | 0.918 0.966 0
Clorox | 1200 | 0.1600 0.2500 0.3300 | 0.0175 0.0777 0.1372 | 0.912 0.905 0.892
Apple Juice | 1800 | 0.1215 0.2101 0.4407 | 0.1014 0.1858 0.4084 | 0.947 0.949 0.945
Cranberry Juice | 1500 | 0.2700 0.6300 0.8300 | 0.2572 0.6145 0.8104 | 0.947 0.951 0.974
Grape Juice | 1200 | 0.5500 1.2500 1.5300 | 0.5428 1.2500 1.5300 | 0.961 0 0
Ruby Grapefruit Juice | 240 | 0.2513 0.3517 0.4305 | 0.0896 0.1911 0.2636 | 0.929 0.929 0.931
White Grapefruit Juice | 160 | 0.3609 0.3800 0.5632 | 0.0096 0.0131 0.0395 | 0.548 0.545 0.565
Shampoo | 300 | 0.0288 0.0710 0.0952 | 0.0184 0.0596 0.0805 | 0.910 0.905 0.920
Strawberry Shampoo | 300 | 0.0217 0.0788 0.1022 | 0.0189 0.0756 0.0989 | 0.927 0.935 0.994
Head & Shoulders Shampoo | 240 | 0.3674 0.4527 0.5211 | 0.0883 0.1637 0.2125 | 0.911 0.896 0.884
Lemon Tea Powder | 24.64 | 0.3400 0.5800 0.8800 | 0.2602 0.4902 0.7727 | 0.946 0.946 0.949
Orange Juice Powder | 23000 | 0.3377 0.5573 1.0122 | 0.1449 0.3441 0.7863 | 0.919 0.918 0.922
Pink Lemonade Powder | 23000 | 0.2400 0.3700 0.4500 | 0.1165 0.2366 0.3195 | 0.902 0.902 0.904
Cappuccino Powder | 1.232 | 0.2574 0.3536 0.4840 | 0.1920 0.2654 0.3272 | 0.849 0.843 0.926
Salt Powder | 414 | 0.7600 0.8685 0.9363 | 0.5115 0.5863 0.6147 | 0.802 0.793 0.821
Sugar Powder | 1183 | 0.0795 0.1759 0.2780 | 0.0650 0.1597 0.2578 | 0.921 0.919 0.931
Suisse Mocha Powder | 2.464 | 0.5098 0.6476 0.7944 | 0.1875 0.2893 0.3796 | 0.907 0.894 0.888
Pacific Ocean Surface Water | 23000 | 3.3645 3.3158 3.2428 | 3.1845 3.1324 3.0147 | 0.902 0.825 0.914
"""

# name | sigma_s (1 - g), 1/mm, R G B | sigma_a, 1/mm, R G B
_REDUCED = """
Apple | 2.29 2.39 1.97 | 0.0030 0.0034 0.046
Chicken1 | 0.15 0.21 0.38 | 0.015 0.077 0.19
Chicken2 | 0.19 0.25 0.32 | 0.018 0.088 0.20
Cream | 7.38 5.47 3.15 | 0.0002 0.0028 0.0163
Ketchup | 0.18 0.07 0.03 | 0.061 0.97 1.45
Marble | 2.19 2.62 3.00 | 0.0021 0.0041 0.0071
Potato | 0.68 0.70 0.55 | 0.0024 0.0090 0.12
Skimmilk | 0.70 1.22 1.90 | 0.0014 0.0025 0.0142
Skin1 | 0.74 0.88 1.01 | 0.032 0.17 0.48
Skin2 | 1.09 1.59 1.79 | 0.013 0.070 0.145
Spectralon | 11.6 20.4 14.9 | 0.00 0.00 0.00
Wholemilk | 2.55 3.21 3.77 | 0.0011 0.0024 0.014
"""


@dataclass(frozen=True)
class Preset:
    """The published coefficients of one medium, undiluted (concentration 1), in 1/mm, channels R, G, B.

    ``sigma_s`` and ``g`` are ``None`` where only the reduced scattering
    coefficient ``reduced_sigma_s = sigma_s (1 - g)`` is published (Jensen et
    al. 2001). ``measured_at`` is the concentration (volume fraction) of the
    measured sample, ``None`` where it was measured as it is.
    """

    name: str
    source: str
    sigma_a: tuple[float, float, float]
    reduced_sigma_s: tuple[float, float, float]
    sigma_s: tuple[float, float, float] | None = None
    g: tuple[float, float, float] | None = None
    measured_at: float | None = None

    @property
    def sigma_t(self):
        """Extinction, 1/mm, undiluted (``None`` without ``sigma_s``)."""
        return None if self.sigma_s is None else tuple(s + a for s, a in zip(self.sigma_s, self.sigma_a))

    @property
    def albedo(self):
        """Single-scattering albedo per channel (``None`` without ``sigma_s``)."""
        return None if self.sigma_s is None else tuple(s / t if t > 0 else 0.0 for s, t in zip(self.sigma_s, self.sigma_t))

    @property
    def reduced_albedo(self):
        """``sigma_s' / (sigma_s' + sigma_a)`` per channel, with ``sigma_s' = sigma_s (1 - g)``: known for every preset."""
        return tuple(s / (s + a) if s + a > 0 else 0.0 for s, a in zip(self.reduced_sigma_s, self.sigma_a))

    def medium(self, channel, concentration=1.0, g=None, unit_mm=1.0):
        """The ``Medium`` of one channel (0, 1, 2 or ``"R"``, ``"G"``, ``"B"``) at ``concentration``.

        ``sigma_s`` and ``sigma_a`` scale linearly with the concentration
        (1 = undiluted). The coefficients are per ``unit_mm`` millimetres:
        1/mm by default, 1/px with the capture's pixel size in mm. ``g``
        overrides the published value (``sigma_s`` kept) and is required
        where only ``sigma_s (1 - g)`` is published (``sigma_s`` follows).

        Raises
        ------
        ValueError
            A concentration <= 0, no ``g`` for a reduced-only preset, or a
            channel that neither scatters nor absorbs.
        """
        c = CHANNELS.index(channel) if isinstance(channel, str) else int(channel)
        if not concentration > 0:
            raise ValueError(f"{self.name}: the concentration must be > 0, got {concentration!r}")
        if self.sigma_s is not None:
            sigma_s, g_c = self.sigma_s[c], self.g[c] if g is None else float(g)
        elif g is None:
            raise ValueError(f"{self.name}: its source publishes only sigma_s (1 - g), so g is not known; give g")
        else:
            g_c = float(g)
            sigma_s = self.reduced_sigma_s[c] / (1.0 - g_c)
        sigma_t = (sigma_s + self.sigma_a[c]) * concentration * unit_mm
        if sigma_t <= 0:
            raise ValueError(f"{self.name}: channel {CHANNELS[c]} neither scatters nor absorbs")
        return Medium.from_sigma_s(sigma_t, min(sigma_s * concentration * unit_mm, sigma_t), g_c)

    def media(self, concentration=1.0, g=None, unit_mm=1.0):
        """``medium`` of the three channels, R, G, B."""
        return tuple(self.medium(c, concentration, g, unit_mm) for c in range(3))


def _floats(text):
    return tuple(float(v) for v in text.split())


def _table():
    presets = []
    for line in _DILUTED.strip().splitlines():
        name, volume, sigma_t, sigma_a, g = (s.strip() for s in line.split("|"))
        scale = 1e-2 * WATER_ML / float(volume)  # the diluted 1e-2 /mm to the undiluted 1/mm
        t, a, g = _floats(sigma_t), _floats(sigma_a), _floats(g)
        s = tuple(scale * (ti - ai) for ti, ai in zip(t, a))
        presets.append(Preset(name, NARASIMHAN, tuple(scale * ai for ai in a), tuple(si * (1 - gi) for si, gi in zip(s, g)),
                              s, g, None if float(volume) >= WATER_ML else float(volume) / WATER_ML))
    for line in _REDUCED.strip().splitlines():
        name, reduced, sigma_a = (s.strip() for s in line.split("|"))
        presets.append(Preset(name, JENSEN, _floats(sigma_a), _floats(reduced)))
    return {p.name: p for p in presets}


PRESETS = _table()


def _key(name):
    return "".join(ch for ch in name.lower() if ch.isalnum())


def preset(name):
    """The preset called ``name`` (case, spaces and punctuation ignored: ``"lowfat-milk"``).

    Raises
    ------
    KeyError
        With the message naming the closest names.
    """
    found = {_key(p): p for p in PRESETS}.get(_key(name))
    if found is None:
        import difflib

        close = difflib.get_close_matches(name, PRESETS, n=3, cutoff=0.4)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else "; `scatterscope media list` lists them"
        raise KeyError(f"no preset named {name!r}{hint}")
    return PRESETS[found]


# the distance of a measurement to a preset: RMS of these differences, each over its scale (docs/media.md)
SCALES = {"albedo": 0.02, "g": 0.05, "ratio": 0.1}  # albedo, g, ln of sigma_t of R and B over G
NEAR = 2.0  # a preset within this distance is near


@dataclass(frozen=True)
class Match:
    """A preset near a measurement: the distance (``SCALES``) and the concentration that best matches ``sigma_t``."""

    name: str
    source: str
    distance: float
    concentration: float


def _compare(p, sigma_t, albedo, g, channels):
    """Squared scaled differences and the log concentration of preset ``p`` against a measurement."""
    known = p.sigma_s is not None
    t_p = p.sigma_t if known else tuple(s + a for s, a in zip(p.reduced_sigma_s, p.sigma_a))
    t_m = sigma_t if known else [t * (a * (1 - gg) + 1 - a) for t, a, gg in zip(sigma_t, albedo, g)]
    terms, logs = [], []
    for m, c in enumerate(channels):
        if t_p[c] <= 0:
            return None
        logs.append(math.log(t_m[m] / t_p[c]))
        if known:
            terms += [((albedo[m] - p.albedo[c]) / SCALES["albedo"]) ** 2, ((g[m] - p.g[c]) / SCALES["g"]) ** 2]
        else:
            reduced = albedo[m] * (1 - g[m]) / (albedo[m] * (1 - g[m]) + 1 - albedo[m])
            terms.append(((reduced - p.reduced_albedo[c]) / SCALES["albedo"]) ** 2)
    if len(channels) == 3:
        terms += [((logs[m] - logs[1]) / SCALES["ratio"]) ** 2 for m in (0, 2)]
    return terms, sum(logs) / len(logs)


def nearest(sigma_t, albedo, g, *, unit_mm=1.0, count=3):
    """The ``count`` presets nearest a measured medium, nearest first.

    ``sigma_t``, ``albedo`` and ``g`` hold one value per channel: three
    (R, G, B) or one (grey, compared with each preset's G channel);
    ``sigma_t`` per ``unit_mm`` millimetres (1/mm by default). The distance is the RMS of the
    differences in albedo and ``g`` per channel and in the log ratios of
    ``sigma_t`` between channels, each over its scale in ``SCALES`` (for a
    preset of reduced scattering only, the reduced albedo
    ``sigma_s' / (sigma_s' + sigma_a)`` takes the place of albedo and ``g``).
    The concentration is the geometric mean of the measured ``sigma_t`` over
    the preset's, channel by channel. A distance above ``NEAR`` is not near.
    """
    if len(sigma_t) not in (1, 3) or not len(sigma_t) == len(albedo) == len(g):
        raise ValueError("nearest: one value per channel, one or three channels")
    channels = (1,) if len(sigma_t) == 1 else (0, 1, 2)
    sigma_t = [t / unit_mm for t in sigma_t]
    matches = []
    for p in PRESETS.values():
        compared = _compare(p, sigma_t, albedo, g, channels)
        if compared is not None:
            terms, log_c = compared
            matches.append(Match(p.name, p.source, math.sqrt(sum(terms) / len(terms)), math.exp(log_c)))
    return sorted(matches, key=lambda m: m.distance)[:count]
