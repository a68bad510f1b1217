# SPDX-License-Identifier: GPL-3.0-or-later
"""Colour maps: evenly spaced sRGB stops, read with linear interpolation between them.

The pictures (``drawing``) use them as they are (sRGB is what a PNG holds); the looks put them on the
material's colour ramp, which takes scene-linear colours (``srgb_to_linear``).

Viridis and magma are Matplotlib's (BIDS colormap, CC0), coolwarm is Kenneth Moreland's diverging map
(as Matplotlib ships it), each sampled at its published points; bone is this project's own: the warm
ivory of CT bone presets, light ivory to white. It stays light on purpose: a colour is also what a lit volume
scatters (its albedo), and light scattered many times deepens it: a tan first stop rendered the surface of
the tooth wood-brown, where the colour map starts (on the opaque part, ``Look.opaque_share``).
"""

from __future__ import annotations

import numpy as np

from .errors import ViewselError

COLOUR_MAPS: dict[str, np.ndarray] = {
    "bone": np.array(
        [[0.880, 0.800, 0.680], [0.930, 0.870, 0.770], [0.960, 0.920, 0.850], [0.980, 0.960, 0.910],
         [1.000, 0.990, 0.960], [1.000, 1.000, 0.990]]
    ),
    "viridis": np.array(
        [[0.267, 0.005, 0.329], [0.283, 0.141, 0.458], [0.254, 0.265, 0.530], [0.207, 0.372, 0.553],
         [0.164, 0.471, 0.558], [0.128, 0.567, 0.551], [0.135, 0.659, 0.518], [0.267, 0.749, 0.441],
         [0.478, 0.821, 0.318], [0.741, 0.873, 0.150], [0.993, 0.906, 0.144]]
    ),
    "magma": np.array(
        [[0.001462, 0.000466, 0.013866], [0.078815, 0.054184, 0.211667], [0.232077, 0.059889, 0.437695],
         [0.390384, 0.100379, 0.501864], [0.550287, 0.161158, 0.505719], [0.716387, 0.214982, 0.475290],
         [0.868793, 0.287728, 0.409303], [0.967671, 0.439703, 0.359810], [0.994738, 0.624350, 0.427397],
         [0.995680, 0.812706, 0.572645], [0.987053, 0.991438, 0.749504]]
    ),
    "coolwarm": np.array(
        [[0.229806, 0.298718, 0.753683], [0.383013, 0.509419, 0.917388], [0.552953, 0.688929, 0.995376],
         [0.722193, 0.813953, 0.976575], [0.865395, 0.865410, 0.865396], [0.958853, 0.769768, 0.678008],
         [0.958003, 0.602842, 0.481776], [0.869187, 0.378313, 0.300267], [0.705673, 0.015556, 0.150233]]
    ),
}  # fmt: skip


def stops(name: str) -> np.ndarray:
    """The (N, 3) sRGB stops of colour map ``name``, evenly spaced over [0, 1]."""
    try:
        return COLOUR_MAPS[name]
    except KeyError:
        raise ViewselError(f"unknown colour map {name!r} (known: {', '.join(COLOUR_MAPS)})") from None


def colour_map(values, name: str = "viridis") -> np.ndarray:
    """sRGB colours (..., 3) of ``values`` in [0, 1] (clipped) on colour map ``name``."""
    table = stops(name)
    t = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * (len(table) - 1)
    lo = np.floor(t).astype(int).clip(0, len(table) - 2)
    f = (t - lo)[..., None]
    return table[lo] * (1 - f) + table[lo + 1] * f


def srgb_to_linear(rgb) -> np.ndarray:
    """sRGB-encoded colour values in [0, 1] as linear ones (IEC 61966-2-1)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
