# SPDX-License-Identifier: GPL-3.0-or-later
"""The reference visibility backend: the sweep of ``core.visibility`` in numpy.

Per slice the bilinear look-back is the same fractional offset for every voxel (the projection is
orthographic), so it is two lerps of shifted copies of the previous slice: O(J) per view, no gathers.

What makes it fast in numpy is few calls, each over long contiguous runs:

- Views that share a sweep axis and side are swept together, stacked (views, ...) per slice; views of
  one batch that also share a step length share the transmittance (1 - a)^step of each slice. On the
  octahedral view sphere such views come in orbits of 4 or 8; ``sweep_order`` puts them side by side.
- A slice is stored flat, each row padded by a few columns, so that a shift by a row and a column is a
  shift of the flat array: the lerp along rows is one call over the whole batch, and the lerp between
  rows one matrix product (BLAS) per run of a few rows.
- Each view's previous slice is written at its own offset in a frame of ones (outside counts as
  visible), so that the look-back of every view of the batch reads the same window.

The batches run one after the other; a view alone, or a batch whose views share a step length little, has
its transmittance computed on a second thread, ahead of its sweep.

Where numba is installed, summaries, perspective visibility volumes and the JS matrix run instead on the
compiled kernels of ``cpu_kernels`` (one pass a slice, on every core), over the same layouts; these numpy
passes stay the reference they are tested against, and what runs without numba and for orthographic
visibility volumes. The kernels load once a process, on a thread of their own, when the first backend is
made; opening a volume lays out its three axes on another.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import threading
from collections import OrderedDict, deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..core.backend import ViewSummary, VisibilityBackend, VolumeFields
from ..core.visibility import Eye, PerspectiveGeometry, block_shape, perspective_geometry, sweep_geometry

# The smallest float32 normal: log2 of a zero u stays finite and u log u stays 0.
_TINY = np.float32(np.finfo(np.float32).tiny)
# Visibility below about 1e-30 is flushed to 0 every few steps: behind opaque matter it would otherwise
# sink through the float32 subnormals, on which arithmetic is some 50 times slower. Adding and taking away
# this constant does it in two passes: it rounds every value to a multiple of 2^-99 (1.6e-30), and
# changes none above 3e-16.
FLUSH = np.float32(2.0**-76)
FLUSH_EVERY = 4  # steps between flushes: in between, a few steps of attenuation stay clear of the subnormals

# Most views stacked in one sweep, and most values in one of its arrays: beyond, the batch's working
# arrays leave a core's L2 cache (8 views of 128^2 slices, 2 of 256^2).
MAX_BATCH = 8
BATCH_VALUES = 140_000
AHEAD = 16  # slices per run of transmittance computed ahead of a lone view's sweep
AHEAD_BELOW_SHARED = 3  # views per transmittance under which it is computed ahead (on the bench: 12% faster)
ROW_CHUNK = 4  # rows per matrix of the lerp between rows (4: the fewest multiplications that BLAS still runs fast)
COMPILED_BATCH = 16  # most views of one compiled sweep (their slices, 3 per view, stay in the cores' caches)
# Permuted copies of the fields kept for other sweep axes while they fit in this many bytes.
LAYOUT_CACHE_BYTES = 1 << 30


@dataclass(frozen=True)
class _View:
    """One view's walk of the grid, rounded as every backend rounds it (``gpu.common.view_parameters``)."""

    axis: int
    reverse: bool
    floor: tuple[int, int]  # integer part of the look-back offset along the slice's two axes, in -1..1
    weight: tuple[np.float32, np.float32]  # its fractional part: the lerp weights
    exponent: np.float32  # step / reference length, for the transmittance (1 - a)^exponent

    @classmethod
    def of(cls, direction, spacing) -> _View:
        geometry = sweep_geometry(direction, spacing)
        (o1, o2) = geometry.offset
        f1, f2 = math.floor(o1), math.floor(o2)
        weight = (np.float32(o1 - f1), np.float32(o2 - f2))
        return cls(geometry.axis, geometry.reverse, (f1, f2), weight, np.float32(geometry.exponent))

    @property
    def key(self) -> tuple[int, bool, float]:
        return self.axis, self.reverse, float(self.exponent)


class _AxisLayout:
    """The volume's fields permuted so that slices along one axis are contiguous, rows padded to ``width``.

    A slice is n1 rows of ``width`` values: n2 voxels, then padding (log transmittance 0, 1/W 0) that
    holds the lerps' frame and fills the last block of the row. Kept voxels of a slice are stored densely
    (the slice of 1/W) when they are many, or as flat indices when they are few, whichever reads less.
    """

    SPARSE_BELOW = 0.3  # fraction of a slice kept under which gathering beats a dense pass

    def __init__(self, log_transmit, inverse_weight, axis: int, block: int, samples=None, atoms=None, whole=False):
        """``atoms``: the flat C-order indices of the blocks summaries report (None: all); ``whole``: keep 1/W
        padded whole, for the compiled sweep."""
        self.axis, self.block = axis, block
        count, n1, n2 = (log_transmit.shape[axis], *(log_transmit.shape[a] for a in range(3) if a != axis))
        self.layer_shape = block_shape((count, n1, n2), block)
        self.width = self.layer_shape[2] * block + 2
        self.slice_shape = (n1, n2)
        self.log_transmit = self._padded(log_transmit)
        self.samples = self._sample_slices(samples, inverse_weight, log_transmit.shape)
        self._place_atoms(atoms, log_transmit.shape)
        self.dense: list[np.ndarray | None] = [None] * count
        self.sparse: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * count
        if inverse_weight is None:
            self.inverse = None
            return
        inverse = self._padded(inverse_weight)
        self.inverse = inverse if whole else None
        rows, cols = np.divmod(np.arange(n1 * self.width), self.width)
        local_atom = (rows // block) * self.layer_shape[2] + cols // block
        for s in range(count):
            flat = inverse[s].reshape(-1)
            kept = np.count_nonzero(flat)
            if kept >= self.SPARSE_BELOW * n1 * n2:
                self.dense[s] = flat
            elif kept:
                index = np.flatnonzero(flat)
                self.sparse[s] = (index, flat[index], local_atom[index])

    @property
    def nbytes(self) -> int:
        """Bytes held: the padded fields (1/W whole while a slice of it is dense) and the sparse slices' lists."""
        dense = self.log_transmit.nbytes if self.inverse is not None or any(d is not None for d in self.dense) else 0
        sparse = sum(sum(part.nbytes for part in kept) for kept in self.sparse if kept is not None)
        atoms = self.atom_index.nbytes + sum(a.nbytes for a in self.atom_arrays)
        return self.log_transmit.nbytes + dense + sparse + atoms

    @property
    def one_atom(self) -> bool:
        """One atom for the whole volume (views scored without a JS matrix): no sums per block."""
        return self.layer_shape == (1, 1, 1)

    @property
    def no_samples(self) -> tuple:
        """``sample_arrays`` of no samples."""
        none = np.zeros(0, np.intp)
        return none, none, np.zeros(0, np.float32), np.zeros(len(self.log_transmit) + 1, np.intp)

    @property
    def no_atoms(self) -> tuple:
        """``atom_arrays`` of no atoms."""
        none = np.zeros(0, np.intp)
        return none, none, none, np.zeros(self.layer_shape[0] + 1, np.intp)

    def _padded(self, field: np.ndarray) -> np.ndarray:
        n1, n2 = self.slice_shape
        out = np.zeros((field.shape[self.axis], n1, self.width), dtype=np.float32)
        if self.axis < 2:
            out[:, :, :n2] = np.moveaxis(field, self.axis, 0)
        else:  # NOTE: one 2D transpose per x: a whole 3D one reads z-strided and runs 5-8 times slower
            for i in range(n1):
                out[:, i, :n2] = field[i].T
        return out

    def _place_atoms(self, atoms, shape) -> None:
        """Where the blocks summaries report lie in this layout: ``atom_index``, each one's flat index in the
        layout's blocks (layers, b1 * b2); ``atom_arrays``, for the compiled sweep, their block row and column
        sorted by layer, each one's place among ``atoms``, and the bounds of each layer's run."""
        grid = block_shape(shape, self.block)
        atoms = np.arange(math.prod(grid)) if atoms is None else np.asarray(atoms, dtype=np.intp)
        coords = np.unravel_index(atoms, grid)
        layer = coords[self.axis]
        row, column = (coords[a] for a in range(3) if a != self.axis)
        layers, b1, b2 = self.layer_shape
        self.atom_index = (layer * b1 + row) * b2 + column
        order = np.argsort(layer, kind="stable")
        bounds = np.searchsorted(layer[order], np.arange(layers + 1))
        self.atom_arrays = tuple(a.astype(np.intp) for a in (row[order], column[order], order, bounds))

    def _sample_slices(self, samples, inverse_weight, shape) -> list[tuple[np.ndarray, slice, np.ndarray] | None]:
        """Per slice: (flat index in the padded slice, its range in ``sample_order``, 1/W) of the sampled voxels.

        ``sample_order`` sorts the samples by slice, so that each slice's fill a contiguous range. The same, whole,
        in ``sample_arrays``: (row, column, 1/W, bounds of each slice's range).
        """
        self.sample_arrays = self.no_samples
        if samples is None or inverse_weight is None:
            return []
        coords = np.unravel_index(samples, shape)
        first, second = (coords[a] for a in range(3) if a != self.axis)
        self.sample_order = np.argsort(coords[self.axis], kind="stable")
        in_slice = (first * self.width + second)[self.sample_order].astype(np.intp)
        weights = inverse_weight.ravel()[samples[self.sample_order]]
        bounds = np.searchsorted(coords[self.axis][self.sample_order], np.arange(shape[self.axis] + 1))
        rows, columns = (c[self.sample_order].astype(np.intp) for c in (first, second))
        self.sample_arrays = (rows, columns, weights.astype(np.float32), bounds.astype(np.intp))
        return [
            (in_slice[lo:hi], slice(lo, hi), weights[lo:hi]) if hi > lo else None
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
        ]


def _sweep(
    layout: _AxisLayout, views: list[_View], ahead: bool = False
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Yield (slice index, visibility (views, n1 * width) of that slice, scratch) front to back, for views
    of one axis and side. Only the first n2 values of each row of ``width`` are voxels. ``ahead``: the
    transmittance is computed on a second thread (``_transmittances``).

    The yielded arrays are reused: consume them before the next step. ``scratch``, of the visibility's
    shape, is free for the consumer to write (it is the lerps' buffer: one array fewer in the cache).
    """
    log_transmit, width = layout.log_transmit, layout.width
    count, n1, _ = log_transmit.shape
    n2, size, batch = layout.slice_shape[1], n1 * width, len(views)
    chunks = -(-n1 // ROW_CHUNK)
    # Each view's previous slice (visibility * transmittance) framed by ones, one row above and below and
    # the row padding beside it. NOTE: the slice of a view with look-back offset (f1, f2) starts f1 rows
    # and f2 columns before the frame's centre, so that every view's look-back reads the same window.
    framed = np.ones((batch, (chunks * ROW_CHUNK + 3) * width), dtype=np.float32)
    starts = [(1 - f1) * width + (1 - f2) for f1, f2 in (v.floor for v in views)]
    interiors = [framed[b, start : start + size] for b, start in enumerate(starts)]
    # The lerp between rows, as a product: each run of ROW_CHUNK rows is a (ROW_CHUNK, ROW_CHUNK + 1) matrix
    # of the two weights times the ROW_CHUNK + 1 rows under it (one BLAS call per run, no temporaries).
    # NOTE: the runs overlap by a row: the strided view is read-only.
    runs = np.lib.stride_tricks.as_strided(
        framed[:, width:], shape=(batch, chunks, ROW_CHUNK + 1, width),
        strides=(framed.strides[0], ROW_CHUNK * width * 4, width * 4, 4), writeable=False,
    )  # fmt: skip
    lerp_rows = np.zeros((batch, 1, ROW_CHUNK, ROW_CHUNK + 1), dtype=np.float32)
    diagonal = np.arange(ROW_CHUNK)
    lerp_rows[:, 0, diagonal, diagonal] = [[1 - v.weight[0]] for v in views]
    lerp_rows[:, 0, diagonal, diagonal + 1] = [[v.weight[0]] for v in views]
    rows = np.empty((batch, chunks * ROW_CHUNK * width), dtype=np.float32)
    row_runs = rows.reshape(batch, chunks, ROW_CHUNK, width)
    w2 = np.array([v.weight[1] for v in views], dtype=np.float32)[:, None]
    exponents, which = np.unique(np.array([v.exponent for v in views], dtype=np.float32), return_inverse=True)
    visibility = np.ones((batch, size), dtype=np.float32)
    grid = visibility.reshape(batch, n1, width)
    order = range(count - 1, -1, -1) if views[0].reverse else range(count)
    transmittances = _transmittances(log_transmit, exponents, order, ahead)
    for step, (index, transmit) in enumerate(zip(order, transmittances, strict=True)):
        if step:
            np.matmul(lerp_rows, runs, out=row_runs)
            _lerp(rows[:, 1 : size - 1], rows[:, 2:size], w2, visibility[:, : size - 2])
            # The two padding columns next to a row's voxels take in a voxel through the lerp: back to 1.
            grid[:, :, n2] = grid[:, :, width - 1] = 1.0
        yield index, visibility, rows[:, :size]
        if step + 1 < count:
            for b, interior in enumerate(interiors):
                np.multiply(visibility[b], transmit[which[b]], out=interior)
            if step % FLUSH_EVERY == 0:
                framed += FLUSH
                framed -= FLUSH


def _transmittances(log_transmit, exponents, order: range, ahead: bool) -> Iterator[np.ndarray]:
    """The transmittance (1 - a)^exponent = exp(exponent log(1 - a)), (exponents, n1 * width), of each slice
    in ``order`` (``order.step`` is 1 or -1); the yielded arrays are reused: consume each before the next.

    ``ahead``: runs of ``AHEAD`` slices at a time, on a second thread two runs ahead of the sweep. For one
    view alone, whose transmittance no other view shares, the exp is a third of its arithmetic.
    """
    size = log_transmit[0].size
    if not ahead:
        out = np.empty((len(exponents), size), dtype=np.float32)
        for index in order:
            for exponent, row in zip(exponents, out, strict=True):
                np.exp(np.multiply(log_transmit[index].reshape(-1), exponent, out=row), out=row)
            yield out
        return
    runs = [order[i : i + AHEAD] for i in range(0, len(order), AHEAD)]

    def compute(run: range) -> np.ndarray:
        low = min(run[0], run[-1])
        logs = log_transmit[low : low + len(run)].reshape(1, len(run), size)
        out = np.multiply(logs, np.asarray(exponents, dtype=np.float32)[:, None, None])
        return np.exp(out, out=out)[:, :: order.step]

    with ThreadPoolExecutor(1) as pool:
        pending = deque(pool.submit(compute, run) for run in runs[:2])
        for i in range(len(runs)):
            done = pending.popleft().result()
            if i + 2 < len(runs):
                pending.append(pool.submit(compute, runs[i + 2]))
            for k in range(done.shape[1]):
                yield done[:, k]


def _perspective_sweep(layout: _AxisLayout, view: PerspectiveGeometry) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """As ``_sweep``, for one perspective view: each voxel looks back toward the camera's position.

    The look-back offset along each of the slice's two axes depends only on that axis' index (and the
    slice), so the bilinear look-back is two 1-D gathers of the framed previous slice: whole rows, then
    columns of those. The step length, and so the transmittance's exponent, varies per voxel.
    """
    log_transmit, width = layout.log_transmit, layout.width
    count, n1, _ = log_transmit.shape
    n2 = layout.slice_shape[1]
    framed = np.ones((n1 + 2, n2 + 2), dtype=np.float32)  # the previous slice framed by ones (outside: visible)
    interior = framed[1:-1, 1:-1]
    low, high = np.empty((n1, n2 + 2), dtype=np.float32), np.empty((n1, n2 + 2), dtype=np.float32)
    left, right = np.empty((n1, n2), dtype=np.float32), np.empty((n1, n2), dtype=np.float32)
    transmit = np.empty((n1, n2), dtype=np.float32)
    visibility = np.ones((1, n1 * width), dtype=np.float32)
    grid = visibility.reshape(n1, width)[:, :n2]
    scratch = np.empty_like(visibility)
    order = range(count - 1, -1, -1) if view.reverse else range(count)
    for step, index in enumerate(order):
        o1, o2 = view.offsets(index, n1, n2)
        if step:
            rows, w1 = _lerp_points(o1)
            columns, w2 = _lerp_points(o2)
            np.take(framed, rows, axis=0, out=low)
            np.take(framed, rows + 1, axis=0, out=high)
            _lerp(low, high, w1[:, None], out=high)
            np.take(high, columns, axis=1, out=left)
            np.take(high, columns + 1, axis=1, out=right)
            np.subtract(right, left, out=right)
            right *= w2
            np.add(right, left, out=grid)
        yield index, visibility, scratch
        if step + 1 < count:
            np.multiply(log_transmit[index][:, :n2], view.exponents(o1, o2), out=transmit)
            np.exp(transmit, out=transmit)
            np.multiply(grid, transmit, out=interior)
            if step % FLUSH_EVERY == 0:
                framed += FLUSH
                framed -= FLUSH


def _lerp_points(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the look-back of each voxel of a row reads the framed previous slice: (lower index, weight float32).

    Points beyond the frame are pulled onto it, where every value is 1 (visible), as outside the slice.
    """
    n = len(offsets)
    at = np.clip(np.arange(n) + offsets + 1.0, 0.0, n + 1.0)
    lower = np.minimum(np.floor(at), n).astype(np.intp)
    return lower, (at - lower).astype(np.float32)


def _lerp(a: np.ndarray, b: np.ndarray, weight: np.ndarray, out: np.ndarray) -> None:
    """out = a + weight * (b - a), without temporaries (``weight`` broadcasts per view)."""
    np.subtract(b, a, out=out)
    out *= weight
    out += a


class _Reduction:
    """The sums of a batch's summaries, taken slice by slice: sigma, u log2 u, block masses, sampled voxels.

    Dense slices add u into one buffer per layer of blocks, reduced to blocks once per layer by adding
    strided views (numpy's reductions over short axes are several times slower).
    """

    def __init__(self, layout: _AxisLayout, views: int, samples: int | None):
        self.layout, self.views = layout, views
        n1, width = layout.log_transmit.shape[1:]
        layers, b1, b2 = layout.layer_shape
        self.mass = np.zeros((views, layers, b1 * b2), dtype=np.float32)
        self.sigma = np.zeros(views)
        self.u_log_u = np.zeros(views)
        self.sample_mass = None if samples is None else np.zeros((views, samples))
        self.layer: int | None = None
        self.logs = np.empty((views, n1 * width, 1), dtype=np.float32)
        self.ones = np.ones((n1 * width, 1), dtype=np.float32)
        blocks = layout.block > 1 and not layout.one_atom
        self.layer_u = np.zeros((views, b1 * layout.block, width), dtype=np.float32) if blocks else None

    def add(self, index: int, visibility: np.ndarray, scratch: np.ndarray) -> None:
        """Take the visibility (views, n1 * width) of slice ``index``; ``scratch`` (same shape) is free to use."""
        layout, views = self.layout, self.views
        if self.sample_mass is not None and layout.samples[index] is not None:
            where, into, inverse = layout.samples[index]
            np.multiply(np.take(visibility, where, axis=1), inverse, out=self.sample_mass[:, into])
        dense, sparse = layout.dense[index], layout.sparse[index]
        if dense is not None:
            u = np.multiply(visibility, dense, out=scratch)
            if not layout.one_atom:
                self._add_layer(index, u)
            logs = np.log2(np.maximum(u, _TINY, out=self.logs[:, :, 0]), out=self.logs[:, :, 0])
            u, logs = u[:, None, :], self.logs
        elif sparse is not None:
            kept, inverse, atom = sparse
            u = visibility[:, kept]
            u *= inverse
            if not layout.one_atom:
                cells = self.mass.shape[2]
                where = (atom + cells * np.arange(views)[:, None]).ravel()
                masses = np.bincount(where, u.ravel(), views * cells).reshape(views, cells)
                self.mass[:, index // layout.block] += masses
            logs = np.log2(np.maximum(u, _TINY))
            u, logs = u[:, None, :], logs[:, :, None]
        else:
            return
        # NOTE: matmul sums in float32 within a slice (as BLAS does), and the slices add up in float64.
        self.sigma += np.matmul(u, self.ones[: u.shape[2]]).ravel()
        self.u_log_u += np.matmul(u, logs).ravel()

    def _add_layer(self, index: int, u: np.ndarray) -> None:
        if self.layout.block == 1:  # a block is a voxel: the slice's u are its masses
            n1, n2 = self.layout.slice_shape
            self.mass.reshape(self.views, -1, n1, n2)[:, index] = u.reshape(self.views, n1, -1)[:, :, :n2]
            return
        layer = index // self.layout.block
        if self.layer is not None and layer != self.layer:
            self._flush()
        self.layer = layer
        flat = self.layer_u.reshape(self.views, -1)
        flat[:, : u.shape[1]] += u

    def _flush(self) -> None:
        """Reduce the buffered layer to its blocks."""
        views, b, (_, b1, b2) = self.views, self.layout.block, self.layout.layer_shape
        cells = self.layer_u.reshape(views, b1, b, -1)
        rows = cells[:, :, 0].copy()
        for k in range(1, b):
            rows += cells[:, :, k]
        cells = rows[:, :, : b2 * b].reshape(views, b1, b2, b)
        blocks = cells[..., 0].copy()
        for k in range(1, b):
            blocks += cells[..., k]
        self.mass[:, self.layer] += blocks.reshape(views, -1)
        self.layer_u.fill(0)

    def summaries(self) -> list[ViewSummary]:
        if self.layer is not None:
            self._flush()
            self.layer = None
        atom_mass = self.mass.reshape(self.views, -1)[:, self.layout.atom_index]
        return view_summaries(self.layout, self.sigma, self.u_log_u, atom_mass, self.sample_mass)


def view_summaries(layout: _AxisLayout, sigma, u_log_u, atom_mass, sample_mass) -> list[ViewSummary]:
    """A batch's summaries from its sums: ``atom_mass`` (views, atoms asked for), ``sample_mass`` (views, samples,
    in the layout's ``sample_order``; None: no samples)."""
    if layout.one_atom:  # its mass is sigma
        atom_mass[:, 0] = sigma
    out = []
    for v in range(len(sigma)):
        samples = None
        if sample_mass is not None:
            samples = np.empty(sample_mass.shape[1])
            samples[layout.sample_order] = sample_mass[v]
        out.append(ViewSummary(float(sigma[v]), float(u_log_u[v]), atom_mass[v], samples))
    return out


def compiled_kernels():
    """``cpu_kernels`` where numba is installed and loads, else None (then the numpy passes run)."""
    return _kernels_and_why()[0]


def _kernels_and_why():
    """(``cpu_kernels`` or None, why not), found once a process, whichever thread asks first.

    NOTE: the kernels also load on a thread of their own (``load_kernels_in_background``): a second import of
    a module that failed in another thread at the same moment says "cannot import name", not why.
    """
    with _KERNELS_LOCK:
        return _loaded_kernels()


_KERNELS_LOCK = threading.Lock()


@functools.cache
def _loaded_kernels():
    """``_kernels_and_why`` itself. The environment variable ``VIEWSEL_COMPILED=0`` turns them off."""
    if os.environ.get("VIEWSEL_COMPILED", "1") == "0":
        return None, "VIEWSEL_COMPILED=0"
    try:
        from . import cpu_kernels
    except Exception as error:  # noqa: BLE001 - whatever numba raises (a numpy it refuses, no cache folder)
        said = " ".join(str(error).split())[:400] or type(error).__name__
        if isinstance(error, ModuleNotFoundError) and error.name in ("numba", "llvmlite"):
            return None, f"no numba: {said}"
        return None, f"{KERNELS_DID_NOT_LOAD}: {said}"
    return cpu_kernels, None


KERNELS_DID_NOT_LOAD = "the compiled kernels did not load"


def _load_failure() -> str | None:
    """Why numba is here but its kernels did not load, for the Result's notes; None where they did, or where
    there is no numba (nothing failed) or VIEWSEL_COMPILED=0."""
    why = _kernels_and_why()[1]
    return why if why is not None and why.startswith(KERNELS_DID_NOT_LOAD) else None


_DONE = Future()
_DONE.set_result(None)
_LOADING: list[Future] = []
_LOADING_LOCK = threading.Lock()


def load_kernels_in_background() -> Future:
    """Start loading the compiled kernels (numba, and each kernel from its cache) on a thread of their own, once
    a process; the future is done when they are loaded (or are not to be had). The first score after a
    volume is opened then finds them loaded, and a run's reading and preparing overlap numba's start."""
    with _LOADING_LOCK:
        if not _LOADING:
            _LOADING.append(Future())
            threading.Thread(target=_load_kernels, args=(_LOADING[0],), name="viewsel kernels", daemon=True).start()
        return _LOADING[0]


def _load_kernels(done: Future) -> None:
    """Import the kernels and run each once on a small volume, on the paths (and so the types) a run takes."""
    try:
        if compiled_kernels() is not None:
            from ..core.progress import run

            opacity = np.linspace(0.0, 0.5, 8 * 9 * 10, dtype=np.float32).reshape(8, 9, 10)
            with NumpyBackend(threads=2, ahead=False) as backend:
                backend.open(VolumeFields(opacity, inverse_weight=np.ones_like(opacity), block=2, samples=np.arange(4)))
                summaries = [backend.summary((0.3, 0.2, 0.9)), backend.summary(Eye((0.3, 0.2, 0.9), 40.0))]
                eye = Eye((0.9, 0.2, 0.3), 30.0)  # swept along x: slices of 9 rows
                backend.summary_in_frame(eye, np.tile([0, 5], (8, 9, 1)))
                backend.visibility(eye)
                run(backend.js_matrix_steps(np.array([s.atom_mass for s in summaries], dtype=np.float32)))
    except Exception:  # noqa: BLE001, S110 - a kernel that fails fails again where it is used, and says so there
        pass
    done.set_result(None)


class _Layouts:
    """A backend's ``_AxisLayout`` per axis: built on first use, or ahead on a thread of their own (``lay_out_ahead``)
    while they fit in ``LAYOUT_CACHE_BYTES``; the least recently used dropped when another would not fit."""

    def __init__(self, backend: NumpyBackend | None):
        self.backend, self.closed = backend, False
        self.built: OrderedDict[int, _AxisLayout] = OrderedDict()
        self.building: dict[int, Future] = {}
        self.lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.built)

    def get(self, axis: int) -> _AxisLayout:
        with self.lock:
            if axis in self.built:
                self.built.move_to_end(axis)
                return self.built[axis]
            pending, mine = self.building.get(axis), axis not in self.building
            if mine:
                pending = self.building[axis] = Future()
        if not mine:
            return pending.result()
        try:
            layout = self._build(axis)
        except BaseException as error:
            with self.lock:
                del self.building[axis]
            pending.set_exception(error)
            raise
        pending.set_result(layout)
        return layout

    def _build(self, axis: int) -> _AxisLayout:
        b = self.backend
        layout = _AxisLayout(b._log_transmit, b._inverse, axis, b.block, b._samples, b._atoms, b.kernels is not None)
        with self.lock:
            while self.built and sum(k.nbytes for k in self.built.values()) + layout.nbytes > LAYOUT_CACHE_BYTES:
                self.built.popitem(last=False)
            self.built[axis] = layout
            del self.building[axis]
        return layout

    def lay_out_ahead(self) -> Future:
        """Build the three layouts on a thread, each while it fits beside those built (a volume opened to be scored
        view by view: the first view finds its axis laid out, or being laid out); the future is done when the
        thread is."""
        done = Future()
        threading.Thread(target=self._ahead, args=(done,), name="viewsel layouts", daemon=True).start()
        return done

    def _ahead(self, done: Future) -> None:
        try:
            self._build_ahead()
        finally:
            done.set_result(None)

    def _build_ahead(self) -> None:
        if self.backend.compiled:
            load_kernels_in_background().result()  # NOTE: whether the layout keeps 1/W whole depends on them
        for axis in range(3):
            with self.lock:
                held = sum(k.nbytes for k in self.built.values())
                if (
                    self.closed
                    or axis in self.built
                    or axis in self.building
                    or held + self._bytes(axis) > LAYOUT_CACHE_BYTES
                ):
                    continue
            try:
                self.get(axis)
            except Exception:  # noqa: BLE001, S110 - built again on first use, where the error is raised
                return

    def _bytes(self, axis: int) -> int:
        """About the bytes of the layout of ``axis``: two padded fields."""
        shape = self.backend.shape
        n1, n2 = (shape[a] for a in range(3) if a != axis)
        return 2 * 4 * shape[axis] * n1 * (n2 + 2 + self.backend.block)

    def close(self) -> None:
        with self.lock:
            self.closed = True
            self.built.clear()


def _cores_free(threads: int) -> bool:
    """Whether the machine's load (the last minute's average) leaves a core free beside one view's sweep: a view's
    rows split between cores run in rounds, each waiting for the slower part, so where other work holds the
    cores the split is slower than one core (on the bench's shared 2-core machine, 12 ms against 8 at 128^3)."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average here (Windows): as on an idle machine
        return True
    return load < max(1, min(threads, os.cpu_count() or 1) - 1)


class NumpyBackend(VisibilityBackend):
    """CPU reference; also the fallback when no GPU backend can start.

    Summaries, perspective visibility volumes and the JS matrix run on the compiled kernels of ``cpu_kernels``
    where numba is installed (``compiled``), on numpy's passes otherwise; orthographic visibility volumes always
    on numpy's.
    """

    name = "numpy"
    supports_samples = True  # reports u at single voxels (``samples``) beside the block sums
    supports_perspective = True

    def __init__(self, threads: int | None = None, compiled: bool = True, ahead: bool = True):
        """``ahead``: lay out a volume's three axes on a thread as it is opened (else each on first use)."""
        self.threads = max(1, threads or os.cpu_count() or 1)  # 1: no second thread for the transmittance
        self.compiled, self.ahead = compiled, ahead
        self.failure = _load_failure() if compiled else None  # the Result notes it
        self._layouts = _Layouts(None)
        if compiled:
            load_kernels_in_background()

    @property
    def kernels(self):
        """The compiled kernels this backend runs, or None."""
        return compiled_kernels() if self.compiled else None

    @property
    def renderer(self) -> str:
        kernels, why = _kernels_and_why()
        if not self.compiled:
            return "numpy's passes" + (f" ({self.failure})" if self.failure else "")
        return f"compiled kernels, {kernels.VERSION}" if kernels else f"numpy's passes ({why})"

    def _kernels_failed(self, error: Exception) -> None:
        """Turn the kernels off for the rest of the run, and say so in the Result (``failure``)."""
        self.compiled = False
        self.failure = f"the compiled kernels failed ({' '.join(str(error).split())[:160] or type(error).__name__})"

    def open(self, fields: VolumeFields) -> None:
        self.shape = fields.shape
        self.spacing = fields.spacing
        self.block = fields.block
        self._samples = None if fields.samples is None else np.asarray(fields.samples, dtype=np.int64)
        self._atoms = fields.atoms
        with np.errstate(divide="ignore"):
            self._log_transmit = np.log1p(-np.clip(fields.opacity, 0.0, 1.0, dtype=np.float32))
        inverse = fields.inverse_weight
        self._inverse = None if inverse is None else np.asarray(inverse, dtype=np.float32)
        self._layouts.close()
        self._layouts = _Layouts(self)
        # done when the kernels are loaded and the layouts built
        self.laid_out = self._layouts.lay_out_ahead() if self.ahead else _DONE

    def close(self) -> None:
        self._layouts.close()
        self._layouts = _Layouts(None)
        self._log_transmit = None
        self._inverse = None
        self._samples = None
        self._atoms = None

    @staticmethod
    def host_bytes(shape: tuple[int, int, int]) -> int:
        """The per-axis copies of log transmittance and 1/W (float32, rows padded: 8 bytes a voxel): of three
        axes, or of the axis swept and the next where three would not fit ``LAYOUT_CACHE_BYTES``."""
        per_axis = 8 * math.prod(shape)
        return (3 if 3 * per_axis <= LAYOUT_CACHE_BYTES else 2) * per_axis

    def _layout(self, axis: int) -> _AxisLayout:
        return self._layouts.get(axis)

    def _slice_values(self, axis: int) -> int:
        """Values in one view's padded slice across ``axis`` (as ``_AxisLayout`` pads it)."""
        n1, n2 = (self.shape[a] for a in range(3) if a != axis)
        return n1 * (block_shape((1, 1, n2), self.block)[2] * self.block + 2)

    def sweep_order(self, directions) -> np.ndarray:
        """One axis at a time, views of one side and step length next to each other: ``summaries`` stacks them."""
        views = [self._view(d) for d in directions]
        keys = [(v.axis, v.reverse, math.inf) if isinstance(v, PerspectiveGeometry) else v.key for v in views]
        return np.array(sorted(range(len(keys)), key=lambda i: keys[i]), dtype=np.intp)

    def _view(self, direction) -> _View | PerspectiveGeometry:
        """An orthographic view of a direction, or a perspective one of an ``Eye``."""
        if isinstance(direction, Eye):
            return perspective_geometry(direction, self.shape, self.spacing)
        return _View.of(np.asarray(direction, dtype=np.float64), self.spacing)

    def _sweep(self, views: list, ahead: bool = False):
        """The layout and the slice-by-slice sweep of a batch of orthographic views, or of one perspective view."""
        layout = self._layout(views[0].axis)
        if isinstance(views[0], PerspectiveGeometry):
            return layout, _perspective_sweep(layout, views[0])
        return layout, _sweep(layout, views, ahead)

    def visibility(self, direction) -> np.ndarray:
        view = self._view(direction)
        if self.kernels is not None and isinstance(view, PerspectiveGeometry) and self._inverse is not None:
            layout = self._layout(view.axis)
            seen = np.empty((layout.log_transmit.shape[0], *layout.slice_shape), dtype=np.float32)
            try:
                self._compiled_perspective(view, None, seen=seen)
                return np.moveaxis(seen, 0, view.axis)
            except Exception as error:  # noqa: BLE001 - as in ``_summaries``
                self._kernels_failed(error)
        layout, sweep = self._sweep([view], ahead=self.threads > 1)
        n1, n2 = layout.slice_shape
        out = np.empty((layout.log_transmit.shape[0], n1, n2), dtype=np.float32)
        for index, slice_visibility, _ in sweep:
            out[index] = slice_visibility[0].reshape(n1, -1)[:, :n2]
        return np.moveaxis(out, 0, view.axis)

    def summary(self, direction) -> ViewSummary:
        return self._summaries([self._view(direction)], ahead=self.threads > 1)[0]

    def _summaries(self, views: list, ahead: bool = False) -> list[ViewSummary]:
        """The summaries of a batch of orthographic views sharing axis and side, or of one perspective view
        (``ahead``: see ``_transmittances``)."""
        if self._inverse is None:
            raise RuntimeError("open() the backend with inverse_weight to get summaries")
        samples = None if self._samples is None else len(self._samples)
        if self.kernels is not None:
            try:
                if isinstance(views[0], _View):
                    return self._compiled_summaries(views, samples)
                return [self._compiled_perspective(views[0], samples)[0]]
            except Exception as error:  # noqa: BLE001 - numba's own errors: numpy's passes still work
                self._kernels_failed(error)
        layout, sweep = self._sweep(views, ahead)
        reduction = _Reduction(layout, len(views), samples)
        for index, visibility, scratch in sweep:
            reduction.add(index, visibility, scratch)
        return reduction.summaries()

    def _compiled_summaries(self, views: list[_View], samples: int | None) -> list[ViewSummary]:
        """``_summaries`` of orthographic views of one axis and side, in one call of ``cpu_kernels.sweep``."""
        kernels, layout, count = self.kernels, self._layout(views[0].axis), len(views)
        sums = (np.zeros((count, len(layout.atom_index)), dtype=np.float32), np.zeros(count), np.zeros(count))
        sample_mass = np.zeros((count, samples or 0))
        kernels.sweep(
            layout.log_transmit, layout.inverse, layout.slice_shape[1], views[0].reverse, layout.block,
            np.array([v.floor for v in views], dtype=np.intp), np.array([v.weight for v in views], dtype=np.float32),
            np.array([v.exponent for v in views], dtype=np.float32), layout.sample_arrays, layout.atom_arrays,
            *sums, sample_mass, self.threads,
        )  # fmt: skip
        return view_summaries(layout, sums[1], sums[2], sums[0], sample_mass if samples is not None else None)

    def _side_by_side(self, views: list[PerspectiveGeometry]) -> list[ViewSummary]:
        """The summaries of a few perspective views on the compiled kernels, one view a core (a lone view splits its
        rows between the cores, which is slower than a view each: ``cpu_kernels._row_parts``)."""
        if len(views) < 2 or self._inverse is None:
            return [s for view in views for s in self._summaries([view])]
        samples = None if self._samples is None else len(self._samples)
        found = [None] * len(views)

        def one(k: int) -> None:
            found[k] = self._compiled_perspective(views[k], samples, threads=1)[0]

        try:
            self.kernels._on_cores(one, list(range(len(views))))
            return found
        except Exception as error:  # noqa: BLE001 - as in ``_summaries``
            self._kernels_failed(error)
            return [s for view in views for s in self._summaries([view])]

    def summary_in_frame(self, eye: Eye, columns: np.ndarray) -> tuple[ViewSummary, int] | None:
        """(the sums over the voxels in a camera's frame, the kept voxels there) of a perspective view, on the
        compiled kernels; None without them. ``columns`` (slices, rows, 2): the frame's columns [lo, hi) of each
        row of the slices across the view's sweep axis (``core.scoring.frame_columns``). Its atom masses are
        not summed."""
        if self.kernels is None or self._inverse is None:
            return None
        view = self._view(eye)
        layout = self._layout(view.axis)
        if columns.shape != (layout.log_transmit.shape[0], layout.slice_shape[0], 2):
            raise ValueError(f"a frame's columns for slices across axis {view.axis} are {columns.shape}")
        try:
            return self._compiled_perspective(view, None, frame=np.ascontiguousarray(columns, np.intp))
        except Exception as error:  # noqa: BLE001 - as in ``_summaries``
            self._kernels_failed(error)
            return None

    def _compiled_perspective(self, view: PerspectiveGeometry, samples: int | None, frame=None, seen=None,
                              threads: int | None = None):  # fmt: skip
        """(the summary, the kept voxels in ``frame``) of one perspective view on ``cpu_kernels.perspective_sweep``
        (on ``threads`` cores; by default the backend's while a core is free, else one); ``frame``: see there;
        ``seen``: the view's visibility goes there (count, n1, n2), in the layout's order."""
        if threads is None:
            threads = self.threads if _cores_free(self.threads) else 1
        kernels, layout = self.kernels, self._layout(view.axis)
        atom_mass = np.zeros((1, len(layout.atom_index)), dtype=np.float32)
        sums, sample_mass = np.zeros(3), np.zeros((1, samples or 0))
        eye = np.array([view.eye[view.axis], *(view.eye[a] for a in view.others)])
        framed = frame is not None  # the masses of a part of the view are not asked for
        picked = layout.no_samples if framed or samples is None else layout.sample_arrays
        atoms = layout.no_atoms if framed or layout.one_atom else layout.atom_arrays
        kernels.perspective_sweep(
            layout.log_transmit, layout.inverse, layout.slice_shape[1], view.reverse, layout.block, eye,
            view.exponent, np.array(view.ratio), frame, picked, atoms, atom_mass[0], sums, sample_mass[0], seen,
            threads,
        )  # fmt: skip
        summaries = view_summaries(layout, sums[:1], sums[1:2], atom_mass, sample_mass if samples is not None else None)
        return summaries[0], int(sums[2])

    def js_matrix_steps(self, probabilities: np.ndarray):
        kernels = self.kernels
        if kernels is not None:
            try:
                return (yield from kernels.js_matrix_steps(probabilities, self.threads))
            except Exception as error:  # noqa: BLE001 - as in ``_summaries``
                self._kernels_failed(error)
        return (yield from super().js_matrix_steps(probabilities))

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        # NOTE: one batch after another. Two at once, on two threads, ran 10-25% slower on the 2-core machine
        # of the bench: their many calls of a few hundred kB contend for the GIL more than they gain. A second
        # thread computes the transmittance ahead instead, where a batch shares it little.
        views = [self._view(d) for d in directions]
        for perspective, run in itertools.groupby(views, key=lambda v: isinstance(v, PerspectiveGeometry)):
            if perspective:  # each alone: no two share their look-backs
                run = list(run)
                if self.kernels is not None and self.threads > 1:
                    for start in range(0, len(run), self.threads):
                        yield from self._side_by_side(run[start : start + self.threads])
                    continue
                for view in run:
                    yield from self._summaries([view])
                continue
            if self.kernels is not None:
                for _, side in itertools.groupby(run, key=lambda v: (v.axis, v.reverse)):
                    side = list(side)
                    for start in range(0, len(side), COMPILED_BATCH):
                        yield from self._summaries(side[start : start + COMPILED_BATCH])
                continue
            for batch in _batches(list(run), self._slice_values):
                shared = len(batch) / len({v.exponent for v in batch})
                yield from self._summaries(batch, ahead=self.threads > 1 and shared < AHEAD_BELOW_SHARED)


def _batches(views: list[_View], slice_values) -> list[list[_View]]:
    """Runs of consecutive views with one axis and side, packed into batches of at most ``MAX_BATCH`` views and
    ``BATCH_VALUES`` values per slice (``slice_values(axis)``: the values of one view's slice).

    Views of one step length stay together where they fit, to share their transmittance.
    """
    batches: list[list[_View]] = []
    for _, run in itertools.groupby(views, key=lambda v: v.key):
        run = list(run)
        most = max(1, min(MAX_BATCH, BATCH_VALUES // slice_values(run[0].axis)))
        for start in range(0, len(run), most):
            part = run[start : start + most]
            last = batches[-1] if batches else None
            same_side = last is not None and (last[0].axis, last[0].reverse) == (part[0].axis, part[0].reverse)
            if same_side and len(last) + len(part) <= most:
                last += part
            else:
                batches.append(part)
    return batches
