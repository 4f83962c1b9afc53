"""The media presets: every entry against a second source, plausibility, dilution and naming what was measured."""

import math

import numpy as np
import pytest

from scatterscope.media import NEAR, PRESETS, nearest, preset

# pbrt-v4, src/pbrt/media.cpp, GetMediumScatteringProperties: the undiluted Narasimhan et al. media as
# reduced scattering sigma_s (1 - g) and sigma_a, 1/mm, R G B. The second source of every Narasimhan entry.
PBRT_V4 = """
    Lowfat Milk | 0.89187 1.5136 2.532 | 0.002875 0.00575 0.0115
    Reduced Milk | 2.4858 3.1669 4.5214 | 0.0025556 0.0051111 0.012778
    Regular Milk | 4.5513 5.8294 7.136 | 0.0015333 0.0046 0.019933
    Espresso | 0.72378 0.84557 1.0247 | 4.7984 6.5751 8.8493
    Mint Mocha Coffee | 0.31602 0.38538 0.48131 | 3.772 5.8228 7.82
    Lowfat Soy Milk | 0.30576 0.34233 0.61664 | 0.0014375 0.0071875 0.035937
    Regular Soy Milk | 0.59223 0.73866 1.4693 | 0.0019167 0.0095833 0.065167
    Lowfat Chocolate Milk | 0.64925 0.83916 1.1057 | 0.0115 0.0368 0.1564
    Regular Chocolate Milk | 1.4585 2.1289 2.9527 | 0.010063 0.043125 0.14375
    Coke | 8.9053e-05 8.372e-05 0 | 0.10014 0.16503 0.2468
    Pepsi | 6.1697e-05 4.2564e-05 0 | 0.091641 0.14158 0.20729
    Sprite | 6.0306e-06 6.4139e-06 6.5504e-06 | 0.001886 0.0018308 0.0020025
    Gatorade | 0.0024574 0.003007 0.0037325 | 0.024794 0.019289 0.008878
    Chardonnay | 1.7982e-05 1.3758e-05 1.2023e-05 | 0.010782 0.011855 0.023997
    White Zinfandel | 1.7501e-05 1.9069e-05 1.288e-05 | 0.012072 0.016184 0.019843
    Merlot | 2.1129e-05 0 0 | 0.11632 0.25191 0.29434
    Budweiser Beer | 2.4356e-05 2.4079e-05 1.0564e-05 | 0.011492 0.024911 0.057786
    Coors Light Beer | 5.0922e-05 4.301e-05 0 | 0.006164 0.013984 0.034983
    Clorox | 0.0024035 0.0031373 0.003991 | 0.0033542 0.014892 0.026297
    Apple Juice | 0.00013612 0.00015836 0.000227 | 0.012957 0.023741 0.052184
    Cranberry Juice | 0.00010402 0.00011646 7.8139e-05 | 0.039437 0.094223 0.12426
    Grape Juice | 5.382e-05 0 0 | 0.10404 0.23958 0.29325
    Ruby Grapefruit Juice | 0.011002 0.010927 0.011036 | 0.085867 0.18314 0.25262
    White Grapefruit Juice | 0.22826 0.23998 0.32748 | 0.0138 0.018831 0.056781
    Shampoo | 0.0007176 0.0008303 0.0009016 | 0.014107 0.045693 0.061717
    Strawberry Shampoo | 0.00015671 0.00015947 1.518e-05 | 0.01449 0.05796 0.075823
    Head & Shoulders Shampoo | 0.023805 0.028804 0.034306 | 0.084621 0.15688 0.20365
    Lemon Tea Powder | 0.040224 0.045264 0.051081 | 2.4288 4.5757 7.2127
    Orange Juice Powder | 0.00015617 0.00017482 0.0001762 | 0.001449 0.003441 0.007863
    Pink Lemonade Powder | 0.00012103 0.00013073 0.00012528 | 0.001165 0.002366 0.003195
    Cappuccino Powder | 1.8436 2.5851 2.1662 | 35.844 49.547 61.084
    Salt Powder | 0.027333 0.032451 0.031979 | 0.28415 0.3257 0.34148
    Sugar Powder | 0.00022272 0.00025513 0.000271 | 0.012638 0.031051 0.050124
    Suisse Mocha Powder | 2.7979 3.5452 4.3365 | 17.502 27.004 35.433
    Pacific Ocean Surface Water | 0.0001764 0.00032095 0.00019617 | 0.031845 0.031324 0.030147
"""


def _pbrt():
    out = {}
    for line in PBRT_V4.strip().splitlines():
        name, reduced, absorbed = (s.strip() for s in line.split("|"))
        out[name] = (np.array(reduced.split(), float), np.array(absorbed.split(), float))
    return out


def test_every_narasimhan_entry_agrees_with_pbrt_v4():
    # our table is pbrt-v2's transcription of the paper with Mitsuba's g; pbrt-v4 derived its numbers from the
    # paper independently (5 digits): sigma_a to 5e-4 (its rounding of ours), sigma_s (1 - g) to 5e-3 (g has 3 digits)
    pbrt = _pbrt()
    narasimhan = [p for p in PRESETS.values() if p.g is not None]
    assert len(narasimhan) == len(pbrt) == 35
    for p in narasimhan:
        reduced, absorbed = pbrt[p.name]
        np.testing.assert_allclose(p.sigma_a, absorbed, rtol=5e-4, err_msg=p.name)
        np.testing.assert_allclose(p.reduced_sigma_s, reduced, rtol=5e-3, atol=1e-9, err_msg=p.name)


def test_three_entries_digit_for_digit_against_the_papers_table():
    # Table 1 of Narasimhan et al. 2006 as pbrt-v2 transcribed it (diluted sigma_t, sigma_a in 1e-2 /mm) and g
    # as Mitsuba 0.6 carries it; V ml in 23 l of water. Undiluted = diluted * 1e-2 * 23000 / V.
    for name, volume, sigma_t, sigma_a, g in [
        ("Lowfat Milk", 16, (0.9126, 1.0748, 1.2500), (0.0002, 0.0004, 0.0008), (0.932, 0.902, 0.859)),
        ("Espresso", 8, (0.4376, 0.5115, 0.6048), (0.1669, 0.2287, 0.3078), (0.907, 0.896, 0.880)),
        ("Ruby Grapefruit Juice", 240, (0.2513, 0.3517, 0.4305), (0.0896, 0.1911, 0.2636), (0.929, 0.929, 0.931)),
    ]:
        p = preset(name)
        scale = 230.0 / volume
        assert p.g == g and p.measured_at == volume / 23000
        assert p.sigma_t == pytest.approx([t * scale for t in sigma_t], rel=1e-12)
        assert p.sigma_a == pytest.approx([a * scale for a in sigma_a], rel=1e-12)
    # Jensen et al. 2001, Fig. 5 (reduced scattering, absorption), as pbrt-v4 and Mitsuba carry it
    apple = preset("Apple")
    assert apple.reduced_sigma_s == (2.29, 2.39, 1.97) and apple.sigma_a == (0.0030, 0.0034, 0.046)
    assert apple.g is None and apple.sigma_s is None


def test_every_preset_is_plausible_and_sourced():
    assert len(PRESETS) == 47
    for p in PRESETS.values():
        assert p.source.startswith(("Narasimhan", "Jensen")) and "20" in p.source
        assert all(a >= 0 for a in p.sigma_a) and all(s >= 0 for s in p.reduced_sigma_s), p.name
        assert all(0 <= a <= 1 for a in p.reduced_albedo), p.name
        if p.g is not None:
            assert all(abs(g) < 1 for g in p.g) and all(0 <= a <= 1 for a in p.albedo), p.name
            assert all(t > 0 for t in p.sigma_t), p.name
        assert p.measured_at is None or 0 < p.measured_at < 1


def test_a_preset_dilutes_linearly_and_a_reduced_one_needs_g():
    milk = preset("regular-milk")  # names: case, spaces and punctuation ignored
    full, diluted = milk.media(), milk.media(0.02, unit_mm=0.5)  # 0.5 mm per pixel: 1/px
    for f, d in zip(full, diluted):
        assert d.sigma_t == pytest.approx(f.sigma_t * 0.02 * 0.5, rel=1e-12)
        assert d.albedo == pytest.approx(f.albedo, rel=1e-12) and d.g == f.g
    with pytest.raises(ValueError, match="g is not known"):
        preset("Skin1").medium("R")
    skin = preset("Skin1").medium("R", g=0.8)  # sigma_s = sigma_s' / (1 - g)
    assert skin.sigma_s == pytest.approx(0.74 / 0.2) and skin.sigma_a == pytest.approx(0.032)
    with pytest.raises(KeyError, match="Lowfat Milk"):
        preset("lowfat milkk")


def test_a_measured_preset_is_named_with_its_concentration():
    for name, c in [("Espresso", 0.05), ("Lowfat Chocolate Milk", 0.03)]:
        media = preset(name).media(c)
        # a measurement within the project's accuracy (1 % in sigma_t, 0.01 in albedo, 0.02 in g)
        sigma_t = [m.sigma_t * 1.01 for m in media]
        best = nearest(sigma_t, [min(m.albedo, 0.99) for m in media], [m.g - 0.02 for m in media])
        assert best[0].name == name and best[0].distance < 1 and best[0].concentration == pytest.approx(c * 1.01)
    # nothing like a strongly absorbing, backward-scattering medium is in either table
    far = nearest([0.5, 0.5, 0.5], [0.3, 0.3, 0.3], [-0.5, -0.5, -0.5])
    assert far[0].distance > NEAR
    assert math.isclose(nearest([0.5], [0.8], [0.3], unit_mm=2.0)[0].concentration * 2,
                        nearest([0.5], [0.8], [0.3])[0].concentration, rel_tol=1e-12)


def test_simulate_refuses_a_preset_it_cannot_make_with_one_line(tmp_path, capsys):
    from scatterscope.cli import main

    out = tmp_path / "cap"
    for argv, names in ((["--preset", "Skin1"], "give --g"),  # Jensen et al.: reduced scattering only
                        (["--preset", "Coke"], "B channel scatters nothing"),
                        (["--preset", "milk"], "did you mean"),
                        (["--preset", "Espresso", "--concentration", "0"], "concentration must be > 0"),
                        (["--preset", "Espresso", "--albedo", "0.5"], "drop --slice, --sigma-t and --albedo"),
                        (["--preset", "Espresso", "--pixel-size", "0"], "--pixel-size"),
                        # g = 0.91 in the paper's plane: the in-plane share 3.3 of the phase function gains light
                        (["--preset", "Lowfat Chocolate Milk", "--concentration", "0.05", "--size", "16x12"], "--model slab")):
        assert main(["simulate", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and names in err[0] and "Traceback" not in err[0], err
        assert not out.exists()
