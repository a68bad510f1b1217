# SPDX-License-Identifier: GPL-3.0-or-later
"""A volume shader's density as a function of the grid value, and the opacity transfer function it implies.

The scene's node-tree reader (``scene.shader_tree``) walks a material and calls these on arrays of grid
values: the shader nodes' arithmetic as Cycles does it (Math, Map Range, Clamp, Mix), the extinction of
Blender's volume shaders, and the step from a density per unit length to a voxel's opacity.

Convention (Cycles' own): light crossing a path of length L through density d keeps exp(-d L) of itself,
so a voxel of world-space size s has opacity 1 - exp(-d s). ``s`` is the scored grid's smallest voxel
edge in world units: the length at which the scoring's transfer function gives a voxel's opacity.
"""

from __future__ import annotations

import numpy as np

from .errors import ViewselError
from .transfer_function import TransferFunction

SAMPLES = 1025  # grid values the density curve is sampled at, over the grid's value range
# Blender's default scene-linear luminance (Rec. 709): a colour plugged into a number becomes its grey.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def grid_values(value_range, samples: int = SAMPLES) -> np.ndarray:
    """Evenly spaced grid values over ``value_range`` (lo, hi), float64."""
    lo, hi = (float(v) for v in value_range)
    return np.linspace(lo, hi if hi > lo else lo + 1.0, samples)


def _safe_divide(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0, a / np.where(b != 0, b, 1.0), 0.0)


def _safe_power(a, b):
    # Cycles' safe_powf: a negative base with a non-integer exponent gives 0.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        bad = (a < 0) & (b != np.round(b))
        return np.where(bad, 0.0, np.power(np.where(bad, 1.0, a), b))


def _safe_log(a, b):
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (a > 0) & (b > 0) & (b != 1)
        return np.where(ok, np.log(np.where(ok, a, 1.0)) / np.log(np.where(ok, b, 2.0)), 0.0)


def _smooth_min(a, b, c):
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.maximum(c - np.abs(a - b), 0.0) / np.where(c != 0, c, 1.0)
        return np.where(c != 0, np.minimum(a, b) - h * h * h * c / 6.0, np.minimum(a, b))


def _wrap(a, b, c):
    span = b - c
    return np.where(span != 0, a - span * np.floor(_safe_divide(a - c, span)), c)


def _ping_pong(a, b, c=None):
    with np.errstate(invalid="ignore"):
        folded = np.abs(np.mod(a - b, 2 * np.where(b != 0, b, 1.0)) - b)
    return np.where(b != 0, folded, 0.0)


# Blender's Math node operations on arrays a, b, c (Cycles' safe variants where it has them).
MATH = {
    "ADD": lambda a, b, c: a + b,
    "SUBTRACT": lambda a, b, c: a - b,
    "MULTIPLY": lambda a, b, c: a * b,
    "DIVIDE": lambda a, b, c: _safe_divide(a, b),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c,
    "POWER": lambda a, b, c: _safe_power(a, b),
    "LOGARITHM": lambda a, b, c: _safe_log(a, b),
    "SQRT": lambda a, b, c: np.sqrt(np.maximum(a, 0.0)),
    "INVERSE_SQRT": lambda a, b, c: _safe_divide(1.0, np.sqrt(np.maximum(a, 0.0))),
    "ABSOLUTE": lambda a, b, c: np.abs(a),
    "EXPONENT": lambda a, b, c: np.exp(np.minimum(a, 700.0)),
    "MINIMUM": lambda a, b, c: np.minimum(a, b),
    "MAXIMUM": lambda a, b, c: np.maximum(a, b),
    "LESS_THAN": lambda a, b, c: (a < b).astype(np.float64),
    "GREATER_THAN": lambda a, b, c: (a > b).astype(np.float64),
    "SIGN": lambda a, b, c: np.sign(a),
    "COMPARE": lambda a, b, c: (np.abs(a - b) <= np.maximum(c, np.finfo(np.float32).eps)).astype(np.float64),
    "SMOOTH_MIN": _smooth_min,
    "SMOOTH_MAX": lambda a, b, c: -_smooth_min(-a, -b, c),
    "ROUND": lambda a, b, c: np.floor(a + 0.5),
    "FLOOR": lambda a, b, c: np.floor(a),
    "CEIL": lambda a, b, c: np.ceil(a),
    "TRUNC": lambda a, b, c: np.trunc(a),
    "FRACT": lambda a, b, c: a - np.floor(a),
    "MODULO": lambda a, b, c: np.where(b != 0, np.fmod(a, np.where(b != 0, b, 1.0)), 0.0),
    "FLOORED_MODULO": lambda a, b, c: np.where(b != 0, a - np.floor(_safe_divide(a, b)) * b, 0.0),
    "WRAP": _wrap,
    "SNAP": lambda a, b, c: np.floor(_safe_divide(a, b)) * b,
    "PINGPONG": _ping_pong,
    "SINE": lambda a, b, c: np.sin(a),
    "COSINE": lambda a, b, c: np.cos(a),
    "TANGENT": lambda a, b, c: np.tan(a),
    "ARCSINE": lambda a, b, c: np.arcsin(np.clip(a, -1.0, 1.0)),
    "ARCCOSINE": lambda a, b, c: np.arccos(np.clip(a, -1.0, 1.0)),
    "ARCTANGENT": lambda a, b, c: np.arctan(a),
    "ARCTAN2": lambda a, b, c: np.arctan2(a, b),
    "SINH": lambda a, b, c: np.sinh(np.clip(a, -700.0, 700.0)),
    "COSH": lambda a, b, c: np.cosh(np.clip(a, -700.0, 700.0)),
    "TANH": lambda a, b, c: np.tanh(a),
    "RADIANS": lambda a, b, c: np.radians(a),
    "DEGREES": lambda a, b, c: np.degrees(a),
}


def math(operation: str, a, b, c, use_clamp: bool = False) -> np.ndarray:
    """The Math node's ``operation`` on a, b, c (its three inputs), clamped to [0, 1] when it says so."""
    a, b, c = (np.asarray(v, dtype=np.float64) for v in (a, b, c))
    out = np.asarray(MATH[operation](a, b, c), dtype=np.float64)
    return np.clip(out, 0.0, 1.0) if use_clamp else out


def _smoothstep(edge0, edge1, x):
    t = np.clip(_safe_divide(x - edge0, edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _smootherstep(edge0, edge1, x):
    t = np.clip(_safe_divide(x - edge0, edge1 - edge0), 0.0, 1.0)
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def map_range(value, from_min, from_max, to_min, to_max, steps=4.0, interpolation="LINEAR", clamp=True):
    """The float Map Range node, as Cycles evaluates it (clamping only for LINEAR and STEPPED)."""
    value, from_min, from_max, to_min, to_max, steps = (
        np.asarray(v, dtype=np.float64) for v in (value, from_min, from_max, to_min, to_max, steps)
    )
    if interpolation in ("LINEAR", "STEPPED"):
        factor = _safe_divide(value - from_min, from_max - from_min)
        if interpolation == "STEPPED":
            factor = np.where(steps > 0, np.floor(factor * (steps + 1.0)) / np.where(steps > 0, steps, 1.0), 0.0)
    else:
        step = _smoothstep if interpolation == "SMOOTHSTEP" else _smootherstep
        factor = np.where(from_min > from_max, 1.0 - step(from_max, from_min, value), step(from_min, from_max, value))
    result = to_min + factor * (to_max - to_min)
    if clamp and interpolation in ("LINEAR", "STEPPED"):
        result = np.clip(result, np.minimum(to_min, to_max), np.maximum(to_min, to_max))
    return result


def clamp(value, lo, hi, clamp_type: str = "MINMAX") -> np.ndarray:
    """The Clamp node: MINMAX as given, RANGE with min and max swapped when min > max."""
    value, lo, hi = (np.asarray(v, dtype=np.float64) for v in (value, lo, hi))
    if clamp_type == "RANGE":
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    return np.minimum(np.maximum(value, lo), hi)


def mix(factor, a, b, clamp_factor: bool = True) -> np.ndarray:
    """The Mix node (float, or a colour's MIX blend): a + factor (b - a)."""
    factor = np.asarray(factor, dtype=np.float64)
    if clamp_factor:
        factor = np.clip(factor, 0.0, 1.0)
    if np.ndim(a) == 2 or np.ndim(b) == 2:  # colours: (N, 3)
        factor = factor[..., None] if np.ndim(factor) == 1 else factor
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a + factor * (b - a)


def grey(value) -> np.ndarray:
    """A colour (N, 3) as a number, as Blender converts it when plugged into one; a number as it is."""
    value = np.asarray(value, dtype=np.float64)
    return value @ LUMINANCE if value.ndim == 2 or (value.ndim == 1 and value.shape == (3,)) else value


def principled_extinction(density, colour, absorption_colour) -> np.ndarray:
    """Extinction of a Principled Volume (Cycles' svm_node_principled_volume), the mean over R, G, B:
    (colour + max(1 - colour, 0) max(1 - sqrt(absorption colour), 0)) density, density clamped at 0."""
    colour = np.asarray(colour, dtype=np.float64)
    absorbed = np.maximum(1.0 - colour, 0.0) * np.maximum(1.0 - np.sqrt(np.maximum(absorption_colour, 0.0)), 0.0)
    return np.maximum(np.asarray(density, dtype=np.float64), 0.0) * np.mean(colour + absorbed, axis=-1)


def absorption_extinction(density, colour) -> np.ndarray:
    """Extinction of a Volume Absorption: (1 - colour) density, the mean over R, G, B."""
    colour = np.asarray(colour, dtype=np.float64)
    return np.maximum(np.asarray(density, dtype=np.float64), 0.0) * np.mean(1.0 - colour, axis=-1)


def scatter_extinction(density, colour) -> np.ndarray:
    """Extinction of a Volume Scatter: colour times density, the mean over R, G, B."""
    colour = np.asarray(colour, dtype=np.float64)
    return np.maximum(np.asarray(density, dtype=np.float64), 0.0) * np.mean(colour, axis=-1)


def voxel_opacity(density, step: float) -> np.ndarray:
    """Opacity of a voxel ``step`` world units long at ``density`` per unit length: 1 - exp(-density step)."""
    return -np.expm1(-np.maximum(np.asarray(density, dtype=np.float64), 0.0) * float(step))


def opacity_transfer_function(values, density, step: float, spec: str) -> TransferFunction:
    """The transfer function that gives each grid value in ``values`` (evenly spaced, increasing) the opacity of
    a voxel ``step`` long at ``density`` (the shader's, per world unit, one per value)."""
    values = np.asarray(values, dtype=np.float64)
    density = np.broadcast_to(np.asarray(density, dtype=np.float64), values.shape)
    if np.any(np.isnan(density)):  # an infinite density is a fully opaque voxel, as it renders; NaN is nothing
        raise ViewselError(f"{spec}: the density is not a number for some grid values")
    alpha = np.clip(voxel_opacity(density, step), 0.0, 1.0)
    if not np.any(alpha > 0):
        raise ViewselError(f"{spec}: the density is 0 at every grid value, so nothing renders and nothing is scored")
    lo, hi = float(values[0]), float(values[-1])
    positions = (values - lo) / (hi - lo)
    return TransferFunction(tuple(zip(positions.tolist(), alpha.tolist(), strict=True)), (lo, hi), spec=spec)
