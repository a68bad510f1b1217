# SPDX-License-Identifier: GPL-3.0-or-later
"""The contract every visibility backend keeps, and the backends' names: what the core asks of a backend.

The backends themselves live in ``blender_viewsel.gpu`` (``gpu.select_backend`` picks one); the core imports
only this module. A backend is opened on one volume (``open(VolumeFields(...))``) and then streams, view by
view, a ``ViewSummary``: the sums the measures need, so that the full visibility volume need not leave it.

Required: ``name``, ``open``, ``visibility`` and ``summary``. Every optional capability has a default
here, which a backend overrides where it can do better; callers never probe for one:

- ``supports_samples`` (False): it reports u at single voxels (``VolumeFields.samples``).
- ``supports_perspective`` (False): it takes a ``core.visibility.Eye`` (a camera at a finite distance, rays
  meeting there) wherever it takes a direction; ``gpu.select_backend`` picks numpy for perspective otherwise.
- ``host_bytes(shape)`` (0): the main memory it holds beside the run's own fields for a volume of ``shape``;
  the memory check adds it.
- ``max_resolution(block)`` (None, no limit): the longest axis it can hold; the pipeline scores a
  downsampled copy beyond it.
- ``summaries(directions)`` (one ``summary`` after another): a batched sweep.
- ``sweep_order(directions)`` (as given): the order in which ``summaries`` sweeps them fastest; the
  pipeline asks for the views in it.
- ``js_matrix_steps(probabilities)`` (``core.measures`` on the CPU): the JS matrix on the device.
- ``failure`` (None): why the run fell back to numpy (``FallbackBackend`` sets it); the Result notes it.
- ``renderer`` (None) and ``is_software`` (False): what it runs on, for the reason ``select_backend`` gives.
- ``close()`` (nothing): free what ``open`` allocated.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from .errors import ViewselError
from .measures import js_matrix_steps
from .visibility import block_shape

# (name, label, what it is) of every backend, for the command line and the panel (``gpu`` starts them).
BACKEND_CHOICES = (
    ("auto", "Auto", "A GPU when there is a real one, else numpy"),
    ("numpy", "CPU (numpy)", "On the CPU: compiled kernels (numba) where they load, else numpy, the reference"),
    ("blender", "Blender GPU", "Blender's gpu module"),
    ("moderngl", "ModernGL", "A standalone OpenGL context"),
)
BACKENDS = tuple(choice[0] for choice in BACKEND_CHOICES)


@dataclass(frozen=True, eq=False)
class VolumeFields:
    """What a backend is opened on.

    ``opacity`` is per voxel, for a step of one voxel (the pipeline rescales a downsampled copy's);
    ``spacing`` the voxel size along x, y, z; ``inverse_weight`` 1/W on the kept voxels and 0 elsewhere
    (None when only ``visibility`` is asked for); ``block`` the atom block edge; ``samples`` flat
    [x, y, z] indices of voxels whose u is reported one by one (only where ``supports_samples``);
    ``atoms`` flat indices (C order) of the blocks whose masses the caller reads (the atom plan's kept
    blocks): each summary then reports those alone, in that order (None: every block).
    """

    opacity: np.ndarray
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    inverse_weight: np.ndarray | None = None
    block: int = 1
    samples: np.ndarray | None = None
    atoms: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "spacing", tuple(float(s) for s in self.spacing))
        object.__setattr__(self, "block", int(self.block))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.opacity.shape)

    def picked(self, masses: np.ndarray) -> np.ndarray:
        """The masses (..., blocks) of every block at the blocks asked for (``atoms``), or all of them."""
        return masses if self.atoms is None else masses[..., self.atoms]


@dataclass(frozen=True)
class ViewSummary:
    """Per-view sums over kept voxels of u_j = v_j / W_j.

    ``sigma`` = sum u_j, ``u_log_u`` = sum u_j log2 u_j, ``atom_mass`` the
    sums of u_j over each atom block (flattened block grid, C order; at ``VolumeFields.atoms`` only where
    the backend was opened with them), ``sample_mass`` u_j itself at chosen voxels (backends with
    ``supports_samples``).
    The view entropy is log2(sigma) - u_log_u / sigma.
    """

    sigma: float
    u_log_u: float
    atom_mass: np.ndarray
    sample_mass: np.ndarray | None = None  # u at the voxels asked for as ``samples``, when supported

    @property
    def entropy(self) -> float:
        if self.sigma <= 0:
            return 0.0
        # Rounding can leave -1e-16 for a single kept voxel: entropy is never below 0.
        return max(0.0, float(np.log2(self.sigma) - self.u_log_u / self.sigma))


class VisibilityBackend(ABC):
    """Open on a volume, then ask for visibility or per-view summaries (see the module docstring)."""

    name = "abstract"
    supports_samples = False
    supports_perspective = False
    failure: str | None = None
    renderer: str | None = None
    is_software = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @abstractmethod
    def open(self, fields: VolumeFields) -> None:
        """Take a volume, replacing any opened before."""

    @abstractmethod
    def visibility(self, direction) -> np.ndarray:
        """Visibility at every voxel centre, float32 [x, y, z]."""

    @abstractmethod
    def summary(self, direction) -> ViewSummary:
        """The summary of one view (needs ``inverse_weight``)."""

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        """One summary per direction, in order."""
        for direction in directions:
            yield self.summary(direction)

    def sweep_order(self, directions) -> np.ndarray:
        """Indices of ``directions`` in the order ``summaries`` handles best (views it can sweep together side
        by side); any order gives the same summaries."""
        return np.arange(len(directions))

    def max_resolution(self, block: int | None = None) -> int | None:
        """The longest axis this backend holds (with atom blocks of edge ``block``); None: no limit."""
        return None

    def host_bytes(self, shape: tuple[int, int, int]) -> int:
        """Bytes of main memory it holds for a volume of ``shape``, beyond the fields it is opened on."""
        return 0

    def js_matrix_steps(self, probabilities: np.ndarray):
        """JS(i, j) in bits between the rows of ``probabilities`` (V, A), as a generator that yields the
        share done and returns the matrix (the form of ``core.measures.js_matrix_steps``, the default)."""
        return js_matrix_steps(probabilities)

    def close(self) -> None:  # noqa: B027 - optional hook, most backends free things here
        """Free what ``open`` allocated; safe to call twice."""


def check_perspective(backend: VisibilityBackend, perspective: bool) -> None:
    """Refuse a backend that cannot see the perspective views asked of it (a caller's mistake: ``gpu.select_backend``
    with ``perspective`` picks one that can)."""
    if perspective and not backend.supports_perspective:
        raise ViewselError(f"the {backend.name} backend has no perspective visibility; choose the numpy backend")


def summarize(visibility: np.ndarray, inverse_weight: np.ndarray, block: int) -> ViewSummary:
    """Reference reduction of a full visibility volume (what every backend must match)."""
    u = visibility.astype(np.float64) * inverse_weight
    positive = u > 0
    u_log_u = float(np.sum(u[positive] * np.log2(u[positive])))
    bx, by, bz = block_shape(u.shape, block)
    padded = np.zeros((bx * block, by * block, bz * block))
    padded[: u.shape[0], : u.shape[1], : u.shape[2]] = u
    mass = padded.reshape(bx, block, by, block, bz, block).sum(axis=(1, 3, 5))
    return ViewSummary(float(u.sum()), u_log_u, mass.ravel())
