# SPDX-License-Identifier: GPL-3.0-or-later
"""Geometry of the front-to-back visibility sweep, shared by every backend.

For a view direction d (unit, from the volume centre toward the camera) the
sweep runs along the grid axis most parallel to d, starting at the slice
nearest the camera. Each voxel centre of the next slice looks back along the
ray toward the camera and takes the bilinear sample, at the point where that
ray crossed the previous slice, of the previous slice's visibility times its
transmittance. A sample outside the previous slice counts as visible.

Transmittance is corrected for the length of a step: a voxel of opacity a
lets through (1 - a) ** (step / reference) where ``reference`` is the
smallest voxel spacing (the length at which the transfer function's opacity
is defined), so a constant slab follows Beer-Lambert in its path length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SweepGeometry:
    """How one view walks the grid.

    ``axis`` is the sweep axis; ``reverse`` is True when the camera is on the
    +axis side (so the sweep starts at the last slice); ``offset`` is where,
    in index units of the two other axes (in increasing axis order), the ray
    through a voxel centre crosses the previous slice; ``exponent`` is
    step / reference for the transmittance correction.
    """

    axis: int
    reverse: bool
    offset: tuple[float, float]
    exponent: float


def sweep_geometry(direction, spacing) -> SweepGeometry:
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    s = np.asarray(spacing, dtype=np.float64)
    # Most parallel in index space (voxels per unit of travel), so each look-back moves at most one voxel
    # along the other axes even when the spacing is anisotropic.
    axis = int(np.argmax(np.abs(d) / s))
    along = abs(d[axis])
    step = s[axis] / along
    others = [a for a in range(3) if a != axis]
    # One slice toward the camera moves s[axis] along the axis and so step * d in space.
    offset = tuple(float(step * d[k] / s[k]) for k in others)
    return SweepGeometry(axis, bool(d[axis] > 0), offset, float(step / s.min()))


def rescaled_opacity(opacity: np.ndarray, opacity_length: float, voxel_length: float) -> np.ndarray:
    """Opacity over ``voxel_length`` of material whose opacity over ``opacity_length`` is ``opacity``.

    A downsampled copy has bigger voxels than the transfer function's opacity was defined for (the
    original's smallest spacing): each of its voxels stands for several of the original's along a ray.
    """
    if voxel_length == opacity_length:
        return opacity
    with np.errstate(divide="ignore"):
        rescaled = -np.expm1(np.log1p(-np.clip(opacity, 0.0, 1.0)) * (voxel_length / opacity_length))
    return rescaled.astype(np.float32)


def block_sums(values: np.ndarray, block: int, dtype=np.int32) -> np.ndarray:
    """Sums of ``values`` (3D) over each ``block``-edged cube of the grid that covers it, in ``dtype``.

    One axis at a time, by adding the ``block`` strided views of each run (numpy's sums over short axes
    are several times slower); cubes at the far ends are partial.
    """
    out = values
    for axis in range(3):
        count = -(-out.shape[axis] // block)
        if count * block != out.shape[axis]:
            pad = [(0, 0)] * 3
            pad[axis] = (0, count * block - out.shape[axis])
            out = np.pad(out, pad)
        runs = out.reshape(out.shape[:axis] + (count, block) + out.shape[axis + 1 :])
        at = [slice(None)] * (axis + 1)
        total = runs[(*at, 0)].astype(dtype)
        for k in range(1, block):
            total += runs[(*at, k)]
        out = total
    return out


def block_shape(shape, block: int) -> tuple[int, int, int]:
    """Shape of the grid of ``block``-edged cubes that covers ``shape``."""
    return tuple(-(-int(n) // block) for n in shape)
