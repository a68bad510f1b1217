# SPDX-License-Identifier: GPL-3.0-or-later
"""The options of an evaluation: ``Settings`` for every run, ``SeriesOptions`` for time series.

Each checks itself (``check``) before any work is done, so bad options never cost a sweep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .errors import ViewselError
from .noteworthiness import DEFAULT_BINS, DEFAULT_OPACITY_THRESHOLD

DEFAULT_PARTITIONS = 5
MIN_ATOM_BUDGET = 64


@dataclass(frozen=True)
class Settings:
    """Every option of an evaluation; recorded in the Result as given and as resolved."""

    bins: int = DEFAULT_BINS
    opacity_threshold: float = DEFAULT_OPACITY_THRESHOLD
    importance_mode: str = "multiply"
    partitions: int | None = None  # None: DEFAULT_PARTITIONS, or one per view when there are fewer
    representative: str = "entropy"
    likelihood_threshold: float | None = None  # None: the 10th percentile of the JS distances
    separation: float | None = None  # None: the likelihood threshold
    angular_weight: float = 0.0
    max_resolution: int | None = None
    atom_budget: int | None = None  # most atoms in the JS matrix (None: ``default_atom_budget``)

    @classmethod
    def from_options(cls, options, zero_means_default: tuple[str, ...] = ()) -> Settings:
        """Settings from any object with attributes named like the fields: parsed arguments, a PropertyGroup.

        Fields it lacks keep their defaults; those in ``zero_means_default`` do too when they are 0 (a
        Blender property cannot be None).
        """
        values = {}
        for f in fields(cls):
            if hasattr(options, f.name):
                value = getattr(options, f.name)
                if not (f.name in zero_means_default and value == 0):
                    values[f.name] = value
        return cls(**values)

    def regions(self, views: int) -> int:
        """How many regions to split ``views`` views into."""
        return self.partitions if self.partitions is not None else min(DEFAULT_PARTITIONS, views)

    def check(self, views: int) -> None:
        """Refuse impossible settings before any work is done."""
        if self.partitions is not None and self.partitions < 1:
            raise ViewselError(f"--partitions must be at least 1, got {self.partitions}")
        if self.partitions is not None and self.partitions > views:
            raise ViewselError(f"--partitions {self.partitions} is more than the {views} views")
        if self.bins < 2:
            raise ViewselError(f"--bins must be at least 2, got {self.bins}")
        if self.atom_budget is not None and self.atom_budget < MIN_ATOM_BUDGET:
            raise ViewselError(
                f"--atom-budget must be at least {MIN_ATOM_BUDGET} (fewer atoms cannot tell views apart), "
                f"got {self.atom_budget}"
            )
        if not 0.0 <= self.angular_weight <= 1.0:
            raise ViewselError(f"--angular-weight must be in [0, 1], got {self.angular_weight}")
        if not (math.isfinite(self.opacity_threshold) and 0.0 <= self.opacity_threshold <= 1.0):
            raise ViewselError(f"--opacity-threshold must be in [0, 1], got {self.opacity_threshold}")
        for name, value in (("--likelihood-threshold", self.likelihood_threshold), ("--separation", self.separation)):
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ViewselError(f"{name} must be a number of bits >= 0, got {value}")
        if self.max_resolution is not None and self.max_resolution < 2:
            raise ViewselError(f"--max-resolution must be at least 2, got {self.max_resolution}")


def default_atom_budget(voxels: int) -> int:
    """Atoms for the JS matrix when the user names no budget: 2^18, up to 2^19 for volumes past 2^24 voxels.

    Blocks stay about as small, next to the volume's features, as they are at 128^3, which keeps JS within
    1e-3 bits of exact on the bench's CT volume at 128^3 and 256^3, in a few seconds and a few hundred MiB.
    """
    return min(MAX_DEFAULT_ATOMS, max(MIN_DEFAULT_ATOMS, voxels // 32))


MIN_DEFAULT_ATOMS = 1 << 18
MAX_DEFAULT_ATOMS = 1 << 19


@dataclass(frozen=True)
class SeriesOptions:
    """The time-varying options (``--k``, ``--segments``, ``--path-penalty``, ``--max-turn``)."""

    k: float = 0.9
    segments: int | None = None  # None: cut where the per-step best view changes
    path_penalty: float = 0.5  # bits per radian of camera motion
    max_turn: float = 30.0  # degrees per step
    change_threshold: float | None = None  # None: the opacity threshold
    # Most atoms in the JS matrix (also capped by Settings.atom_budget). Every step pays for the atoms'
    # masses, and a one-voxel atom grid makes each view's sweep about twice as slow as 2^3 blocks.
    atom_budget: int = 1 << 16

    def check(self, steps: int) -> None:
        if not 0.0 < self.k < 1.0:
            raise ViewselError(f"--k must be between 0 and 1 (exclusive), got {self.k}")
        if self.segments is not None and not 1 <= self.segments <= steps:
            raise ViewselError(f"--segments must be 1..{steps} (the number of steps), got {self.segments}")
        if not (math.isfinite(self.path_penalty) and self.path_penalty >= 0):
            raise ViewselError(f"--path-penalty must be >= 0 bits per radian, got {self.path_penalty}")
        if not 0.0 < self.max_turn <= 180.0:
            raise ViewselError(f"--max-turn must be in (0, 180] degrees per step, got {self.max_turn}")
        if self.change_threshold is not None and self.change_threshold < 0:
            raise ViewselError(f"the change threshold must be >= 0, got {self.change_threshold}")
