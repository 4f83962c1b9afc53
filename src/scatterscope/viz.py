"""Pictures of the results: previews and figures. Never imported by the physics."""

from __future__ import annotations

import numpy as np

__all__ = ["preview"]


def preview(image, percentile=99.5, gamma=2.2):
    """An 8-bit display version of a linear image (grey or RGB).

    Scaled so the ``percentile`` of its finite values is white, then
    gamma-encoded (``1 / gamma``) so the dim multiple scattering stays visible;
    NaN (masked) pixels are black. For looking at, never for measuring.
    """
    image = np.asarray(image, np.float64)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    finite = image[np.isfinite(image)]
    top = np.percentile(finite, percentile) if finite.size else 0.0
    scaled = np.clip(np.nan_to_num(image, nan=0.0) / top, 0.0, 1.0) if top > 0 else np.zeros_like(image)
    return np.rint(255.0 * scaled ** (1.0 / gamma)).astype(np.uint8)
