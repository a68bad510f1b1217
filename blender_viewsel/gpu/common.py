# SPDX-License-Identifier: GPL-3.0-or-later
"""What the GL backends share on the host side: view parameters, the uploaded fields, limits, read-back sums."""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass

import numpy as np

from ..core.backend import ViewSummary, VisibilityBackend, VolumeFields
from ..core.errors import ViewselError
from ..core.measures import as_steps
from ..core.visibility import Eye, block_shape, perspective_geometry, sweep_geometry

# Renderer strings of CPU rasterisers: GL there runs 5-25x slower than the numpy backend (bench/bench_backends.py
# measures it on Mesa llvmpipe), so ``auto`` never picks one.
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software", "lavapipe", "swiftshader", "microsoft basic")

# Finite stand-in for log(0) (an opaque voxel): exp(-1e4 * exponent) is exactly 0 in float32, like numpy's exp(-inf).
LOG_OPAQUE = np.float32(-1.0e4)

# GPU memory this backend allows itself when the driver does not say how much is free.
DEFAULT_MEMORY_BUDGET = 2 << 30


class VolumeTooLargeForGPU(ViewselError):
    """The volume does not fit this GPU; ``max_resolution`` is the longest axis that does."""

    def __init__(self, message: str, max_resolution: int):
        super().__init__(message)
        self.max_resolution = int(max_resolution)


def is_software_renderer(renderer: str) -> bool:
    text = (renderer or "").lower()
    return any(name in text for name in SOFTWARE_RENDERERS)


def log_transmit(opacity: np.ndarray) -> np.ndarray:
    """log(1 - a) in float32, computed as the numpy reference does, with a finite value for opaque voxels."""
    with np.errstate(divide="ignore"):
        out = np.log1p(-np.clip(opacity, 0.0, 1.0, dtype=np.float32))
    out[~np.isfinite(out)] = LOG_OPAQUE
    return out


class GLBackend(VisibilityBackend):
    """What the two GL backends share: how ``open`` starts, one view's summary as a batch of one, the JS steps."""

    supports_samples = True  # reports u at single voxels (``samples``) beside the block sums, as numpy does
    supports_perspective = True  # the shaders aim each voxel's look-back at an eye (``ViewParameters``)
    samples: np.ndarray | None = None
    has_weights = False

    @abstractmethod
    def _fits(self, shape, block: int | None) -> bool:
        """Whether a volume of ``shape`` (with atom blocks of edge ``block``) fits this GPU."""

    @abstractmethod
    def js_matrix(self, probabilities: np.ndarray) -> np.ndarray:
        """JS(i, j) in bits between the rows of ``probabilities`` (V, A), as ``core.measures.js_matrix``."""

    def js_matrix_steps(self, probabilities: np.ndarray):
        """``js_matrix`` in one pass on the GPU: nothing to yield on the way."""
        return as_steps(self.js_matrix)(probabilities)

    def begin_open(self, fields: VolumeFields) -> np.ndarray:
        """Record the geometry (and the flat [x, y, z] indices of the sampled voxels), refuse a volume too
        large for the GPU, and pack (log transmittance, 1/W) as a two-channel float32 [x, y, z] array for
        one 3D texture."""
        self.shape = fields.shape
        self.spacing = fields.spacing
        self.block = fields.block
        self.has_weights = fields.inverse_weight is not None
        self.samples = None if fields.samples is None else np.asarray(fields.samples, dtype=np.int64).ravel()
        self.fields = fields
        if self.samples is not None and len(self.samples):
            if self.samples.min() < 0 or self.samples.max() >= int(np.prod(self.shape)):
                raise ValueError("samples must be flat [x, y, z] indices of voxels inside the volume")
        if not self._fits(self.shape, self.block):
            edge = self.max_resolution(self.block)
            raise VolumeTooLargeForGPU(
                f"volume {'x'.join(map(str, self.shape))} does not fit the GPU ({self.renderer}); "
                f"the largest it takes is {edge}^3",
                edge,
            )
        weights = np.zeros(self.shape, np.float32) if fields.inverse_weight is None else fields.inverse_weight
        return np.stack([log_transmit(fields.opacity), np.asarray(weights, dtype=np.float32)], axis=-1)

    def max_resolution(self, block: int | None = None) -> int:
        """The longest cube edge this GPU takes (the pipeline downsamples to it).

        With ``block`` the per-view atom sums must fit too; without, atoms are assumed few (an atom budget).
        """
        return largest_cube(lambda n: self._fits((n, n, n), block))

    def summary(self, direction) -> ViewSummary:
        return next(iter(self.summaries([direction])))

    @property
    def sample_count(self) -> int:
        """How many voxels are sampled (0 without ``samples``, or without 1/W: numpy reports none then either)."""
        return 0 if self.samples is None or not self.has_weights else len(self.samples)

    def require_weights(self) -> None:
        if not self.has_weights:
            raise RuntimeError("open() the backend with inverse_weight to get summaries")


@dataclass(frozen=True)
class ViewParameters:
    """One view as the shaders take it, rounded as the numpy reference rounds it.

    Orthographic: the sweep ``axis`` and side (``reverse``), the look-back offset's ``floor`` and fraction
    (``weight``) along the slice's two axes, and the transmittance ``exponent``. Perspective (``eye[3]`` is 1):
    ``eye`` is the camera in index coordinates across the slice (two) and along the axis, ``ratio`` the
    spacing across over the spacing along, and each voxel finds its own offset and exponent from them.
    """

    axis: int
    reverse: bool
    floor: tuple[int, int] = (0, 0)
    weight: tuple[float, float] = (0.0, 0.0)
    exponent: float = 1.0
    eye: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    ratio: tuple[float, float] = (0.0, 0.0)


def view_parameters(direction, spacing, shape) -> ViewParameters:
    """The parameters of a direction (orthographic) or of an ``Eye`` (perspective) on a grid of ``shape``."""
    if isinstance(direction, Eye):
        g = perspective_geometry(direction, shape, spacing)
        first, second = g.others
        eye = (g.eye[first], g.eye[second], g.eye[g.axis], 1.0)
        return ViewParameters(g.axis, g.reverse, exponent=float(np.float32(g.exponent)), eye=eye, ratio=g.ratio)
    g = sweep_geometry(direction, spacing)
    (o1, o2) = g.offset
    f1, f2 = math.floor(o1), math.floor(o2)
    w = (float(np.float32(o1 - f1)), float(np.float32(o2 - f2)))
    return ViewParameters(g.axis, g.reverse, (f1, f2), w, float(np.float32(g.exponent)))


def summaries_from_atoms(sums: np.ndarray, fields: VolumeFields, samples: np.ndarray | None = None) -> list:
    """ViewSummary per row of ``sums`` (views, atoms, 2) = per-atom (u, u log2 u), added up in float64, with the
    masses of the blocks ``fields`` asks for; ``samples`` (views, samples), if given, is each view's u at the
    sampled voxels, in ``samples`` order."""
    out: list[ViewSummary] = []
    for v, row in enumerate(sums):
        mass = row[:, 0].astype(np.float64)
        sample_mass = None if samples is None else samples[v].astype(np.float64)
        u_log_u = float(row[:, 1].sum(dtype=np.float64))
        out.append(ViewSummary(float(mass.sum()), u_log_u, fields.picked(mass), sample_mass))
    return out


def sample_slices(samples: np.ndarray, shape, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sampled voxels sorted by slice along ``axis``: (offsets, texels, order).

    Slice s holds sorted entries offsets[s] .. offsets[s + 1] (``offsets`` has count + 1 int32); ``texels``
    (int32) is each entry's texel in its slice (the two other axes in increasing order, C order, as the
    sweep lays a slice out) and ``order`` (int64) its index in ``samples``.
    """
    coords = np.unravel_index(samples, tuple(shape))
    first, second = (a for a in range(3) if a != axis)
    texels = coords[first] * int(shape[second]) + coords[second]
    order = np.argsort(coords[axis], kind="stable")
    offsets = np.searchsorted(coords[axis][order], np.arange(int(shape[axis]) + 1))
    return offsets.astype(np.int32), texels[order].astype(np.int32), order.astype(np.int64)


def largest_cube(fits) -> int:
    """The largest n for which ``fits(n)`` holds (``fits`` monotone), by bisection over 2..65536."""
    lo, hi = 1, 65536
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if fits(mid):
            lo = mid
        else:
            hi = mid - 1
    return lo


def atom_count(shape, block: int) -> int:
    return int(np.prod(block_shape(shape, block)))


def slice_texels(shape) -> int:
    """Texels of the largest slice across any axis."""
    x, y, z = (int(n) for n in shape)
    return max(y * z, x * z, x * y)


def js_from_partials(partials: np.ndarray) -> np.ndarray:
    """(V, V) float64 JS matrix from upper-triangle partial sums (V, V, chunks)."""
    upper = np.triu(partials.sum(axis=2, dtype=np.float64))
    out = upper + np.triu(upper, 1).T
    np.fill_diagonal(out, 0.0)
    return np.clip(out, 0.0, 2.0)  # as core.measures.js_matrix: JS lies in [0, 2] bits
