# SPDX-License-Identifier: GPL-3.0-or-later
"""What a run does before its first view: the fields it scores, what it can afford, the atom plan.

A ``FieldProvider`` gives the steps' fields (opacity and 1/W, one step at a time) and says how its run
differs: a single volume (``SingleVolume``, here) is a series of one step with the static noteworthiness,
a time series (``timevarying.VolumeSeries``) gives each step's opacity and conditional 1/W. ``prepare``
checks the memory and the time the run asks for, then plans the atoms: a ``PreparedRun``, which the run
(``pipeline``), the single-view scorer (``scoring``), time series and the cluster's workers all start from.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Generator, Iterator
from dataclasses import dataclass, replace

import numpy as np

from .atoms import AtomPlan, SummedMasses, ViewMasses, plan_atoms
from .backend import VisibilityBackend, VolumeFields
from .coverage import MAX_COVERAGE_VOXELS, CoverageVoxels, coverage_voxels
from .errors import ViewselError
from .formats.common import available_memory as _available_memory
from .framing import kept_outline
from .noteworthiness import inverse_noteworthiness, noteworthiness, value_information
from .options import OPTION_MARK, OptionError
from .progress import Progress
from .result import SeriesSection
from .settings import Settings, default_atom_budget
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .visibility import rescaled_opacity
from .volume import VolumeData, downsample

# Bytes of working memory per voxel: the float32 fields a run holds (data, opacity, 1/W, log transmittance),
# those alive while they are made (information, noteworthiness), the kept mask. The backend's own copies are
# its to tell (``VisibilityBackend.host_bytes``).
_BYTES_PER_VOXEL = 4 * 6 + 1
# Per atom and view: the float32 masses, and the summaries of the views in flight.
_BYTES_PER_ATOM_AND_VIEW = 4 * 2
# Seconds per atom and pair of views of the numpy JS matrix on a slow CPU core, to refuse runs that
# would take hours rather than start them.
_JS_SECONDS_PER_ATOM_PAIR = 2e-9
MAX_JS_SECONDS = 600  # ten minutes of view distances is the most a run may ask for


# ----------------------------------------------------------------------------- what a run can afford


def check_memory(shape: tuple[int, int, int], views: int, budget: int, source: str, backend: VisibilityBackend) -> None:
    """Refuse a volume that cannot fit (with what ``backend`` holds of it), and say what --max-resolution would."""
    available = _available_memory()
    if available is None:
        return
    needed = _needed_memory(shape, views, budget, backend)
    if needed <= available:
        return
    # The longest axis that fits, shrunk as ``downsample`` shrinks the volume to it.
    edge = max(shape)
    while edge > 2 and _needed_memory(_downsampled_shape(shape, edge), views, budget, backend) > available:
        edge = min(edge - 1, int(edge * 0.95))
    if edge <= 2:
        option, advice = "atom_budget", f"try a smaller {OPTION_MARK} (now {budget}) or fewer views (now {views})"
    else:
        option, advice = "max_resolution", f"try {OPTION_MARK} {edge}"
    raise OptionError(
        Settings.described_option(option),
        f"volume {'x'.join(map(str, shape))} needs about {_size(needed)}, {_size(available)} is free; {advice}",
        source or None,
    )


LARGE_VOXELS = 1 << 24  # past 256^3 a run takes minutes on a CPU: say so before it starts


def size_note(shape: tuple[int, int, int], settings: Settings) -> OptionError | None:
    """For a volume past ``LARGE_VOXELS`` scored whole: that it takes a while, and the copy that would not.

    An ``OptionError`` to tell, not to raise: each front end names ``--max-resolution`` its own way.
    """
    if settings.max_resolution is not None or int(np.prod(shape)) <= LARGE_VOXELS:
        return None
    smaller = int(np.prod(_downsampled_shape(shape, 256)))
    return OptionError(
        Settings.described_option("max_resolution"),
        f"{'x'.join(map(str, shape))} is {int(np.prod(shape)) / 1e6:.0f}M voxels, scored whole: expect a minute or "
        f"more on a CPU; {OPTION_MARK} 256 scores a copy {int(np.prod(shape)) / smaller:.0f} times smaller",
    )


def _downsampled_shape(shape, edge: int) -> tuple[int, int, int]:
    return tuple(max(1, round(n * edge / max(shape))) for n in shape)


def _needed_memory(shape, views: int, budget: int, backend: VisibilityBackend) -> int:
    voxels = int(np.prod(shape))
    own = voxels * _BYTES_PER_VOXEL + views * min(budget, voxels) * _BYTES_PER_ATOM_AND_VIEW
    coverage = views * min(budget, voxels, MAX_COVERAGE_VOXELS) * 4  # the views' W v at the coverage voxels
    return own + coverage + backend.host_bytes(shape)


def _atoms_that_fit(shape: tuple[int, int, int], views: int, backend: VisibilityBackend) -> int:
    """The most atoms whose masses fit in the memory left beside the fields (unbounded where it is not known)."""
    available = _available_memory()
    if available is None or views < 1:
        return 1 << 62
    return max(0, (available - _needed_memory(shape, views, 0, backend)) // (views * _BYTES_PER_ATOM_AND_VIEW))


def check_js_time(views: int, atoms: int) -> None:
    """Refuse a JS matrix that would take over ten minutes: views^2 grows fast (20,480 views are 2e8 pairs)."""
    seconds = views * (views - 1) / 2 * atoms * _JS_SECONDS_PER_ATOM_PAIR
    if seconds > MAX_JS_SECONDS:
        raise OptionError(
            Settings.described_option("atom_budget"),
            f"the distances between {views} views over {atoms} atoms would take about {seconds / 60:.0f} minutes; "
            f"use fewer views or a smaller {OPTION_MARK}",
        )


def _size(count: float) -> str:
    return f"{count / 2**30:.1f} GiB" if count >= 2**30 else f"{count / 2**20:.0f} MiB"


def scored_copy(volume: VolumeData, settings: Settings, backend: VisibilityBackend) -> VolumeData:
    """The volume to score: downsampled to --max-resolution, and further to what the backend can hold."""
    limit = settings.max_resolution
    backend_limit = backend.max_resolution()
    if backend_limit is not None and max(volume.shape) > backend_limit and (limit is None or limit > backend_limit):
        scored = downsample(volume, backend_limit)
        note = f"the {backend.name} backend holds at most {backend_limit} voxels along an axis"
        return replace(scored, notes=scored.notes + (note,))
    return volume if limit is None else downsample(volume, limit)


# ----------------------------------------------------------------------------- the fields of a run


def step_opacity(volume: VolumeData, tf: TransferFunction, value_range: tuple[float, float]) -> np.ndarray:
    """Per-voxel opacity of one volume over ``value_range``; voxels with no value (``empty``) get none."""
    opacity = tf.opacity(volume.data, value_range)
    if volume.empty is not None:
        opacity[volume.empty] = 0.0
    return opacity


def prepare_fields(
    volume: VolumeData,
    tf: TransferFunction,
    settings: Settings,
    importance: np.ndarray | None = None,
    value_range: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Opacity and inverse noteworthiness (1/W on kept voxels, else 0) of a volume."""
    opacity = step_opacity(volume, tf, value_range)
    information = value_information(volume.data, settings.bins, volume.empty)
    weight = noteworthiness(opacity, information, importance, settings.importance_mode)
    inverse = inverse_noteworthiness(opacity, weight, settings.opacity_threshold)
    return opacity, inverse


class FieldProvider(ABC):
    """The steps a run scores, one (opacity, 1/W) pair at a time, and the parts in which runs differ.

    ``originals`` are the volumes as given, ``scored`` the copies scored (downsampled where asked or
    where the backend must), ``value_range`` the transfer function's over every step.
    """

    samples = True  # the atom plan may add a lattice of sampled voxels (where the backend supports them)
    measures_message = "likelihood, instability, regions"

    def __init__(self, originals: list[VolumeData], scored: list[VolumeData], tf: TransferFunction,
                 settings: Settings, value_range: tuple[float, float]):  # fmt: skip
        self.originals, self.scored = originals, scored
        self.tf, self.settings, self.value_range = tf, settings, value_range

    @abstractmethod
    def fields(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(opacity, 1/W) of each scored step in turn, opacity for the original's voxel length."""

    @abstractmethod
    def budget(self, kept: int = 0, views: int = 0) -> int:
        """Most atoms in the JS matrix; ``kept`` voxels and ``views`` where known (0: not yet)."""

    @abstractmethod
    def nothing_to_score(self) -> ViewselError:
        """The error when no step keeps a voxel."""

    @abstractmethod
    def masses(self, plan: AtomPlan, views: int) -> SummedMasses:
        """What gathers the views' atom masses for the JS matrix."""

    def resolved(self, budget: int, masses: SummedMasses) -> dict:
        """This run's own entries in the Result's ``settings`` (``js_error``: the JS matrix's estimated error in
        bits, 0 when exact, None when unknown)."""
        error = None if masses.error is None else float(f"{masses.error:.2g}")
        return {"atom_budget": budget, "js_method": masses.method, "js_error": error, "importance": None}

    def notes(self, kept_counts: list[int]) -> list[str]:
        return list(self.scored[0].notes)

    def section(self, entropy: np.ndarray, sphere: ViewSphere, kept_counts: list[int]) -> SeriesSection | None:
        """What a series adds to the Result (``entropy`` is (steps, views)); None for a single volume."""
        return None


class SingleVolume(FieldProvider):
    """One volume: a series of one step with the static noteworthiness, optionally weighted by importance."""

    def __init__(self, volume: VolumeData, tf: TransferFunction, settings: Settings, backend: VisibilityBackend,
                 importance: VolumeData | None = None, *, scored: VolumeData | None = None,
                 value_range: tuple[float, float] | None = None):  # fmt: skip
        """``scored`` and ``value_range`` where they were found elsewhere already (by the workers of a cluster)."""
        if scored is None:
            scored = scored_copy(volume, settings, backend)
            if importance is not None and scored is not volume:
                importance = downsample(importance, max(scored.shape))
        self.importance = importance
        self.backend = backend  # what the default atom budget leaves room for (a cluster's client: None, told it)
        value_range = (tf.value_range or volume.extremes()) if value_range is None else value_range
        super().__init__([volume.original()], [scored], tf, settings, value_range)
        self._fields: tuple[np.ndarray, np.ndarray] | None = None

    def fields(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        if self._fields is None:  # computed once and held: one step's fields are affordable
            weights = None if self.importance is None else self.importance.data
            self._fields = prepare_fields(self.scored[0], self.tf, self.settings, weights, self.value_range)
        yield self._fields

    def budget(self, kept: int = 0, views: int = 0) -> int:
        """The user's budget, else the default from what the JS matrix may cost beside the sweep, no larger than
        the masses that fit beside the fields (and the backend's copies of them)."""
        if self.settings.atom_budget:
            return self.settings.atom_budget
        shape = self.scored[0].shape
        least = default_atom_budget(int(np.prod(shape)))
        fit = _atoms_that_fit(shape, views, self.backend)
        return max(least, min(default_atom_budget(int(np.prod(shape)), views, kept), fit))

    def nothing_to_score(self) -> ViewselError:
        opacity, _ = next(self.fields())
        threshold = self.settings.opacity_threshold
        if self.importance is not None and (opacity >= threshold).any():
            return ViewselError(
                "the importance is 0 on every voxel the transfer function shows", self.importance.source
            )
        volume = self.scored[0]
        lo, hi = float(volume.data.min()), float(volume.data.max())
        if hi <= lo:
            return ViewselError(f"the volume is constant ({lo:g}): every value is equally common, nothing to score",
                                volume.source or None)  # fmt: skip
        return ViewselError(
            f"transfer function {self.tf.spec or self.tf.points} leaves no voxel with opacity >= {threshold:g} "
            f"over values {lo:g}..{hi:g}: nothing to score",
            volume.source or None,
        )

    def masses(self, plan: AtomPlan, views: int) -> SummedMasses:
        return ViewMasses(plan, views)

    def resolved(self, budget: int, masses: SummedMasses) -> dict:
        source = self.importance.source if self.importance is not None else None
        return super().resolved(budget, masses) | {"importance": source}


# ----------------------------------------------------------------------------- the skeleton's steps


@dataclass(frozen=True, eq=False)
class PreparedVolume:
    """One step ready for the backend: what it is opened on, and the atom plan its summaries are read by."""

    fields: VolumeFields
    plan: AtomPlan


@dataclass(frozen=True, eq=False)
class PreparedRun:
    """Everything resolved before the first view: the steps, the atom budget and plan, the voxels kept per step,
    and (a single volume's) the voxels coverage is measured on."""

    provider: FieldProvider
    budget: int
    plan: AtomPlan
    kept_counts: list[int]
    coverage: CoverageVoxels | None = None
    outline: np.ndarray | None = None  # what any step keeps, as tight framing fits it (``framing.kept_outline``)

    def volumes(self, atoms: bool = True) -> Iterator[PreparedVolume]:
        """Each step as the backend takes it; opacity swept per scored voxel (a downsampled voxel is longer).

        ``atoms`` False: one atom and no sampled voxels, for views scored without a JS matrix (``core.scoring``).
        """
        steps = zip(self.provider.fields(), self.provider.originals, self.provider.scored, strict=True)
        for (opacity, inverse), original, scored in steps:
            swept = rescaled_opacity(opacity, min(original.spacing), min(scored.spacing))
            if atoms:
                fields = VolumeFields(swept, scored.spacing, inverse, self.plan.block, self.plan.samples,
                                      self.plan.kept_blocks)  # fmt: skip
            else:
                fields = VolumeFields(swept, scored.spacing, inverse, max(scored.shape))
            yield PreparedVolume(fields, self.plan)


def prepare(
    provider: FieldProvider, sphere: ViewSphere, backend: VisibilityBackend
) -> Generator[Progress, None, PreparedRun]:
    """Check what the run can afford, then plan the atoms on the voxels any step keeps (one grid for all
    steps, so that masses add up over time)."""
    budget = provider.budget()
    first = provider.scored[0]
    check_memory(first.shape, sphere.count, budget, first.source, backend)
    yield Progress(0.0, "transfer function and noteworthiness")
    ever_kept = np.zeros(first.shape, dtype=bool)
    kept_counts = []
    for _, inverse in provider.fields():
        ever_kept |= inverse > 0
        kept_counts.append(int(np.count_nonzero(inverse)))
    if not ever_kept.any():
        raise provider.nothing_to_score()
    budget = provider.budget(int(np.count_nonzero(ever_kept)), sphere.count)  # now that the kept voxels are known
    plan = plan_atoms(ever_kept, budget, provider.samples and backend.supports_samples)
    check_js_time(sphere.count, plan.atoms)
    voxels = coverage_voxels(plan, inverse) if len(kept_counts) == 1 else None  # the one step's 1/W
    outline = kept_outline(ever_kept, first.spacing, first.origin)
    return PreparedRun(provider, budget, plan, kept_counts, voxels, outline)


def volume_radius(volume: VolumeData) -> float:
    """The radius of the sphere around the volume's box (object units): what camera distances are measured in."""
    return 0.5 * float(np.linalg.norm(volume.extent))
