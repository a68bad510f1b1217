# SPDX-License-Identifier: GPL-3.0-or-later
"""How much of what matters a set of views sees together: the coverage of the paper's "capture the entire scene".

For a set R of views, coverage(R) = sum_j W_j max_(r in R) v_j(r) / sum_j W_j over the kept voxels: the share
of the noteworthiness that at least one of the views sees. It is measured on the kept voxels whose per-view
masses the sweep already reports for the JS matrix, so it costs no second pass and no V x J array: the atoms
themselves where the JS matrix is exact (atoms are voxels), else the lattice of sampled voxels (``core.atoms``);
at most ``MAX_COVERAGE_VOXELS`` of them, evenly spread over that list (which runs tile by tile over the volume).
Their mass q_j = (v_j / W_j) / sigma gives back v_j = q_j sigma W_j.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .atoms import AtomPlan, ViewMasses
from .result import CoverageSummary

MAX_COVERAGE_VOXELS = 1 << 16  # (views x this) float32 visibilities: 32 MiB at 128 views


@dataclass(frozen=True, eq=False)
class CoverageVoxels:
    """The kept voxels coverage is measured on: their columns in the views' masses, and their noteworthiness.

    ``sampled``: the columns are of the sampled voxels' masses (``ViewMasses.sample_masses``), not the atoms'.
    """

    columns: np.ndarray
    sampled: bool
    weight: np.ndarray  # W_j, float64
    kept: int  # the kept voxels in all


def coverage_voxels(plan: AtomPlan, inverse_weight: np.ndarray) -> CoverageVoxels | None:
    """The voxels of ``plan`` whose masses are reported one by one; None where it reports blocks alone."""
    if plan.block == 1:
        flat, sampled = plan.kept_blocks, False
    elif plan.samples is not None:
        flat, sampled = plan.samples, True
    else:
        return None
    columns = np.arange(len(flat))
    if len(flat) > MAX_COVERAGE_VOXELS:
        columns = np.linspace(0, len(flat) - 1, MAX_COVERAGE_VOXELS).round().astype(np.intp)
    weight = 1.0 / inverse_weight.ravel()[flat[columns]].astype(np.float64)
    return CoverageVoxels(columns, sampled, weight, int(np.count_nonzero(inverse_weight)))


class Coverage:
    """What each view sees of the coverage voxels, from their ``visibility`` (views, voxels) and ``weight`` (W).

    Held as W_j v_j(r) (``weighted``, float32; W > 0, so the max over views commutes with it), summed in float64.
    """

    def __init__(self, weighted: np.ndarray, total: float, kept: int):
        self.weighted, self.kept, self._total = weighted, kept, total

    @classmethod
    def from_visibility(cls, visibility: np.ndarray, weight: np.ndarray, kept: int) -> Coverage:
        return cls((np.minimum(visibility, 1.0) * weight).astype(np.float32), float(weight.sum()), kept)

    @classmethod
    def of(cls, masses: ViewMasses, voxels: CoverageVoxels) -> Coverage:
        """From the views' masses (q per view, normalised by each view's sigma) at ``voxels``, in one array."""
        weighted = (masses.sample_masses if voxels.sampled else masses.masses)[:, voxels.columns]
        weight = voxels.weight.astype(np.float32)
        weighted *= masses.sigma.astype(np.float32)[:, None]  # u_j = v_j / W_j
        weighted *= weight  # v_j
        np.minimum(weighted, 1.0, out=weighted)
        weighted *= weight
        return cls(weighted, float(voxels.weight.sum()), voxels.kept)

    def share(self, views) -> float:
        """coverage(views): the share of the noteworthiness at least one of ``views`` sees."""
        views = list(views)
        if not views or self._total <= 0:
            return 0.0
        return float(self.weighted[views].max(axis=0).sum(dtype=np.float64)) / self._total

    @functools.cached_property
    def everything(self) -> float:
        """The coverage of every view together."""
        if self._total <= 0:
            return 0.0
        return float(self.weighted.max(axis=0).sum(dtype=np.float64)) / self._total

    def relative(self, views) -> float:
        """coverage(views) over the coverage of every view: the share of what all views see together."""
        return self.share(views) / self.everything if self.everything > 0 else 1.0

    def with_each(self, views, candidates: np.ndarray) -> np.ndarray:
        """coverage(views + [c]) for each view c of ``candidates``."""
        if self._total <= 0:
            return np.zeros(len(candidates))
        each = self.weighted[candidates]
        if len(views):
            np.maximum(each, self.weighted[list(views)].max(axis=0), out=each)
        return each.sum(axis=1, dtype=np.float64) / self._total

    def summary(self, representatives) -> CoverageSummary:
        """The Result's record of what ``representatives`` (in rank order) see, and what each adds."""
        representatives = [int(v) for v in representatives]
        shares = [self.share(representatives[: n + 1]) for n in range(len(representatives))]
        added = np.diff([0.0, *shares])
        return CoverageSummary(
            cameras=shares[-1] if shares else 0.0,
            all_views=self.everything,
            added=[float(a) for a in added],
            voxels=int(self.weighted.shape[1]),
            kept=self.kept,
        )
