# SPDX-License-Identifier: GPL-3.0-or-later
"""The in-memory volume every reader produces and every later stage reads."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ViewselError


@dataclass(frozen=True)
class FullSize:
    """The full-resolution volume a copy was made from as it was read (``chunked.block_mean``), never held whole:
    its grid, and its values' min and max (the transfer function's range)."""

    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    extremes: tuple[float, float]


@dataclass(frozen=True)
class VolumeData:
    """A scalar field on a regular grid.

    ``data`` is float32 indexed ``data[x, y, z]`` (the order of OpenVDB's
    copyFromArray and of Blender object space). ``spacing`` is the size of a
    voxel along x, y, z in object units; ``origin`` is the object-space
    position of the centre of voxel [0, 0, 0].
    """

    data: np.ndarray
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    name: str = "volume"
    source: str = ""
    step: int | None = None
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    notes: tuple[str, ...] = field(default=())
    empty: np.ndarray | None = None  # bool [x, y, z]: voxels with no value (NaN/Inf read with --nan-as-zero)
    full: FullSize | None = None  # set on a copy downsampled as it was read: the volume it stands for

    def __post_init__(self):
        if self.data.ndim != 3:
            raise ViewselError(f"expected a 3D array, got shape {self.data.shape}", self.source or None)
        if self.data.dtype != np.float32:
            object.__setattr__(self, "data", np.asarray(self.data, dtype=np.float32))
        spacing = tuple(float(s) for s in self.spacing)
        if len(spacing) != 3 or not all(math.isfinite(s) and s > 0 for s in spacing):
            raise ViewselError(f"voxel spacing must be three positive numbers, got {self.spacing}", self.source or None)
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "origin", tuple(float(o) for o in self.origin))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.data.shape)

    @property
    def extent(self) -> np.ndarray:
        """Object-space size of the grid (voxel count times spacing)."""
        return np.asarray(self.shape, dtype=np.float64) * np.asarray(self.spacing)

    @property
    def center(self) -> np.ndarray:
        """Object-space centre of the grid (the view sphere's centre)."""
        return np.asarray(self.origin) + (np.asarray(self.shape) - 1) * 0.5 * np.asarray(self.spacing)

    def with_data(self, data: np.ndarray, **changes) -> VolumeData:
        return replace(self, data=data, **changes)

    def original(self) -> VolumeData:
        """The volume as the file holds it: itself, or for a copy downsampled as it was read, a stand-in of the full
        grid with no voxels (one zero, broadcast), for what a Result says of the volume."""
        if self.full is None:
            return self
        data = np.broadcast_to(np.zeros((), dtype=np.float32), self.full.shape)
        return VolumeData(data, self.full.spacing, self.name, self.source, self.step, self.full.origin, self.notes)

    def extremes(self) -> tuple[float, float]:
        """The values' min and max: of the full-resolution volume for a copy downsampled as it was read."""
        if self.full is not None:
            return self.full.extremes
        return float(self.data.min()), float(self.data.max())


def downsample(volume: VolumeData, max_resolution: int) -> VolumeData:
    """Resample so that the longest axis has at most ``max_resolution`` voxels, as a block mean (``chunked``).

    Over the same physical extent; spacing grows to match; voxels with no value (``empty``) take no part.
    Returns the volume itself when it is already small enough.
    """
    from . import chunked

    if max_resolution < 2:
        raise ViewselError(f"--max-resolution must be at least 2, got {max_resolution}")
    if max(volume.shape) <= max_resolution:
        return volume
    shape = chunked.downsampled_shape(volume.shape, max_resolution)
    sums, _ = chunked.block_mean(chunked.array_volume(volume.data, volume.empty), shape, True, None)
    empty = None
    if volume.empty is not None:
        empty = np.isnan(sums)
        sums[empty] = float(np.nanmin(sums)) if not empty.all() else 0.0
        empty = empty if empty.any() else None
    return downsampled(volume, sums.astype(np.float32), empty, "")


def downsampled(volume: VolumeData, data: np.ndarray, empty: np.ndarray | None, how: str) -> VolumeData:
    """``volume``'s copy on the coarser grid of ``data`` (same extent; spacing and origin to match), noted."""
    spacing = tuple(s * n / m for s, n, m in zip(volume.spacing, volume.shape, data.shape, strict=True))
    half = 0.5 * np.asarray(volume.spacing)
    origin = tuple(np.asarray(volume.origin) - half + 0.5 * np.asarray(spacing))
    note = f"scored a downsampled copy: {'x'.join(map(str, volume.shape))} -> {'x'.join(map(str, data.shape))}{how}"
    return replace(volume, data=data, spacing=spacing, origin=origin, notes=volume.notes + (note,), empty=empty)


def crop_bounds(spec: str, shape) -> tuple[slice, slice, slice]:
    """The index slices of a crop box ``X0,X1,Y0,Y1,Z0,Z1``: each a voxel index (an integer, the end excluded, as
    in numpy) or a fraction of its axis (written with a decimal point: 0.25, 1.0)."""
    parts = [p.strip() for p in str(spec).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise ViewselError(f"--crop takes X0,X1,Y0,Y1,Z0,Z1 (voxels, or fractions such as 0.25), got {spec!r}")
    bounds = []
    for axis, size in enumerate(shape):
        pair = zip(parts[2 * axis : 2 * axis + 2], values[2 * axis : 2 * axis + 2], strict=True)
        ends = [round(v * size) if "." in p else int(v) for p, v in pair]
        start, stop = max(0, ends[0]), min(size, ends[1])
        if stop <= start:
            raise ViewselError(f"--crop {spec} leaves nothing of axis {'xyz'[axis]} (0 to {size} voxels)")
        bounds.append(slice(start, stop))
    return tuple(bounds)


def cropped(volume: VolumeData, spec: str | None) -> VolumeData:
    """``volume`` cut to the crop box ``spec`` (``crop_bounds``), in the same object space; itself for None."""
    if not spec:
        return volume
    box = crop_bounds(spec, volume.shape)
    start = np.array([b.start for b in box])
    origin = tuple(np.asarray(volume.origin) + start * np.asarray(volume.spacing))
    empty = None if volume.empty is None else volume.empty[box]
    note = f"cropped to voxels {', '.join(f'{b.start}:{b.stop}' for b in box)} of {'x'.join(map(str, volume.shape))}"
    return replace(volume, data=np.ascontiguousarray(volume.data[box]), origin=origin, empty=empty,
                   notes=volume.notes + (note,))  # fmt: skip
