"""Pictures of the results: previews and figures. Never imported by the physics."""

from __future__ import annotations

import numpy as np

__all__ = ["preview", "plot_width_study"]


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
    for ext in ("png", "svg"):
        fig.savefig(f"{stem}.{ext}")
    plt.close(fig)
    return data
