"""Pictures of the results: previews and figures. Never imported by the physics."""

from __future__ import annotations

import numpy as np

__all__ = ["preview", "plot_width_study", "plot_separation", "plot_attenuation", "plot_bounce_profiles",
           "plot_lightfields", "plot_landscape", "bounce_profiles", "plot_dilution", "plot_init"]


def preview(image, percentile=99.5, gamma=2.2, min_side=240):
    """An 8-bit display version of a linear image (grey or RGB).

    Scaled so the ``percentile`` of its finite values is white, then
    gamma-encoded (``1 / gamma``) so the dim multiple scattering stays visible;
    NaN (masked) pixels are black. Small images are enlarged by whole pixels
    (nearest neighbour) until the short side reaches ``min_side``. For
    looking at, never for measuring.
    """
    image = np.asarray(image, np.float64)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    finite = image[np.isfinite(image)]
    top = np.percentile(finite, percentile) if finite.size else 0.0
    scaled = np.clip(np.nan_to_num(image, nan=0.0) / top, 0.0, 1.0) if top > 0 else np.zeros_like(image)
    out = np.rint(255.0 * scaled ** (1.0 / gamma)).astype(np.uint8)
    factor = max(1, -(-min_side // min(out.shape[:2])))
    return out.repeat(factor, axis=0).repeat(factor, axis=1)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_width_study(study, stem, blur=None):
    """The stripe-width study (paper Fig. 10): errors of ``I1`` and ``IM`` against the stripe width.

    Writes ``stem.png`` and ``stem.svg``; returns the plotted data
    ``{label: (widths, values)}`` so tests can check what was drawn.
    """
    plt = _pyplot()
    data = {"I1 (single)": (study.widths, study.single_error), "IM (multiple)": (study.widths, study.multiple_error),
            "mean": (study.widths, study.error)}
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=120)
    for (label, (x, y)), style, colour in zip(data.items(), ("o-", "s-", "--"), ("#0072B2", "#D55E00", "0.3")):
        ax.plot(x, y, style, label=label, color=colour)  # Okabe-Ito blue and vermillion: colour-blind safe
    ax.axvline(study.recommended, color="0.6", lw=1)
    ax.annotate(f"recommended {study.recommended:g} px", (study.recommended, ax.get_ylim()[1]),
                xytext=(4, -14), textcoords="offset points", fontsize=9)
    ax.set_xlabel("lit stripe width (px)")
    ax.set_ylabel("relative L2 error against truth")
    title = "Separation error vs stripe width"
    ax.set_title(title + (f" (projector blur {blur:g} px)" if blur is not None else ""), fontsize=10)
    ax.set_yscale("log")
    ax.legend(fontsize=9)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, stem)
    return data


# Perceptually uniform, colour-blind-safe maps for images; Okabe-Ito colours for lines.
IMAGE_MAP = "cividis"
LINES = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000")


def _save(fig, stem):
    for ext in ("png", "svg"):
        fig.savefig(f"{stem}.{ext}")
    _pyplot().close(fig)


def _margins(fig, left, right, bottom, top, wspace=0.2, hspace=0.2):
    """Fixed margins, inches: ``tight_layout`` measured every label anew (0.8 s of the 2.8 s of milk-a's report)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, bottom=bottom / h, top=1.0 - top / h, wspace=wspace,
                        hspace=hspace)


def _image_panel(ax, fig, image, title, label):
    im = ax.imshow(image, cmap=IMAGE_MAP, origin="upper", interpolation="nearest")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    fig.colorbar(im, ax=ax, shrink=0.8, label=label)


def plot_separation(captured, single, multiple, stem, unit="DN"):
    """Paper Fig. 16: one captured image, and the single and multiple scattering separated from the shifts."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.6), dpi=110)
    data = {"captured": captured, "single": single, "multiple": multiple}
    for ax, image, title in zip(axes, data.values(), ("a captured image (first shift)",
                                                              "single scattering I1", "multiple scattering IM")):
        _image_panel(ax, fig, image, title, f"linear value ({unit})")
    _margins(fig, 0.7, 0.7, 0.25, 0.25, wspace=0.35)
    _save(fig, stem)
    return data


def plot_attenuation(distance, profile, sigma_t, c, interval, stem, length_unit="px"):
    """Paper Fig. 17: the profile s(d) of I1 along the rays and the fitted c exp(-sigma_t d), with its 95 % band.

    ``distance`` and ``sigma_t`` are in ``length_unit`` and its inverse.
    """
    plt = _pyplot()
    d = np.asarray(distance, float)
    fit = c * np.exp(-sigma_t * d)
    lo, hi = c * np.exp(-interval[1] * d), c * np.exp(-interval[0] * d)
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=120)
    ax.semilogy(d, profile, "o", ms=4, color=LINES[0], label="s(d): mean I1 at distance d")
    ax.semilogy(d, fit, "-", color=LINES[1], label=f"c exp(-sigma_t d), sigma_t = {sigma_t:.4g} /{length_unit}")
    ax.fill_between(d, lo, hi, color=LINES[1], alpha=0.25, label="95 % interval of sigma_t")
    ax.set_xlabel(f"distance from the entry d ({length_unit})")
    ax.set_ylabel("single scattering I1 (linear)")
    ax.set_title("Attenuation along the rays (Eq. 9)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    _margins(fig, 0.95, 0.2, 0.6, 0.35)
    _save(fig, stem)
    return {"distance": d, "profile": np.asarray(profile, float), "fit": fit, "band": (lo, hi)}


def bounce_profiles(images, geometry):
    """Mean of each bounce image over the beam's pixels, in 1-px bins of distance from the entry."""
    u, d = geometry.entry_coordinates()
    beam = geometry.beam_mask() & (u > 1) & (u < geometry.entry_length - 1)
    bins = np.floor(d[beam]).astype(int)
    count = np.bincount(bins)
    used = count > 0
    profiles = np.array([np.bincount(bins, im[beam])[used] / count[used] for im in images])
    return np.nonzero(used)[0] + 0.5, profiles


def plot_bounce_profiles(distance, profiles, stem, length_unit="px", bounces=8):
    """Paper Fig. 18: the first ``bounces`` profiles along the rays, each normalised to its peak; the peaks move inward as k grows."""
    plt = _pyplot()
    profiles = np.asarray(profiles)[:bounces]
    fig, ax = plt.subplots(figsize=(6.5, 4.0), dpi=120)
    peaks = []
    for k, prof in enumerate(profiles, start=1):
        norm = prof / max(float(prof.max()), 1e-300)  # a bounce with no light (sigma_s at 0) stays at 0
        peaks.append(float(distance[int(np.argmax(prof))]))
        ax.plot(distance, norm, "-" if k <= len(LINES) else "--", color=LINES[(k - 1) % len(LINES)], lw=1.5,
                label=f"bounce {k}")
    ax.set_xlabel(f"distance from the entry ({length_unit})")
    ax.set_ylabel("I_k along the rays / its peak")
    ax.set_title("Per-bounce profiles for the fitted medium", fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    _margins(fig, 0.75, 0.2, 0.6, 0.35)
    _save(fig, stem)
    return {"distance": np.asarray(distance), "profiles": np.asarray(profiles), "peaks": peaks}


def plot_lightfields(images, fields, theta, stem, grid=(4, 3), bounces=4):
    """Paper Figs. 19-20: each bounce as a pseudo-colour image, with its angular distribution drawn as
    polar glyphs at a grid of points (low orders directional, high orders isotropic).

    ``images`` (K, ny, nx) and ``fields`` (K, n_theta, ny, nx) are region-local; ``theta`` in rad.
    """
    plt = _pyplot()
    k_max = min(bounces, len(images))
    ny, nx = images.shape[1:]
    xs = ((np.arange(grid[0]) + 0.5) * nx / grid[0]).astype(int)
    ys = ((np.arange(grid[1]) + 0.5) * ny / grid[1]).astype(int)
    cols = min(k_max, 2)
    rows = -(-k_max // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 3.2 * rows * max(ny / nx, 0.5) + 1.0), dpi=110,
                             squeeze=False)
    glyphs = {}
    radius = 0.45 * min(nx / grid[0], ny / grid[1])
    ang = np.append(theta, theta[0])
    for ax in axes.flat[k_max:]:
        ax.set_visible(False)
    for k in range(k_max):
        ax = axes.flat[k]
        _image_panel(ax, fig, images[k], f"bounce {k + 1}", "I_k (linear)")
        outline = []  # the panel's glyphs as one line broken by NaN: one artist to draw, not one a glyph
        for x in xs:
            for y in ys:
                lobe = fields[k, :, y, x]
                r = radius * lobe / max(float(lobe.max()), 1e-300)
                r = np.append(r, r[0])
                outline.append(np.column_stack([x + r * np.cos(ang), y + r * np.sin(ang)]))
                outline.append(np.full((1, 2), np.nan))
                glyphs[(k + 1, int(x), int(y))] = lobe
        line = np.concatenate(outline)
        ax.plot(line[:, 0], line[:, 1], color="white", lw=0.8)
    _margins(fig, 0.3, 0.6, 0.6, 0.35, wspace=0.08, hspace=0.4)
    _save(fig, stem)
    return glyphs


def plot_landscape(g, sigma_s, misfit, best, stem, unit="1/px"):
    """The misfit of the corrected Eq. (10) over g and sigma_s, with the minimum found."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.2), dpi=120)
    mesh = ax.pcolormesh(sigma_s, g, np.log10(misfit), cmap=IMAGE_MAP, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="log10 misfit / its minimum")
    ax.contour(sigma_s, g, np.log10(misfit), levels=6, colors="white", linewidths=0.6)
    ax.plot(best[1], best[0], "+", color=LINES[1], ms=14, mew=2, label="estimate")
    ax.set_xlabel(f"sigma_s ({unit})")
    ax.set_ylabel("g")
    ax.set_title("Fit landscape (sigma_t held at its estimate)", fontsize=10)
    ax.legend(fontsize=8)
    _margins(fig, 0.8, 0.3, 0.6, 0.35)
    _save(fig, stem)
    return {"g": np.asarray(g), "sigma_s": np.asarray(sigma_s), "misfit": np.asarray(misfit)}


def plot_dilution(series, names, stem):
    """Each coefficient of a dilution series against the concentration: the analyses' points with their 95 %
    intervals and the fitted lines (``dilution.fit_series``); flagged points (single scattering not dominant) open."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8), dpi=110)
    colours = {"R": "#D55E00", "G": "#009E73", "B": "#0072B2"}
    drawn = {}
    for s, name in zip(series, names):
        colour = colours.get(name, LINES[0])
        c = np.linspace(0.0, s.concentrations.max() * 1.05, 50)
        open_ = s.single_share < 0.5
        for ax, key, line in zip(axes, ("sigma_s", "sigma_a", "g"), (s.scattering, s.absorption, None)):
            y, err = getattr(s, key), 1.959963984540054 * s.errors[key]
            for mask, face in ((~open_, colour), (open_, "none")):
                ax.errorbar(s.concentrations[mask], y[mask], yerr=err[mask], fmt="o", color=colour, mfc=face, ms=5, capsize=3)
            fit = line.at(c) if line is not None else np.full_like(c, s.g_mean)
            ax.plot(c, fit, "-", color=colour, lw=1.2, label=name)
            drawn[(name, key)] = (s.concentrations, y, c, fit)
    for ax, label in zip(axes, ("sigma_s (1/mm) = c sigma_s0", "sigma_a (1/mm) = sigma_a,w + c sigma_a0", "g (constant?)")):
        ax.set_xlabel("concentration c")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, stem)
    return drawn


def plot_init(full, lit, region, entry, direction_deg, stem):
    """``init``'s preview: the full image with the region, the entry segment, the beam's direction and the first
    pattern image's lit stripes (``lit``, a mask); writes ``stem.png``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 5.0), dpi=110)
    ax.imshow(np.nan_to_num(full) ** 0.5, cmap="gray", origin="upper", extent=(0, full.shape[1], full.shape[0], 0))
    ax.contour(np.arange(full.shape[1]) + 0.5, np.arange(full.shape[0]) + 0.5, lit.astype(float), levels=[0.5],
               colors=LINES[4], linewidths=0.8)
    x0, y0, x1, y1 = region
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "--", color=LINES[2], lw=1.2, label="medium.region")
    (ax_, ay), (bx, by) = entry
    ax.plot([ax_, bx], [ay, by], "-", color=LINES[1], lw=2.5, label="light.entry")
    mx, my, length = (ax_ + bx) / 2, (ay + by) / 2, 0.25 * max(full.shape)
    d = np.radians(direction_deg)
    ax.annotate("", (mx + length * np.cos(d), my + length * np.sin(d)), (mx, my),
                arrowprops={"arrowstyle": "->", "color": LINES[0], "lw": 2})
    ax.set_title(f"init: direction {direction_deg:.2f} deg; the first image's lit stripes outlined", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(f"{stem}.png")
    plt.close(fig)
