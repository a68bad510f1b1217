# SPDX-License-Identifier: GPL-3.0-or-later
"""How the JS matrix sums voxels: the atom plan, and the per-view atom masses a run gathers for it.

An atom is a voxel, or a block of voxels whose q-masses are summed per view when the voxels are too
many for the JS matrix. A single volume's JS is between its views' q (``ViewMasses``, with the merging
loss estimated from a lattice of sampled voxels); a series' between its views' time-averaged q
(``TimeAveragedQ``). Both take one ``ViewSummary`` per view and step, then give the JS matrix as a
generator of the share done (``js_steps``, fed the backend's ``js_matrix_steps``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from . import measures
from .errors import ViewselError
from .visibility import block_shape, block_sums

# The sparsest lattice, 1 block in 1000: beyond, the estimate of the merging loss rests on too few blocks
# (its estimated error says how well it does). A lattice samples about kept voxels / period^3 voxels, whatever
# the blocks: a 512^3 volume under the default budget needs 1 in 9^3.
MAX_PERIOD = 10
SAMPLE_GROUPS = 4  # the lattice is cut into this many groups, whose spread gives the standard error
# Per lattice period p: the sampled blocks (i, j, k) are those with i + a j + b k = N / 2 (mod N = p^3).
# Unlike a cubic lattice (every p-th block along each axis), such a lattice samples every layer of
# blocks along every axis, 1 block in N of it: where the visible mass (and with it the merging loss)
# crowds into the first layers behind a face, a cubic lattice misses them or hits them too often.
# (a, b) give the longest shortest vector for each N (a search over the residues prime to N).
LATTICE_STEPS = {
    2: (3, 5), 3: (4, 10), 4: (5, 13), 5: (6, 49), 6: (7, 41), 7: (18, 129), 8: (11, 191), 9: (14, 136), 10: (21, 141),
}  # fmt: skip
# Atoms are stored tile by tile, tiles of TILE^3 atoms: atoms near each other in space then share the JS
# matrix's chunks, and a chunk no view but a few sees costs the pairs of those few (``measures``).
TILE = 8


@dataclass(frozen=True)
class AtomPlan:
    """How the JS matrix sums voxels: blocks of ``block`` voxels, and a lattice of sampled blocks.

    ``kept_blocks`` are the flat indices (block grid, C order) of the blocks
    holding kept voxels, in tile order (``TILE``): the columns stored per view. ``samples`` are the
    flat [x, y, z] indices of the kept voxels inside the sampled blocks
    (1 block in ``period``^3, see ``LATTICE_STEPS``), whose masses the backend
    reports one by one; ``sample_columns`` the sampled blocks' columns;
    ``sample_groups`` and ``sample_column_groups`` the group (0 .. SAMPLE_GROUPS - 1)
    of each sampled voxel and block (both sorted by group).
    """

    block: int
    grid: tuple[int, int, int]
    kept_blocks: np.ndarray
    period: int | None = None
    samples: np.ndarray | None = None
    sample_columns: np.ndarray | None = None
    sample_groups: np.ndarray | None = None
    sample_column_groups: np.ndarray | None = None

    @property
    def atoms(self) -> int:
        return len(self.kept_blocks) + (0 if self.samples is None else len(self.samples))

    @property
    def method(self) -> str:
        if self.block == 1:
            return "exact"
        if self.period is None:
            return f"{self.block}^3-voxel blocks"
        return f"{self.block}^3-voxel blocks, merging loss from 1 in {self.period}^3 blocks"


def plan_atoms(inverse_weight: np.ndarray, budget: int, samples: bool = True) -> AtomPlan:
    """The finest atoms within ``budget``: voxels if they fit, else blocks plus a lattice of voxel samples.

    Voxels where ``inverse_weight`` > 0 are kept. Blocks take at most three quarters of the budget; the
    densest lattice whose voxels fit in the rest is sampled.
    """
    if budget < 1:
        raise ViewselError(f"--atom-budget must be at least 1, got {budget}")
    kept = inverse_weight > 0
    # A block holds at most block^3 kept voxels: start from the edge below which they cannot fit.
    fitting = budget if budget * 3 // 4 < 1 else budget * 3 // 4
    block = max(1, int((np.count_nonzero(kept) / fitting) ** (1 / 3)))
    while True:
        grid = block_shape(kept.shape, block)
        counts = block_sums(kept, block)
        kept_blocks = np.flatnonzero(counts)
        if len(kept_blocks) <= (budget if block == 1 else budget * 3 // 4) or block >= max(kept.shape):
            break
        block += 1
    kept_blocks = kept_blocks[np.argsort(_tiles(kept_blocks, grid), kind="stable")]
    if block == 1 or not samples:
        return AtomPlan(block, grid, kept_blocks)
    for period in range(2, MAX_PERIOD + 1):
        lattice, groups = _lattice(grid, period)
        lattice &= counts > 0
        if lattice.any() and len(kept_blocks) + int(counts[lattice].sum()) <= budget:
            return _sampled_plan(kept, block, grid, kept_blocks, period, lattice, groups)
    return AtomPlan(block, grid, kept_blocks)


def _lattice(grid: tuple[int, int, int], period: int) -> tuple[np.ndarray, np.ndarray]:
    """The sampled blocks of a ``grid`` at 1 in ``period``^3 (bool), and each block's group (int)."""
    n = period**3
    a, b = LATTICE_STEPS[period]
    i, j, k = np.indices(grid)
    residue = i + a * j + b * k
    # NOTE: the groups are interleaved runs of the lattice, so that each covers the whole volume.
    return residue % n == n // 2, ((residue // n) % SAMPLE_GROUPS).astype(np.int8)


def _tiles(flat: np.ndarray, grid) -> np.ndarray:
    """The tile (C order over the grid of ``TILE``-edged tiles) of each of the flat indices ``flat`` of ``grid``."""
    coords = np.unravel_index(flat, grid)
    return np.ravel_multi_index(tuple(c // TILE for c in coords), tuple(-(-g // TILE) for g in grid))


def _sampled_plan(kept, block, grid, kept_blocks, period, lattice, groups) -> AtomPlan:
    """The plan of ``kept_blocks`` with the kept voxels of the ``lattice`` blocks sampled."""

    def per_voxel(blocks: np.ndarray) -> np.ndarray:
        full = np.repeat(np.repeat(np.repeat(blocks, block, 0), block, 1), block, 2)
        return full[: kept.shape[0], : kept.shape[1], : kept.shape[2]]

    # By group, so that each group's columns are one run of the sample masses; by tile within a group.
    voxels = np.flatnonzero(per_voxel(lattice) & kept)
    voxel_groups = per_voxel(groups).ravel()[voxels]
    voxels = voxels[np.lexsort((_tiles(voxels, kept.shape), voxel_groups))]
    sampled = np.flatnonzero(lattice)
    block_groups = groups.ravel()[sampled]
    sampled = sampled[np.lexsort((_tiles(sampled, grid), block_groups))]
    column = np.empty(int(np.prod(grid)), dtype=np.intp)
    column[kept_blocks] = np.arange(len(kept_blocks))
    return AtomPlan(
        block, grid, kept_blocks, period, voxels, column[sampled],
        per_voxel(groups).ravel()[voxels], groups.ravel()[sampled],
    )  # fmt: skip


def js_for_plan(masses: np.ndarray, sample_masses: np.ndarray | None, plan: AtomPlan, js=measures.js_matrix_steps):
    """The JS matrix over the plan's atoms and its estimated error in bits (0 where it is exact, None where
    unknown: blocks without samples), as a generator of fractions done (see ``measures.js_matrix_steps``).

    ``masses`` are (V, kept blocks), normalised per view.
    """
    if sample_masses is None:
        return (yield from js(masses)), (0.0 if plan.block == 1 else None)
    return (
        yield from measures.corrected_block_js(
            masses, sample_masses, masses[:, plan.sample_columns], plan.sample_groups, plan.sample_column_groups, js
        )
    )


class SummedMasses(ABC):
    """Per view, q summed over each atom of ``plan``, gathered one ``ViewSummary`` at a time."""

    def __init__(self, plan: AtomPlan, views: int):
        self.plan = plan
        self.views = views
        # The JS matrix's estimated error in bits, once ``js_steps`` has run (None: not known).
        self.error: float | None = 0.0 if plan.block == 1 else None

    @abstractmethod
    def add(self, view: int, summary) -> None:
        """Take one view's summary (of one step)."""

    @abstractmethod
    def js_steps(self, js=measures.js_matrix_steps):
        """The JS matrix between the views, as a generator of fractions done; ``js`` computes one."""

    @property
    @abstractmethod
    def atoms(self) -> int:
        """How many atoms the JS matrix sums over."""

    @property
    def method(self) -> str:
        """How the JS matrix sums voxels, for the Result's settings."""
        return self.plan.method


class ViewMasses(SummedMasses):
    """A single volume's: each view's q per kept block (and per sampled voxel), normalised per view, float32,
    and each view's sigma."""

    def __init__(self, plan: AtomPlan, views: int):
        super().__init__(plan, views)
        self.masses = np.empty((views, len(plan.kept_blocks)), dtype=np.float32)
        self.sample_masses = None if plan.samples is None else np.empty((views, len(plan.samples)), np.float32)
        self.sigma = np.zeros(views)  # each view's sum of u: with the masses it gives back v (``core.coverage``)

    def add(self, view: int, summary) -> None:
        # NOTE: divided by sigma here so that float32 keeps full relative precision at any scale.
        scale = 1.0 / summary.sigma if summary.sigma > 0 else 0.0
        self.sigma[view] = summary.sigma
        self.masses[view] = summary.atom_mass * scale
        if self.sample_masses is not None:
            self.sample_masses[view] = summary.sample_mass * scale

    def js_steps(self, js=measures.js_matrix_steps):
        matrix, self.error = yield from js_for_plan(self.masses, self.sample_masses, self.plan, js)
        return matrix

    @property
    def atoms(self) -> int:
        return self.plan.atoms


class TimeAveragedQ(SummedMasses):
    """A series': each view's q per kept block, summed over the steps (float64); blocks only, no samples."""

    def __init__(self, plan: AtomPlan, views: int):
        super().__init__(plan, views)
        self.summed = np.zeros((views, len(plan.kept_blocks)))
        self._atoms: int | None = None

    def add(self, view: int, summary) -> None:
        if summary.sigma > 0:
            self.summed[view] += summary.atom_mass * (1.0 / summary.sigma)

    def js_steps(self, js=measures.js_matrix_steps):
        probabilities = measures.atom_probabilities(self.summed[:, self.summed.any(axis=0)])
        self.summed = None  # the sums are spent: free them before the JS matrix needs its memory
        self._atoms = int(probabilities.shape[1])
        return (yield from js(probabilities))

    @property
    def atoms(self) -> int:
        """The atoms seen at some step (known once ``js_steps`` has run)."""
        if self._atoms is None:
            raise RuntimeError("the atoms of the time-averaged q are counted by js_steps")
        return self._atoms

    @property
    def method(self) -> str:
        return "exact" if self.plan.block == 1 else f"{self.plan.method} of the time-averaged q"
