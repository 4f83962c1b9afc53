"""The interactive viewer, ``viewer.html``: the bounces recombined live in the browser (paper Sec. 5.3).

``sigma_s`` enters the images only through the weights ``sigma_s^k`` of
the bounces rendered at ``sigma_s = 1``, so once the bounces are rendered it
can be changed by a linear combination. The viewer does that in the page:
for the ``g`` chosen among the rendered candidates (the estimate's on the
analysis' final model, the others on its search model) and the ``sigma_s`` of
its slider it forms

- the modelled separation ``S(sigma_s) = sum_k sigma_s^k S_k`` and
  ``M(sigma_s) = sum_k sigma_s^k M_k``, ``S_k, M_k`` each bounce's share of
  the separation (``fit.separated_components``), so the stripes' leak is
  modelled as in the fit;
- the scale ``c`` that best fits both to the measured ``I1`` and ``IM``
  with the analysis's weights (as the fit does);
- the residual ``sqrt(sum w (c M - IM)^2 / sum w IM^2)`` against ``IM``, and
  the joint one over ``I1`` and ``IM``;
- the image of the chosen bounce ``c sigma_s^k (S_k + M_k)`` (bounce ``k``
  under full illumination, Eq. 11), or of a sum of bounces;
- on a click, the angular distribution ``c sigma_s^k L_k(theta)`` of each
  bounce at that pixel (plane model: its light fields).

``recombine`` and ``angular`` are the same computations in Python; the
browser test checks the page against them.

The data live in ``viewer.h5`` beside ``result.json``, one group per
channel, on the medium's region binned to at most ``MAX_SIDE`` px a side,
coefficients in 1/px. Arrays are float32 rounded to 16 significant bits
(the light fields, only looked at, to 8), so that, byte-shuffled and
deflated, they embed small (docs/analysis.md gives the sizes).
"""

from __future__ import annotations

import base64
import html
import json
import math
import zlib
from importlib import resources

import numpy as np

from .medium import bounce_weights

__all__ = ["MAX_SIDE", "viewer_arrays", "write_viewer_data", "read_viewer_data", "recombine", "angular",
           "build_viewer"]

MAX_SIDE = 128
ANGULAR_BOUNCES = 4
ANGLES = 32


def _rounded(a, low_bytes=1):
    """float32 with the ``low_bytes`` lowest bytes rounded off: 16 significant bits for 1, bfloat16's 8 for 2."""
    bits = np.ascontiguousarray(a, np.float32).view(np.uint32)
    half, mask = np.uint32(1 << (8 * low_bytes - 1)), np.uint32((0xFFFFFFFF << (8 * low_bytes)) & 0xFFFFFFFF)
    return np.where(np.isfinite(a), (bits + half) & mask, bits).astype(np.uint32).view(np.float32)


def _binned(a, factor, mean=np.mean):
    """Block means over the last two axes (``factor`` px a side; ragged edges dropped)."""
    if factor == 1:
        return np.asarray(a, np.float64)
    ny, nx = (s // factor for s in a.shape[-2:])
    a = np.asarray(a, np.float64)[..., :ny * factor, :nx * factor]
    return mean(a.reshape(*a.shape[:-2], ny, factor, nx, factor), axis=(-3, -1))


def viewer_arrays(channel, geometry):
    """The viewer's data of one ``ChannelResult``, on the region binned to ``MAX_SIDE``; coefficients 1/px (the page
    shows them in the capture's unit)."""
    x0, y0, x1, y1 = geometry.region
    factor = max(1, math.ceil(max(x1 - x0, y1 - y0) / MAX_SIDE))
    crop = (..., slice(y0, y1), slice(x0, x1))
    g, single_parts, multiple_parts = channel.candidates
    e = channel.estimate
    with np.errstate(invalid="ignore"):
        single = _binned(channel.single[crop], factor, np.nanmean)
        multiple = _binned(channel.multiple[crop], factor, np.nanmean)
    out = {"g": np.asarray(g, float), "single_parts": _binned(single_parts[crop], factor),
           "multiple_parts": _binned(multiple_parts[crop], factor), "single": single, "multiple": multiple,
           "w_single": _binned(channel.weights[0][crop], factor), "w_multiple": _binned(channel.weights[1][crop], factor),
           "attrs": {"sigma_t": e.sigma_t * channel.pixel_size, "sigma_s": channel.sigma_s_px, "g": e.g, "c": e.c, "bin": factor,
                     "region": list(geometry.region)}}
    fields = getattr(channel.bounces, "unit_lightfields", None)
    if fields is not None:
        k = min(ANGULAR_BOUNCES, fields.shape[0])
        n = fields.shape[1]
        step = max(1, n // ANGLES)
        angles = np.asarray(channel.bounces.angles)[: n - n % step].reshape(-1, step).mean(axis=1)
        fields = fields[:k, : n - n % step].reshape(k, -1, step, *fields.shape[2:]).mean(axis=2)
        out["lightfield"], out["theta"] = _binned(fields, factor), angles
    return out


def write_viewer_data(path, channels):
    """``viewer.h5``: one group ``channel_<c>`` of ``viewer_arrays`` per channel."""
    import h5py

    with h5py.File(path, "w") as f:
        for c, arrays in enumerate(channels):
            grp = f.create_group(f"channel_{c}")
            for name, value in arrays.items():
                if name == "attrs":
                    grp.attrs.update(value)
                else:  # the light fields are only looked at: bfloat16 precision
                    grp.create_dataset(name, data=_rounded(value, 2 if name == "lightfield" else 1),
                                       compression="gzip", shuffle=True)


def read_viewer_data(path):
    """The channels of ``viewer.h5`` as dicts of arrays (float64) and ``attrs``."""
    import h5py

    with h5py.File(path) as f:
        return [{**{k: grp[k][:].astype(np.float64) for k in grp}, "attrs": dict(grp.attrs)}
                for _, grp in sorted(f.items())]


def recombine(data, g_index, sigma_s, bounce="all"):
    """What the viewer shows for candidate ``g_index`` and ``sigma_s`` (1/px).

    ``bounce``: an order ``k`` (1-based), ``"2+"`` (the true multiple
    scattering), ``"all"``, or ``"IM"`` (the modelled ``IM`` as separated).
    Returns ``{"c", "residual_multiple", "residual", "image", "residual_map"}``.
    """
    s_parts, m_parts = data["single_parts"][g_index], data["multiple_parts"][g_index]
    w = bounce_weights(sigma_s, s_parts.shape[0])
    model_s, model_m = np.tensordot(w, s_parts, axes=1), np.tensordot(w, m_parts, axes=1)
    i1, im = np.nan_to_num(data["single"]), np.nan_to_num(data["multiple"])
    w1, wm = data["w_single"], data["w_multiple"]
    den = float(np.sum(w1 * model_s**2) + np.sum(wm * model_m**2))
    c = float(np.sum(w1 * model_s * i1) + np.sum(wm * model_m * im)) / den if den > 0 else 0.0
    miss_m = float(np.sum(wm * (c * model_m - im) ** 2))
    joint = float(np.sum(w1 * (c * model_s - i1) ** 2)) + miss_m
    if bounce == "IM":
        image = c * model_m
    else:
        first = {"all": 1, "2+": 2}.get(bounce)
        ks = np.arange(first, len(w) + 1) if first else np.array([int(bounce)])
        image = c * np.tensordot(w[ks - 1], (s_parts + m_parts)[ks - 1], axes=1)
    return {"c": c, "residual_multiple": math.sqrt(miss_m / float(np.sum(wm * im**2))),
            "residual": math.sqrt(joint / float(np.sum(w1 * i1**2) + np.sum(wm * im**2))),
            "image": image, "residual_map": c * model_m - im}


def angular(data, c, sigma_s, x, y):
    """``c sigma_s^k L_k(theta)`` at binned pixel ``(x, y)``, ``(K, n_theta)``; ``None`` without light fields."""
    if "lightfield" not in data:
        return None
    fields = data["lightfield"]
    return c * bounce_weights(sigma_s, fields.shape[0])[:, None] * fields[:, :, int(y), int(x)]


def _packed(a):
    """float32, byte-shuffled, deflated, base64: what the page inflates with ``DecompressionStream``."""
    raw = np.ascontiguousarray(a, np.float32)
    planes = raw.view(np.uint8).reshape(-1, 4).T.tobytes()
    return {"shape": list(raw.shape), "b64": base64.b64encode(zlib.compress(planes, 6)).decode()}


def _colour_map(name):
    from matplotlib import colormaps

    rgb = (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(np.uint8)
    return rgb.tobytes().hex()


def build_viewer(folder):
    """Write ``viewer.html`` of a result folder from its ``viewer.h5`` and ``result.json``; returns its size in bytes."""
    record = json.loads((folder / "result.json").read_text())
    channels = []
    for data in read_viewer_data(folder / "viewer.h5"):
        channels.append({"attrs": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in data["attrs"].items()},
                         "arrays": {k: _packed(v) for k, v in data.items() if k != "attrs"}})
    payload = {"unit": record["unit"], "pixel_size": record["grid"]["pixel_size"],
               "model": record["model"], "capture": record["capture"],
               "estimator": record["estimator"], "channels": channels,
               "maps": {"seq": _colour_map("cividis"), "div": _colour_map("PuOr_r")}}
    template = resources.files("scatterscope").joinpath("viewer_template.html").read_text()
    page = (template.replace("__TITLE__", html.escape(record["capture"]))
            .replace("__DATA__", json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")))
    (folder / "viewer.html").write_text(page)
    return len(page.encode())
