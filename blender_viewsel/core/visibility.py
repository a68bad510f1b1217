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

Perspective (an ``Eye``: a camera at a finite distance): the rays converge on the camera, so the look-back
of each voxel aims at the camera's position. In index coordinates, with the camera at e and the sweep
axis a, the ray through voxel (s, i, j) crosses the previous slice at offset (e_i - i, e_j - j) / |e_a - s|:
the offset along each other axis depends only on that axis' index and the slice (``PerspectiveGeometry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ViewselError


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


@dataclass(frozen=True)
class Eye:
    """A perspective camera: ``distance`` object units from the grid's centre toward unit ``direction``.

    The direction is kept as given (not recomputed from a position) so that an eye far away sweeps along
    exactly the axis the orthographic view of that direction does.
    """

    direction: tuple[float, float, float]
    distance: float

    def __post_init__(self):
        d = np.asarray(self.direction, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(d))
        if not (math.isfinite(norm) and norm > 0 and math.isfinite(self.distance) and self.distance > 0):
            raise ViewselError(f"a camera needs a direction and a positive distance, got {self.direction}, "
                               f"{self.distance}")  # fmt: skip
        object.__setattr__(self, "direction", tuple(float(c) for c in d / norm))
        object.__setattr__(self, "distance", float(self.distance))

    @classmethod
    def at(cls, position, centre) -> Eye:
        """The eye of a camera at object-space ``position``, for a grid centred at ``centre``."""
        offset = np.asarray(position, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
        return cls(tuple(offset), float(np.linalg.norm(offset)))


@dataclass(frozen=True)
class PerspectiveGeometry:
    """How a perspective view walks the grid: ``axis``, ``reverse`` as for ``SweepGeometry``; ``eye`` the camera
    in index coordinates (voxel [i, j, k]'s centre at (i, j, k)); ``exponent`` the step length over the
    reference length of a ray along the axis; ``ratio`` the spacing of the two other axes over the axis'."""

    axis: int
    reverse: bool
    eye: tuple[float, float, float]
    exponent: float
    ratio: tuple[float, float]

    @property
    def others(self) -> tuple[int, int]:
        return tuple(a for a in range(3) if a != self.axis)

    def offsets(self, index: int, n1: int, n2: int) -> tuple[np.ndarray, np.ndarray]:
        """Look-back offsets (float64, in voxels) of slice ``index`` along the two other axes: (n1,) and (n2,)."""
        gap = abs(self.eye[self.axis] - index)
        first, second = self.others
        return (self.eye[first] - np.arange(n1)) / gap, (self.eye[second] - np.arange(n2)) / gap

    def exponents(self, o1: np.ndarray, o2: np.ndarray) -> np.ndarray:
        """Step length over the reference length at each voxel of a slice whose offsets are ``o1``, ``o2``: (n1, n2)."""
        across = np.add.outer((self.ratio[0] * o1) ** 2, (self.ratio[1] * o2) ** 2)
        return self.exponent * np.sqrt(1.0 + across)


def perspective_geometry(eye: Eye, shape, spacing) -> PerspectiveGeometry:
    """The sweep of a perspective view: along the axis most parallel to the central ray (as ``sweep_geometry``)
    where the camera is beyond every slice of it, else the next most parallel such axis.

    A camera inside the volume's box is refused: no slicing sweeps front to back from there.
    """
    n = np.asarray(shape, dtype=np.float64)
    s = np.asarray(spacing, dtype=np.float64)
    d = np.asarray(eye.direction, dtype=np.float64)
    position = (n - 1) / 2 + eye.distance * d / s  # index coordinates
    beyond = np.abs(position - (n - 1) / 2) > n / 2  # past the box's faces along that axis
    if not beyond.any():
        raise ViewselError(
            f"the camera stands inside the volume's box ({eye.distance:.4g} units from its centre, the box's "
            f"half-sizes are {', '.join(f'{h:.4g}' for h in n * s / 2)}): move it out of the volume to score the view"
        )
    for axis in np.argsort(-(np.abs(d) / s), kind="stable"):
        if beyond[axis]:
            break
    others = [a for a in range(3) if a != axis]
    ratio = (float(s[others[0]] / s[axis]), float(s[others[1]] / s[axis]))
    return PerspectiveGeometry(int(axis), bool(position[axis] > (n[axis] - 1) / 2), tuple(float(p) for p in position),
                               float(s[axis] / s.min()), ratio)  # fmt: skip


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
