# SPDX-License-Identifier: GPL-3.0-or-later
"""A volume read a box at a time, and its downsampled copy made as a block mean, box by box.

A reader that can read part of a file (a memory map, a gzip stream read in order, TIFF pages, Zarr
chunks) describes it as a ``ChunkedVolume``; ``block_mean`` then makes the copy scored at
``--max-resolution`` without ever holding the full volume: it holds the copy's sums (float64) and two
boxes of about ``BOX_VOXELS`` voxels (the one summed, and the next, read meanwhile).

The block mean is the area-weighted mean over each coarse voxel's footprint: a coarse voxel of the
n -> m axis covers n/m fine ones, partly covering those at its ends. It is separable, so each box adds
``Wx @ box @ Wy^T @ Wz^T`` (``W`` the sparse weights of an axis, restricted to the box's columns) into
the copy. Boxes are always added in the same order, so a run on a cluster worker gives the very numbers
a local run does.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .errors import ViewselError

Box = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]  # (start, stop) along x, y, z

# Voxels of one box read at a time (about 128 MiB once made float64): the "few chunks" of the memory bound.
BOX_VOXELS = 1 << 24
# Bytes per voxel of the scored copy while it is made: the float64 sums, and the float32 copy they become.
COPY_BYTES_PER_VOXEL = 8 + 4 + 4
# Bytes per voxel of one box in flight: as stored (at most 8), its float64 copy and the partial sums.
BOX_BYTES_PER_VOXEL = 8 + 8 + 8


@dataclass(frozen=True)
class ChunkedVolume:
    """A volume on disk, read by boxes: ``read(box)`` gives ``data[x0:x1, y0:y1, z0:z1]`` as stored.

    ``chunk`` is the storage's own unit in [x, y, z] (a Zarr chunk; (X, Y, 1) for a file with x fastest);
    boxes are whole multiples of it. ``in_order``: boxes must be read in ``boxes()`` order (a gzip stream).
    """

    shape: tuple[int, int, int]
    dtype: np.dtype
    chunk: tuple[int, int, int]
    read: Callable[[Box], np.ndarray]
    in_order: bool = False

    def boxes(self, voxels: int | None = None) -> list[Box]:
        """Boxes covering the volume, each whole chunks and at most ``voxels`` (``BOX_VOXELS``; one chunk if bigger),
        in C order of the box grid: for slabs along z, z ascending."""
        voxels = BOX_VOXELS if voxels is None else voxels
        size = [min(c, n) for c, n in zip(self.chunk, self.shape, strict=True)]
        for axis in (2, 1, 0):  # grow along the slowest axis of a slab first, then the others
            while size[axis] < self.shape[axis] and math.prod(size) * 2 <= voxels:
                size[axis] = min(self.shape[axis], size[axis] * 2)
        ranges = [[(s, min(s + step, n)) for s in range(0, n, step)] for step, n in zip(size, self.shape, strict=True)]
        return [(rx, ry, rz) for rx in ranges[0] for ry in ranges[1] for rz in ranges[2]]

    def dense(self) -> np.ndarray:
        """The whole volume as stored (float64 where a reader scales the values): for a volume that fits."""
        whole = None
        for box in self.boxes():
            part = np.asarray(self.read(box))
            if whole is None:
                whole = np.empty(self.shape, dtype=part.dtype)
            whole[tuple(slice(a, b) for a, b in box)] = part
        return whole


def array_volume(array: np.ndarray, empty: np.ndarray | None = None) -> ChunkedVolume:
    """An array (in memory or memory-mapped, indexed [x, y, z]) as a ``ChunkedVolume``, in slabs along its
    slowest axis in memory; ``empty`` voxels read as NaN."""
    slowest = int(np.argmax(array.strides)) if array.ndim == 3 else 0
    chunk = tuple(1 if axis == slowest else n for axis, n in enumerate(array.shape))

    mapped = isinstance(array, np.memmap)

    def read(box: Box) -> np.ndarray:
        where = tuple(slice(a, b) for a, b in box)
        part = np.array(array[where]) if mapped else array[where]  # a map's pages read here, on the reading thread
        if empty is None or not empty[where].any():
            return part
        part = part.astype(np.float64)
        part[empty[where]] = np.nan
        return part

    return ChunkedVolume(tuple(int(n) for n in array.shape), array.dtype, chunk, read)


def downsampled_shape(shape, max_resolution: int) -> tuple[int, int, int]:
    """The grid of the copy whose longest axis is ``max_resolution``, each axis shrunk alike."""
    longest = max(shape)
    return tuple(max(1, round(n * max_resolution / longest)) for n in shape)


def axis_weights(n: int, m: int):
    """The (m, n) sparse matrix of the block mean from n voxels to m: row o averages the voxels that coarse voxel
    o covers, each weighted by how much of it lies inside (the rows sum to 1)."""
    from scipy import sparse

    width = n / m
    rows, cols, values = [], [], []
    for o in range(m):
        lo, hi = o * width, (o + 1) * width
        for i in range(int(math.floor(lo)), min(n, int(math.ceil(hi)))):
            overlap = min(hi, i + 1) - max(lo, i)
            if overlap > 0:
                rows.append(o)
                cols.append(i)
                values.append(overlap / width)
    return sparse.csc_matrix((values, (rows, cols)), shape=(m, n), dtype=np.float64)


def _along(weights, part: np.ndarray, axis: int) -> tuple[np.ndarray, int]:
    """``part`` with ``axis`` replaced by the weights' rows that touch it: (the result, its first row)."""
    rows = weights.indices  # csc: the row of each stored weight
    first, last = int(rows.min()), int(rows.max()) + 1
    moved = np.moveaxis(part, axis, 0)
    flat = np.ascontiguousarray(moved).reshape(moved.shape[0], -1)
    out = (weights.tocsr()[first:last] @ flat).reshape((last - first,) + moved.shape[1:])
    return np.moveaxis(out, 0, axis), first


@dataclass
class Extremes:
    """The finite values' min and max over the full-resolution voxels seen so far, and how many were not finite."""

    low: float = math.inf
    high: float = -math.inf
    not_finite: int = 0

    def see(self, part: np.ndarray, finite: np.ndarray | None) -> None:
        values = part if finite is None else part[finite]
        if values.size:
            self.low, self.high = min(self.low, float(values.min())), max(self.high, float(values.max()))
        if finite is not None:
            self.not_finite += int(finite.size - np.count_nonzero(finite))


def block_mean(
    volume: ChunkedVolume,
    shape: tuple[int, int, int],
    nan_as_zero: bool,
    refuse: Callable[[int, Box], Exception],
    on_box: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, Extremes]:
    """The block mean of ``volume`` onto ``shape`` (float64; NaN where no fine voxel has a value), and the full
    volume's extremes. Voxels that are NaN or Inf are left out of the mean with ``nan_as_zero``, else the first
    box holding any raises ``refuse(count, box)``. ``on_box(done, total)`` is told after each box."""
    # NOTE: a box is summed in float32 when that holds its values exactly (up to 16-bit integers and float32),
    # which halves the memory traffic of the biggest step; the copy's sums over boxes are float64.
    exact = volume.dtype.kind == "b" or (
        volume.dtype.kind in "iuf" and volume.dtype.itemsize <= (4 if volume.dtype.kind == "f" else 2)
    )
    work = np.float32 if exact else np.float64
    weights = [axis_weights(n, m).astype(work) for n, m in zip(volume.shape, shape, strict=True)]
    sums = np.zeros(shape, dtype=np.float64)
    missing = None  # the weight of left-out voxels in each coarse voxel, once there are any
    extremes = Extremes()
    boxes = volume.boxes()
    # NOTE: the next box is read on a thread while this one is summed (one read in flight, in order): the disk
    # and the CPU work side by side, and two boxes are held at most.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="viewsel-read") as reader:
        pending = reader.submit(volume.read, boxes[0])
        for done, box in enumerate(boxes, 1):
            stored = np.asarray(pending.result())
            if done < len(boxes):
                pending = reader.submit(volume.read, boxes[done])
            missing = _add_box(stored, box, sums, missing, extremes, work, weights, nan_as_zero, refuse)
            if on_box is not None:
                on_box(done, len(boxes))
    if missing is not None:
        covered = 1.0 - missing
        with np.errstate(invalid="ignore", divide="ignore"):
            sums = np.where(covered > 1e-9, sums / covered, np.nan)
    return sums, extremes


def _add_box(stored, box, sums, missing, extremes, work, weights, nan_as_zero, refuse):
    """Add one box read (``stored``) into the copy's ``sums``; returns the left-out weights (None: none yet)."""
    if stored.shape != tuple(b - a for a, b in box):
        raise ViewselError(f"a box of {stored.shape} voxels was read where {box} was asked for")
    finite = None
    if stored.dtype.kind == "f" and not np.isfinite(stored).all():
        finite = np.isfinite(stored)
        if not nan_as_zero:
            raise refuse(int(finite.size - np.count_nonzero(finite)), box)
    extremes.see(stored, finite)
    part = np.asarray(stored, dtype=work)
    if finite is not None:
        part = np.where(finite, part, work(0))
        if missing is None:
            missing = np.zeros(sums.shape, dtype=np.float64)
        _add(missing, (~finite).astype(work), box, weights)
    _add(sums, part, box, weights)
    return missing


def _add(into: np.ndarray, part: np.ndarray, box: Box, weights) -> None:
    if part.flags.f_contiguous and not part.flags.c_contiguous:
        # NOTE: read [z, y, x] as it lies (TIFF pages, Zarr chunks, a file with x fastest): the same sums, each
        # axis in turn from the slowest in memory, so no box is copied to reorder it.
        part, into, box, weights = part.T, into.T, box[::-1], weights[::-1]
    starts = []
    for axis, ((a, b), w) in enumerate(zip(box, weights, strict=True)):
        part, first = _along(w[:, a:b], part, axis)
        starts.append(first)
    where = tuple(slice(s, s + n) for s, n in zip(starts, part.shape, strict=True))
    into[where] += part


def chunked_bytes(shape, max_resolution: int) -> int:
    """Peak memory of ``block_mean`` onto the copy at ``max_resolution``: the copy, and one box in flight."""
    copy = math.prod(downsampled_shape(shape, max_resolution))
    return copy * COPY_BYTES_PER_VOXEL + min(BOX_VOXELS, math.prod(shape)) * BOX_BYTES_PER_VOXEL


def scaled(volume: ChunkedVolume, slope: float, inter: float) -> ChunkedVolume:
    """``volume`` with each value v read as ``v * slope + inter`` (float64), as a NIfTI header scales them."""
    if slope == 1.0 and inter == 0.0:
        return volume

    def read(box: Box) -> np.ndarray:
        return np.asarray(volume.read(box), dtype=np.float64) * slope + inter

    return ChunkedVolume(volume.shape, np.dtype(np.float64), volume.chunk, read, volume.in_order)


def file_volume(path, offset: int, dtype: np.dtype, shape, gzip: bool = False, skip: int = 0) -> ChunkedVolume:
    """The volume ``shape`` [x, y, z] stored x fastest at byte ``offset`` of ``path``: raw (a memory map), or
    ``skip`` bytes into a gzip stream that starts there (read in z order; a read further back starts it again)."""
    shape = tuple(int(n) for n in shape)
    dtype = np.dtype(dtype)
    if not gzip:
        return array_volume(np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F"))
    slabs = _GzipSlabs(path, offset, skip, dtype, shape)
    return ChunkedVolume(shape, dtype, (shape[0], shape[1], 1), slabs, in_order=True)


class _GzipSlabs:
    """Reads z-slabs of a volume x fastest in a gzip stream, going forward; closes the file after the last slab."""

    def __init__(self, path, offset: int, skip: int, dtype: np.dtype, shape):
        self.path, self.offset, self.skip, self.dtype, self.shape = path, offset, skip, dtype, shape
        self.plane = shape[0] * shape[1] * dtype.itemsize
        self.handle, self.file, self.next_z = None, None, 0

    def __call__(self, box: Box) -> np.ndarray:
        import gzip

        (x0, x1), (y0, y1), (z0, z1) = box
        if self.handle is None or z0 < self.next_z:
            self.close()
            self.file = open(self.path, "rb")  # noqa: SIM115 -- kept open between slabs, closed after the last
            self.file.seek(self.offset)
            self.handle, self.next_z = gzip.GzipFile(fileobj=self.file, mode="rb"), 0
        want = (z1 - z0) * self.plane
        try:
            if self.handle.tell() == 0 and self.skip:
                self.handle.seek(self.skip)
            if z0 > self.next_z:
                self.handle.seek((z0 - self.next_z) * self.plane, 1)
            data = self.handle.read(want)
        except (OSError, EOFError, zlib.error) as error:  # a damaged stream: gzip.BadGzipFile is an OSError
            self.close()
            raise ViewselError(f"cannot decompress the gzip data ({type(error).__name__}: {error})") from None
        if len(data) != want:
            self.close()
            raise ViewselError(f"the gzip data end after {z0 * self.plane + len(data)} bytes of the voxels: truncated")
        self.next_z = z1
        if z1 >= self.shape[2]:
            self.close()
        slab = np.frombuffer(data, dtype=self.dtype).reshape((self.shape[0], self.shape[1], z1 - z0), order="F")
        return slab[x0:x1, y0:y1]

    def close(self) -> None:
        for handle in (self.handle, self.file):
            if handle is not None:
                handle.close()
        self.handle = self.file = None


def step_of(volume: ChunkedVolume, depth: int, index: int) -> ChunkedVolume:
    """Step ``index`` of a series whose steps, ``depth`` slices each, follow one another along z in ``volume``."""
    if index == 0 and volume.shape[2] == depth:
        return volume

    def read(box: Box) -> np.ndarray:
        (x0, x1), (y0, y1), (z0, z1) = box
        return volume.read(((x0, x1), (y0, y1), (z0 + index * depth, z1 + index * depth)))

    return ChunkedVolume((*volume.shape[:2], depth), volume.dtype, volume.chunk, read, volume.in_order)
