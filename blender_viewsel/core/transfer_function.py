# SPDX-License-Identifier: GPL-3.0-or-later
"""Piecewise-linear opacity transfer functions, applied through a lookup table.

Control points are ``(position, opacity)`` with the position in [0, 1] over a
value range ``(lo, hi)`` of data values. Scoring uses opacity only; colour
rides along for the Blender material.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ViewselError

LUT_SIZE = 4096

# name -> function of an optional float argument giving control points
PRESETS = {
    "ramp": lambda p=None: ((0.0, 0.0), (1.0, 1.0)),
    "linear": lambda p=None: ((0.0, 0.0), (1.0, 1.0)),
    "tent": lambda p=0.5: _tent(0.5 if p is None else p, 0.15),
    "step": lambda p=0.5: _step(0.5 if p is None else p),
    "high": lambda p=0.5: ((0.0, 0.0), (0.5 if p is None else p, 0.0), (1.0, 1.0)),
    "opaque": lambda p=None: ((0.0, 1.0), (1.0, 1.0)),
}
UNPARAMETERISED = ("ramp", "linear", "opaque")
PRESET_HELP = "ramp, tent[:CENTRE], step[:THRESHOLD], high[:START], opaque"


def _tent(centre: float, half_width: float) -> tuple[tuple[float, float], ...]:
    lo, hi = max(0.0, centre - half_width), min(1.0, centre + half_width)
    return ((0.0, 0.0), (lo, 0.0), (centre, 1.0), (hi, 0.0), (1.0, 0.0))


def _step(threshold: float) -> tuple[tuple[float, float], ...]:
    eps = 1.0 / (LUT_SIZE - 1)
    return ((0.0, 0.0), (max(0.0, threshold - eps), 0.0), (threshold, 1.0), (1.0, 1.0))


@dataclass(frozen=True)
class TransferFunction:
    """Opacity as a piecewise-linear function of the normalised data value."""

    points: tuple[tuple[float, float], ...]
    value_range: tuple[float, float] | None = None
    spec: str = ""

    def __post_init__(self):
        points = tuple(sorted((float(p), float(a)) for p, a in self.points))
        if not points:
            raise ViewselError("transfer function has no control points")
        for position, alpha in points:
            if not (0.0 <= position <= 1.0 and 0.0 <= alpha <= 1.0):
                raise ViewselError(f"transfer function point {position}:{alpha} is outside [0, 1]")
        object.__setattr__(self, "points", points)
        if self.value_range is not None:
            lo, hi = (float(v) for v in self.value_range)
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                raise ViewselError(f"--tf-range must be LO,HI with LO < HI, got {lo},{hi}")
            object.__setattr__(self, "value_range", (lo, hi))

    @property
    def text(self) -> str:
        """The spec it was made from, or its points as ``V:A,V:A,...``: what a Result records."""
        return self.spec or ",".join(f"{p:g}:{a:g}" for p, a in self.points)

    def lut(self, size: int = LUT_SIZE) -> np.ndarray:
        """Opacity at ``size`` evenly spaced normalised values in [0, 1]."""
        positions, alphas = zip(*self.points, strict=True)
        return np.interp(np.linspace(0.0, 1.0, size), positions, alphas).astype(np.float32)

    def resolved_range(self, data: np.ndarray) -> tuple[float, float]:
        """The data values mapped to 0 and 1: the set range, else the data's min and max."""
        if self.value_range is not None:
            return self.value_range
        return float(np.min(data)), float(np.max(data))

    def opacity(self, data: np.ndarray, value_range: tuple[float, float] | None = None) -> np.ndarray:
        """Per-voxel opacity in [0, 1] (float32, same shape as ``data``)."""
        lo, hi = value_range or self.resolved_range(data)
        lut = self.lut()
        return lut[value_index(data, lo, hi, LUT_SIZE - 1, LUT_SIZE, np.rint)]


def value_index(data: np.ndarray, lo: float, hi: float, steps: int, count: int, rounding) -> np.ndarray:
    """``rounding((x - lo) * steps / (hi - lo))`` for each value, clipped to 0..count-1 (a table or bin index).

    NOTE: float64 arithmetic: in float32, data near the float32 limits overflows when ``lo`` is
    subtracted, and a range wider than float32 makes the scale underflow.
    """
    index = np.subtract(data, lo, dtype=np.float64)
    index *= steps / (hi - lo) if hi > lo else 0.0
    index = rounding(index, out=index)
    np.clip(index, 0, count - 1, out=index)
    return index.astype(np.int32 if count <= np.iinfo(np.int32).max + 1 else np.int64)


def parse_transfer_function(spec: str, value_range: tuple[float, float] | None = None) -> TransferFunction:
    """Parse ``--tf``: a preset name (``tent:0.6``) or ``v:a,v:a,...`` control points."""
    text = spec.strip()
    if not text:
        raise ViewselError("--tf is empty")
    name, _, argument = text.partition(":")
    if name.lower() in PRESETS:
        try:
            parameter = float(argument) if argument else None
        except ValueError:
            raise ViewselError(f"--tf {spec!r}: preset parameter {argument!r} is not a number") from None
        if parameter is not None and not 0.0 <= parameter <= 1.0:
            raise ViewselError(f"--tf {spec!r}: preset parameter must be in [0, 1]")
        if parameter is not None and name.lower() in UNPARAMETERISED:
            raise ViewselError(f"--tf {spec!r}: the {name.lower()} preset takes no parameter")
        return TransferFunction(PRESETS[name.lower()](parameter), value_range, spec=text)
    points = []
    for item in text.split(","):
        position, sep, alpha = item.partition(":")
        try:
            if not sep:
                raise ValueError
            points.append((float(position), float(alpha)))
        except ValueError:
            raise ViewselError(
                f"--tf {spec!r}: {item.strip()!r} is not VALUE:OPACITY (or use a preset: {PRESET_HELP})"
            ) from None
    if any(not (np.isfinite(p) and np.isfinite(a)) for p, a in points):
        raise ViewselError(f"--tf {spec!r}: control points must be finite numbers")
    return TransferFunction(tuple(points), value_range, spec=text)


def parse_value_range(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ViewselError(f"--tf-range {text!r} is not LO,HI") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise ViewselError(f"--tf-range {text!r}: need finite LO < HI")
    return lo, hi
