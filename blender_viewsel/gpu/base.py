# SPDX-License-Identifier: GPL-3.0-or-later
"""The interface every visibility backend implements.

A backend is opened on one volume (opacity, spacing, the inverse
noteworthiness 1/W that is 0 on voxels left out, the atom block edge) and
then streams, view by view, a ``ViewSummary``: the sums the measures need,
so that the full visibility volume need not leave the backend.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewSummary:
    """Per-view sums over kept voxels of u_j = v_j / W_j.

    ``sigma`` = sum u_j, ``u_log_u`` = sum u_j log2 u_j, ``atom_mass`` the
    sums of u_j over each atom block (flattened block grid, C order),
    ``sample_mass`` u_j itself at chosen voxels (backends with ``supports_samples``).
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
    """Open on a volume, then ask for visibility or per-view summaries."""

    name = "abstract"
    supports_samples = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @abstractmethod
    def open(
        self,
        opacity: np.ndarray,
        spacing,
        inverse_weight: np.ndarray | None = None,
        block: int = 1,
        samples: np.ndarray | None = None,
    ) -> None:
        """Upload a volume. ``inverse_weight`` may be None when only visibility is asked for.

        ``samples`` (flat [x, y, z] voxel indices) asks for ``ViewSummary.sample_mass``, where
        ``supports_samples`` is true.
        """

    @abstractmethod
    def visibility(self, direction) -> np.ndarray:
        """Visibility at every voxel centre, float32 [x, y, z]."""

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        """One summary per direction, in order."""
        for direction in directions:
            yield self.summary(direction)

    @abstractmethod
    def summary(self, direction) -> ViewSummary:
        """The summary of one view."""

    def close(self) -> None:  # noqa: B027 - optional hook, most backends free things here
        """Free what ``open`` allocated; safe to call twice."""


def summarize(visibility: np.ndarray, inverse_weight: np.ndarray, block: int) -> ViewSummary:
    """Reference reduction of a full visibility volume (what every backend must match)."""
    from ..core.visibility import block_shape

    u = visibility.astype(np.float64) * inverse_weight
    positive = u > 0
    u_log_u = float(np.sum(u[positive] * np.log2(u[positive])))
    bx, by, bz = block_shape(u.shape, block)
    padded = np.zeros((bx * block, by * block, bz * block))
    padded[: u.shape[0], : u.shape[1], : u.shape[2]] = u
    mass = padded.reshape(bx, block, by, block, bz, block).sum(axis=(1, 3, 5))
    return ViewSummary(float(u.sum()), u_log_u, mass.ravel())
