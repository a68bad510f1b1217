# SPDX-License-Identifier: GPL-3.0-or-later
"""From a volume (or a series of them) and a transfer function to scored views, regions and a Result.

Every evaluation is one skeleton over a ``FieldProvider``, which gives the steps' fields (opacity and
1/W, one step at a time) and says how its run differs. A single volume (``SingleVolume``, here) is a
series of one step with the static noteworthiness; a time series (``timevarying.VolumeSeries``) gives
each step's opacity and conditional 1/W. The skeleton's steps can be called one by one:

    prepare(provider, sphere, backend) -> PreparedRun      (scored copies, budget, atom plan)
    PreparedRun.volumes()              -> PreparedVolume   (one step's backend fields, per step)
    sweep_views(backend, run, sphere)  -> ViewScores       (entropy per step and view, atom masses)
    view_distances(backend, scores)    -> the JS matrix
    view_measures(js, sphere, ...)     -> ViewMeasures     (likelihood, instability, regions)
    assemble_result(...)               -> Result

``evaluate`` (and ``timevarying.evaluate_series``) run them in turn as a generator: it yields
``Progress`` as it goes and returns the ``Result`` (``result = yield from evaluate(...)``, or
``run(evaluate(...))``). The CLI drains it; the Blender operator steps it from a modal timer so that
Esc can stop it between views. The visibility backend is passed in: the core knows only its contract
(``gpu.base.VisibilityBackend``).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Generator, Iterator
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..gpu.base import VisibilityBackend, VolumeFields
from ..gpu.numpy_backend import LAYOUT_CACHE_BYTES
from . import measures
from .atoms import AtomPlan, SummedMasses, ViewMasses, plan_atoms
from .coverage import Coverage, CoverageVoxels, coverage_voxels
from .errors import ViewselError
from .formats.common import available_memory as _available_memory
from .framing import kept_outline
from .noteworthiness import inverse_noteworthiness, noteworthiness, value_information
from .options import OPTION_MARK, OptionError
from .partition import MAX_COVER_REGIONS, Partition, partition_covering, partition_views
from .progress import Progress, relay, run  # noqa: F401 - run drains evaluate(): part of this API
from .result import CoverageSummary, Result, SeriesSection, ViewRecord
from .settings import ExploreOptions, Settings, default_atom_budget
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .visibility import rescaled_opacity
from .volume import VolumeData, downsample

# Bytes of working memory per voxel: the float32 fields a run holds (data, opacity, 1/W, log transmittance),
# those alive while they are made (information, noteworthiness), the kept mask; and the numpy backend's
# per-axis copies (log transmittance and 1/W, rows padded: 8 bytes), of three axes, or of the axis swept and
# the next where three would not fit its cache (``LAYOUT_CACHE_BYTES``).
_BYTES_PER_VOXEL = 4 * 6 + 1
_BYTES_PER_VOXEL_AND_AXIS = 4 * 2
# Per atom and view: the float32 masses, and the summaries of the views in flight.
_BYTES_PER_ATOM_AND_VIEW = 4 * 2
# Seconds per atom and pair of views of the numpy JS matrix on a slow CPU core, to refuse runs that
# would take hours rather than start them.
_JS_SECONDS_PER_ATOM_PAIR = 2e-9
MAX_JS_SECONDS = 600  # ten minutes of view distances is the most a run may ask for
JS_ERROR_TARGET = 1e-3  # bits: a JS matrix estimated to miss the exact one by more says so in a note


# ----------------------------------------------------------------------------- what a run can afford


def check_memory(shape: tuple[int, int, int], views: int, budget: int, source: str) -> None:
    """Refuse a volume that cannot fit, and say what --max-resolution would."""
    available = _available_memory()
    if available is None:
        return
    voxels = int(np.prod(shape))
    needed = _needed_memory(voxels, views, budget)
    if needed <= available:
        return
    # The longest axis that fits, shrunk as ``downsample`` shrinks the volume to it.
    edge = max(shape)
    while edge > 2 and _needed_memory(_downsampled_voxels(shape, edge), views, budget) > available:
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
    smaller = _downsampled_voxels(shape, 256)
    return OptionError(
        Settings.described_option("max_resolution"),
        f"{'x'.join(map(str, shape))} is {int(np.prod(shape)) / 1e6:.0f}M voxels, scored whole: expect a minute or "
        f"more on a CPU; {OPTION_MARK} 256 scores a copy {int(np.prod(shape)) / smaller:.0f} times smaller",
    )


def _downsampled_voxels(shape, edge: int) -> int:
    return int(np.prod([max(1, round(n * edge / max(shape))) for n in shape]))


def _needed_memory(voxels: int, views: int, budget: int) -> int:
    axes = 3 if 3 * _BYTES_PER_VOXEL_AND_AXIS * voxels <= LAYOUT_CACHE_BYTES else 2
    per_voxel = _BYTES_PER_VOXEL + axes * _BYTES_PER_VOXEL_AND_AXIS
    return voxels * per_voxel + views * min(budget, voxels) * _BYTES_PER_ATOM_AND_VIEW


def _atoms_that_fit(shape: tuple[int, int, int], views: int) -> int:
    """The most atoms whose masses fit in the memory left beside the fields (unbounded where it is not known)."""
    available = _available_memory()
    if available is None or views < 1:
        return 1 << 62
    voxels = int(np.prod(shape))
    return max(0, (available - _needed_memory(voxels, views, 0)) // (views * _BYTES_PER_ATOM_AND_VIEW))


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
        value_range = tf.resolved_range(volume.data) if value_range is None else value_range
        super().__init__([volume], [scored], tf, settings, value_range)
        self._fields: tuple[np.ndarray, np.ndarray] | None = None

    def fields(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        if self._fields is None:  # computed once and held: one step's fields are affordable
            weights = None if self.importance is None else self.importance.data
            self._fields = prepare_fields(self.scored[0], self.tf, self.settings, weights, self.value_range)
        yield self._fields

    def budget(self, kept: int = 0, views: int = 0) -> int:
        """The user's budget, else the default from what the JS matrix may cost beside the sweep, no larger than
        the masses that fit beside the fields."""
        if self.settings.atom_budget:
            return self.settings.atom_budget
        shape = self.scored[0].shape
        least = default_atom_budget(int(np.prod(shape)))
        return max(least, min(default_atom_budget(int(np.prod(shape)), views, kept), _atoms_that_fit(shape, views)))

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
    check_memory(first.shape, sphere.count, budget, first.source)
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


@dataclass(frozen=True, eq=False)
class ViewScores:
    """What the sweeps gave: ``entropy`` (steps, views), and the atom masses gathered for the JS matrix."""

    entropy: np.ndarray
    masses: SummedMasses

    @property
    def total(self) -> np.ndarray:
        """Each view's entropy summed over the steps (a single volume's: its entropy)."""
        return self.entropy.sum(axis=0)


def sweep_views(backend: VisibilityBackend, prepared: PreparedRun, sphere: ViewSphere, seen=None):
    """Open the backend on each step and stream its summaries into a ``ViewScores`` (a sub-generator).

    ``seen``: the views as the backend takes them, one per direction of the sphere (``Projection.views``);
    None: the directions, orthographic.
    """
    steps, views = len(prepared.provider.scored), sphere.count
    seen = sphere.directions if seen is None else seen
    entropy = np.zeros((steps, views))
    masses = prepared.provider.masses(prepared.plan, views)
    for i, volume in enumerate(prepared.volumes()):
        backend.open(volume.fields)
        order = backend.sweep_order(seen)
        ordered = [seen[j] for j in order]
        for done, (j, summary) in enumerate(zip(order, backend.summaries(ordered), strict=True)):
            entropy[i, j] = summary.entropy
            masses.add(j, summary)
            where = f"view {done + 1}/{views}" if steps == 1 else f"step {i + 1}/{steps}, view {done + 1}/{views}"
            yield Progress(0.9 * (i * views + done + 1) / (steps * views), where)
    return ViewScores(entropy, masses)


def view_distances(backend: VisibilityBackend, scores: ViewScores):
    """The JS matrix between the views, on the backend's ``js_matrix_steps``: a generator of fractions done."""
    return (yield from scores.masses.js_steps(backend.js_matrix_steps))


@dataclass(frozen=True)
class ViewMeasures:
    """What the JS matrix says about each view, and the regions."""

    likelihood_threshold: float
    separation: float
    likelihood: np.ndarray
    instability: np.ndarray
    partition: Partition
    coverage: CoverageSummary | None = None
    notes: tuple[str, ...] = ()


def view_measures(
    js: np.ndarray, sphere: ViewSphere, score: np.ndarray, settings: Settings, seen: Coverage | None = None
) -> ViewMeasures:
    """Likelihood, instability and regions from the JS matrix; ``score`` ranks views (their entropy); ``seen``:
    what each view sees of the noteworthy voxels (``core.coverage``; None for a series)."""
    threshold = measures.auto_threshold(js) if settings.likelihood_threshold is None else settings.likelihood_threshold
    separation = threshold if settings.separation is None else settings.separation
    likely = measures.likelihood(js, threshold)
    options = dict(mode=settings.representative, separation=separation, angular_weight=settings.angular_weight)
    notes = ()
    if settings.cover is None:
        partition = partition_views(js, sphere.directions, score, likely, settings.regions(sphere.count), seen=seen,
                                    **options)  # fmt: skip
    elif seen is None:
        raise OptionError(Settings.described_option("cover"), f"{OPTION_MARK} needs the coverage of a single volume")
    else:
        partition, reached = partition_covering(js, sphere.directions, score, settings.cover, seen,
                                                angular_weight=settings.angular_weight)  # fmt: skip
        if not reached:
            notes = (f"--cover {settings.cover:g}: {seen.summary(partition.representatives).sentence(sphere.count)}, "
                     f"as many as good views (entropy at or above the median) apart from each other reach, "
                     f"up to {MAX_COVER_REGIONS}",)  # fmt: skip
    instability = measures.instability(js, sphere.neighbours())
    summary = None if seen is None else seen.summary(partition.representatives)
    return ViewMeasures(threshold, separation, likely, instability, partition, summary, notes)


def resolved_settings(
    settings: Settings, sphere: ViewSphere, tf: TransferFunction, value_range, found: ViewMeasures, block, atoms
) -> dict:
    """Every option of a run as it was resolved, for the Result's ``settings``."""
    return asdict(settings) | {
        "sphere": sphere.spec,
        "views": sphere.count,
        "transfer_function": tf.spec or ",".join(f"{p:g}:{a:g}" for p, a in tf.points),
        "tf_points": [list(p) for p in tf.points],
        "tf_range": list(value_range),
        "likelihood_threshold": found.likelihood_threshold,
        "separation": found.separation,
        "partitions": len(found.partition.representatives),
        "atom_block": block,
        "atoms": atoms,
    }


def view_records(
    sphere: ViewSphere, entropy: np.ndarray, found: ViewMeasures, per_step: np.ndarray | None = None
) -> list[ViewRecord]:
    """One ViewRecord per view; ``per_step`` (steps, views), for a series, gives each its conditional entropies."""
    return [
        ViewRecord(
            direction=[float(c) for c in sphere.directions[v]],
            entropy=float(entropy[v]),
            likelihood=float(found.likelihood[v]),
            instability=None if np.isnan(found.instability[v]) else float(found.instability[v]),
            partition=int(found.partition.labels[v]),
            conditional_entropy=None if per_step is None else [float(h) for h in per_step[:, v]],
            total_entropy=None if per_step is None else float(entropy[v]),
        )
        for v in range(sphere.count)
    ]


@dataclass(frozen=True)
class Outcome:
    """What a run found, for ``assemble_result``: the scores, the measures, a series' section, where it ran."""

    scores: ViewScores
    found: ViewMeasures
    section: SeriesSection | None
    backend: str
    failure: str | None = None  # why the backend fell back to numpy (or to numpy's passes)


def assemble_result(prepared: PreparedRun, sphere: ViewSphere, outcome: Outcome, timings: dict) -> Result:
    """The Result of a run; a series' views carry their conditional entropies and its section rides along."""
    provider, scores = prepared.provider, outcome.scores
    first, scored = provider.originals[0], provider.scored[0]
    total = scores.total
    settings = resolved_settings(
        provider.settings, sphere, provider.tf, provider.value_range, outcome.found, prepared.plan.block,
        scores.masses.atoms,
    ) | provider.resolved(prepared.budget, scores.masses)  # fmt: skip
    notes = provider.notes(prepared.kept_counts)
    if scores.masses.error is not None and scores.masses.error > JS_ERROR_TARGET:
        notes.append(
            f"the view distances (JS) are within about {scores.masses.error:.1g} bits of exact, short of "
            f"{JS_ERROR_TARGET:g}: a larger --atom-budget (now {prepared.budget}) brings them closer"
        )
    if outcome.failure:
        notes.append(f"numpy finished the run: {outcome.failure}")
    notes.extend(outcome.found.notes)
    per_step = None if outcome.section is None else scores.entropy
    return Result(
        source=first.source,
        shape=list(first.shape),
        spacing=list(first.spacing),
        settings=settings,
        backend=outcome.backend,
        views=view_records(sphere, total, outcome.found, per_step),
        representatives=outcome.found.partition.representatives.tolist(),  # region order: by the representative kind
        best=int(np.argmax(total)),
        timings=timings,
        scored_shape=list(scored.shape) if scored is not first else None,
        notes=notes,
        center=[float(c) for c in first.center],
        extent=[float(e) for e in first.extent],
        series=outcome.section,
        coverage=outcome.found.coverage,
        outline=None if prepared.outline is None else prepared.outline.tolist(),
    )


def measured_views(prepared: PreparedRun, sphere: ViewSphere, scores: ViewScores, js, timings: dict):
    """The views' measures and regions (and a series' section) from the JS matrix, timed as ``regions``."""
    provider = prepared.provider
    clock = time.perf_counter()
    yield Progress(0.97, provider.measures_message)
    seen = None if prepared.coverage is None else Coverage.of(scores.masses, prepared.coverage)
    found = view_measures(js, sphere, scores.total, provider.settings, seen)
    section = provider.section(scores.entropy, sphere, prepared.kept_counts)
    timings["regions"] = time.perf_counter() - clock
    return found, section


def score_views(
    provider: FieldProvider, sphere: ViewSphere, backend: VisibilityBackend, started: float,
    explore: ExploreOptions = ExploreOptions(),
) -> Generator[Progress, None, Result]:  # fmt: skip
    """The skeleton: prepare, sweep, JS matrix, measures, Result (``started``: when the run began, for timings).

    ``explore``: how the views are seen (orthographic or perspective) and what the Result adds for exploring
    (``core.refine.explore``: refined representatives, starting points).
    """
    timings: dict[str, float] = {}
    prepared = yield from prepare(provider, sphere, backend)
    timings["prepare"] = time.perf_counter() - started

    clock = time.perf_counter()
    seen = explore.seen(sphere.directions, volume_radius(provider.originals[0]))
    with backend:
        scores = yield from sweep_views(backend, prepared, sphere, seen)
        timings["visibility"] = time.perf_counter() - clock

        clock = time.perf_counter()
        yield Progress(0.9, "view distances")
        js = yield from relay(view_distances(backend, scores), lambda f: Progress(0.9 + 0.07 * f, "view distances"))
        ran_on, failure = backend.name, backend.failure  # after the JS: a GPU backend may have fallen back by then
    timings["js_matrix"] = time.perf_counter() - clock

    found, section = yield from measured_views(prepared, sphere, scores, js, timings)
    result = assemble_result(prepared, sphere, Outcome(scores, found, section, ran_on, failure), timings)
    result.settings |= explore.resolved()
    if explore.refine or explore.starting_points:
        from .refine import explore_result

        clock = time.perf_counter()
        yield from explore_result(prepared, backend, result, explore)
        timings["explore"] = time.perf_counter() - clock
    timings["total"] = sum(timings.values())
    return result


def volume_radius(volume: VolumeData) -> float:
    """The radius of the sphere around the volume's box (object units): what camera distances are measured in."""
    return 0.5 * float(np.linalg.norm(volume.extent))


def perspective_backend(backend: VisibilityBackend, explore: ExploreOptions, log) -> VisibilityBackend:
    """The backend, or numpy where it cannot see in perspective (``log`` gets the one-line note; the backend
    handed over is closed)."""
    if not explore.perspective or backend.supports_perspective:
        return backend
    from ..gpu.numpy_backend import NumpyBackend

    log(f"the {backend.name} backend has no perspective visibility: numpy scores the views")
    backend.close()
    return NumpyBackend()


def evaluate(
    volume: VolumeData,
    tf: TransferFunction,
    sphere: ViewSphere,
    backend: VisibilityBackend,
    settings: Settings = Settings(),
    importance: VolumeData | None = None,
    explore: ExploreOptions = ExploreOptions(),
) -> Generator[Progress, None, Result]:
    """Score every view of ``sphere``; see the module docstring for how to drive it."""
    started = time.perf_counter()
    settings.check(sphere.count)
    explore.check_values()
    notes: list[str] = []
    backend = perspective_backend(backend, explore, notes.append)
    provider = SingleVolume(volume, tf, settings, backend, importance)
    result = yield from score_views(provider, sphere, backend, started, explore)
    result.notes[:0] = notes
    return result
