# SPDX-License-Identifier: GPL-3.0-or-later
"""The reference visibility backend: the sweep of ``core.visibility`` in numpy.

Per slice the bilinear look-back is the same fractional offset for every
voxel (the projection is orthographic), so it is two lerps of shifted views
of the previous slice: O(J) per view, no gathers. Views run on a thread pool
(numpy releases the GIL in its loops), one view per thread.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..core.visibility import block_shape, sweep_geometry
from .base import ViewSummary, VisibilityBackend, VolumeFields

# The smallest float32 normal: log2 of a zero u stays finite and u log u stays 0.
_TINY = np.float32(np.finfo(np.float32).tiny)


class _AxisLayout:
    """The volume's fields permuted so that slices along one axis are contiguous.

    Kept voxels of a slice are stored densely (the slice of 1/W) when they
    are many, or as indices when they are few, whichever reads less.
    """

    SPARSE_BELOW = 0.3  # fraction of a slice kept under which gathering beats a dense pass

    def __init__(
        self,
        log_transmit: np.ndarray,
        inverse_weight: np.ndarray | None,
        axis: int,
        block: int,
        samples: np.ndarray | None = None,
    ):
        self.log_transmit = np.ascontiguousarray(np.moveaxis(log_transmit, axis, 0))
        count, n1, n2 = self.log_transmit.shape
        self.samples = self._sample_slices(samples, inverse_weight, log_transmit.shape, axis)
        self.block = block
        self.layer_shape = block_shape((count, n1, n2), block)
        self.dense: list[np.ndarray | None] = []
        self.sparse: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
        if inverse_weight is None:
            return
        permuted = np.moveaxis(inverse_weight, axis, 0)
        rows, cols = np.divmod(np.arange(n1 * n2), n2)
        local_atom = (rows // block) * self.layer_shape[2] + cols // block
        for s in range(count):
            flat = np.ascontiguousarray(permuted[s]).ravel()
            index = np.flatnonzero(flat)
            if len(index) >= self.SPARSE_BELOW * flat.size:
                self.dense.append(flat.reshape(n1, n2))
                self.sparse.append(None)
            else:
                self.dense.append(None)
                kept = (index.astype(np.int32), flat[index], local_atom[index].astype(np.int32))
                self.sparse.append(kept if len(index) else None)

    @staticmethod
    def _sample_slices(samples, inverse_weight, shape, axis) -> list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
        """Per slice along ``axis``: (index in the slice, index in ``samples``, 1/W) of the sampled voxels."""
        if samples is None or inverse_weight is None:
            return []
        coords = np.unravel_index(samples, shape)
        others = [coords[a] for a in range(3) if a != axis]
        n2 = shape[[a for a in range(3) if a != axis][1]]
        in_slice = (others[0] * n2 + others[1]).astype(np.int64)
        weights = inverse_weight.ravel()[samples]
        out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * shape[axis]
        order = np.argsort(coords[axis], kind="stable")
        slices, starts = np.unique(coords[axis][order], return_index=True)
        for s, chunk in zip(slices, np.split(order, starts[1:]), strict=True):
            out[s] = (in_slice[chunk], chunk, weights[chunk])
        return out

    def block_sums(self, layer_u: np.ndarray, out: np.ndarray) -> None:
        """Add the sums of a layer's u (summed over its slices) over each block to ``out`` (b1 * b2)."""
        b, (_, b1, b2) = self.block, self.layer_shape
        if b == 1:
            out += layer_u.ravel()
            return
        n1, n2 = layer_u.shape
        padded = np.zeros((b1 * b, b2 * b), dtype=np.float32)
        padded[:n1, :n2] = layer_u
        out += padded.reshape(b1, b, b2, b).sum(axis=(1, 3), dtype=np.float64).ravel()


class NumpyBackend(VisibilityBackend):
    """CPU reference; also the fallback when no GPU backend can start."""

    name = "numpy"
    supports_samples = True  # reports u at single voxels (``samples``) beside the block sums

    def __init__(self, threads: int | None = None):
        self.threads = max(1, threads or os.cpu_count() or 1)
        self._layouts: dict[int, _AxisLayout] = {}

    def open(self, fields: VolumeFields) -> None:
        self.shape = fields.shape
        self.spacing = fields.spacing
        self.block = fields.block
        self._samples = None if fields.samples is None else np.asarray(fields.samples, dtype=np.int64)
        with np.errstate(divide="ignore"):
            self._log_transmit = np.log1p(-np.clip(fields.opacity, 0.0, 1.0, dtype=np.float32))
        inverse = fields.inverse_weight
        self._inverse = None if inverse is None else np.asarray(inverse, dtype=np.float32)
        self._layouts = {}

    def close(self) -> None:
        self._layouts = {}
        self._log_transmit = None
        self._inverse = None
        self._samples = None

    def _layout(self, axis: int) -> _AxisLayout:
        # NOTE: built on first use: most direction sets touch all three axes,
        # but a single-view call should not pay for three permuted copies.
        if axis not in self._layouts:
            self._layouts[axis] = _AxisLayout(self._log_transmit, self._inverse, axis, self.block, self._samples)
        return self._layouts[axis]

    def _sweep(self, direction) -> Iterator[tuple[int, np.ndarray]]:
        """Yield (slice index along the sweep axis, visibility of that slice), front to back.

        The yielded array is reused: consume it before the next step.
        """
        geometry = sweep_geometry(direction, self.spacing)
        log_transmit = self._layout(geometry.axis).log_transmit
        count, n1, n2 = log_transmit.shape
        order = range(count - 1, -1, -1) if geometry.reverse else range(count)
        (o1, o2), exponent = geometry.offset, np.float32(geometry.exponent)
        f1, f2 = math.floor(o1), math.floor(o2)
        w1, w2 = np.float32(o1 - f1), np.float32(o2 - f2)
        pad1, pad2 = abs(f1) + 1, abs(f2) + 1
        # Previous slice's visibility * transmittance, framed by ones (outside counts as visible).
        framed = np.ones((n1 + 2 * pad1, n2 + 2 * pad2), dtype=np.float32)
        interior = framed[pad1 : pad1 + n1, pad2 : pad2 + n2]
        rows = np.empty((n1, n2 + 2 * pad2), dtype=np.float32)
        transmit = np.empty((n1, n2), dtype=np.float32)
        visibility = np.ones((n1, n2), dtype=np.float32)
        r0, c0 = pad1 + f1, pad2 + f2
        previous = None
        for index in order:
            if previous is not None:
                np.multiply(log_transmit[previous], exponent, out=transmit)
                np.exp(transmit, out=transmit)
                np.multiply(visibility, transmit, out=interior)
                _lerp(framed[r0 : r0 + n1], framed[r0 + 1 : r0 + 1 + n1], w1, rows)
                _lerp(rows[:, c0 : c0 + n2], rows[:, c0 + 1 : c0 + 1 + n2], w2, visibility)
            yield index, visibility
            previous = index

    def visibility(self, direction) -> np.ndarray:
        geometry = sweep_geometry(direction, self.spacing)
        out = np.empty(self._layout(geometry.axis).log_transmit.shape, dtype=np.float32)
        for index, slice_visibility in self._sweep(direction):
            out[index] = slice_visibility
        return np.moveaxis(out, 0, geometry.axis)

    def summary(self, direction) -> ViewSummary:
        if self._inverse is None:
            raise RuntimeError("open() the backend with inverse_weight to get summaries")
        geometry = sweep_geometry(direction, self.spacing)
        layout = self._layout(geometry.axis)
        layers, b1, b2 = layout.layer_shape
        mass = np.zeros((layers, b1 * b2), dtype=np.float64)
        sigma = u_log_u = 0.0
        sample_mass = None if self._samples is None else np.zeros(len(self._samples))
        u_slice = log_slice = None
        # Dense slices add into one buffer per layer of blocks, reduced to blocks once per layer.
        layer_u, layer = None, None
        for index, slice_visibility in self._sweep(direction):
            if sample_mass is not None and layout.samples[index] is not None:
                where, into, inverse = layout.samples[index]
                sample_mass[into] = slice_visibility.ravel()[where] * inverse
            dense, sparse = layout.dense[index], layout.sparse[index]
            if dense is not None:
                if u_slice is None:
                    u_slice, log_slice = np.empty_like(dense), np.empty_like(dense)
                    layer_u = np.zeros_like(dense)
                u = np.multiply(slice_visibility, dense, out=u_slice)
                logs = np.log2(np.maximum(u, _TINY, out=log_slice), out=log_slice)
                if layer is not None and layer != index // self.block:
                    layout.block_sums(layer_u, mass[layer])
                    layer_u.fill(0)
                layer = index // self.block
                layer_u += u
            elif sparse is not None:
                kept, inverse, atom = sparse
                u = slice_visibility.ravel()[kept]
                u *= inverse
                logs = np.log2(np.maximum(u, _TINY))
                mass[index // self.block] += np.bincount(atom, weights=u, minlength=b1 * b2)
            else:
                continue
            sigma += float(u.sum(dtype=np.float64))
            u_log_u += float(np.vdot(u, logs))
        if layer is not None:
            layout.block_sums(layer_u, mass[layer])
        atom_mass = np.moveaxis(mass.reshape(layers, b1, b2), 0, geometry.axis).ravel()
        return ViewSummary(sigma, u_log_u, atom_mass, sample_mass)

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        directions = [np.asarray(d, dtype=np.float64) for d in directions]
        for d in directions:  # build the layouts before the threads race for them
            self._layout(sweep_geometry(d, self.spacing).axis)
        if self.threads == 1 or len(directions) < 2:
            yield from map(self.summary, directions)
            return
        # NOTE: a few views in flight, not all: closing this generator (Esc in Blender) then waits for
        # at most one view per thread, and the views not started are dropped.
        pool = ThreadPoolExecutor(self.threads)
        try:
            pending = deque(pool.submit(self.summary, d) for d in directions[: 2 * self.threads])
            for d in directions[2 * self.threads :] + [None] * len(pending):
                done = pending.popleft().result()
                if d is not None:
                    pending.append(pool.submit(self.summary, d))
                yield done
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _lerp(a: np.ndarray, b: np.ndarray, weight: np.float32, out: np.ndarray) -> None:
    """out = a + weight * (b - a), without temporaries."""
    if weight == 0:
        np.copyto(out, a)
        return
    np.subtract(b, a, out=out)
    out *= weight
    out += a
