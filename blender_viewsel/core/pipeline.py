# SPDX-License-Identifier: GPL-3.0-or-later
"""From a volume (or a series of them) and a transfer function to scored views, regions and a Result: the run.

Every evaluation is one skeleton over a ``preparation.FieldProvider``, which gives the steps' fields
(opacity and 1/W, one step at a time) and says how its run differs (``preparation.SingleVolume``: one
volume; ``timevarying.VolumeSeries``: a time series). The skeleton's steps can be called one by one:

    prepare(provider, sphere, backend) -> PreparedRun      (scored copies, budget, atom plan)
    PreparedRun.volumes()              -> PreparedVolume   (one step's backend fields, per step)
    sweep_views(backend, run, sphere)  -> SweptViews       (entropy per step and view, atom masses)
    view_distances(backend, scores)    -> the JS matrix
    view_measures(js, sphere, ...)     -> ViewMeasures     (likelihood, instability, regions)
    assemble_result(...)               -> Result

``evaluate`` (and ``timevarying.evaluate_series``) run them in turn as a generator: it yields
``Progress`` as it goes and returns the ``Result`` (``result = yield from evaluate(...)``, or
``run(evaluate(...))``). The CLI drains it; the Blender operator steps it from a modal timer so that
Esc can stop it between views. The visibility backend is passed in: the core knows only its contract
(``core.backend.VisibilityBackend``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator
from dataclasses import asdict, dataclass

import numpy as np

from . import measures
from .atoms import SummedMasses
from .backend import ViewSummary, VisibilityBackend, check_perspective
from .coverage import Coverage
from .options import OPTION_MARK, OptionError
from .partition import MAX_COVER_REGIONS, Partition, partition_covering, partition_views
from .preparation import FieldProvider, PreparedRun, SingleVolume, prepare, volume_radius
from .progress import Progress, relay, run  # noqa: F401 - run drains evaluate(): part of this API
from .refine import explore_result
from .result import CoverageSummary, Result, SeriesSection, ViewRecord
from .settings import ExploreOptions, Settings
from .transfer_function import TransferFunction
from .view_measure import FROM_DISTANCES, SWEPT, VIEW_MEASURES, Distances
from .view_sphere import ViewSphere
from .volume import VolumeData

JS_ERROR_TARGET = 1e-3  # bits: a JS matrix estimated to miss the exact one by more says so in a note


@dataclass(frozen=True, eq=False)
class SweptViews:
    """What the sweeps gave: each sweep measure (``view_measure.SWEPT``) per step and view, (steps, views), and
    the atom masses gathered for the JS matrix. ``add`` folds in each view's summary as it comes."""

    swept: dict[str, np.ndarray]
    masses: SummedMasses

    @classmethod
    def empty(cls, prepared: PreparedRun, steps: int, views: int) -> SweptViews:
        swept = {measure.name: np.zeros((steps, views)) for measure in SWEPT}
        return cls(swept, prepared.provider.masses(prepared.plan, views))

    def add(self, step: int, view: int, summary: ViewSummary) -> None:
        """Fold in the summary of ``view`` at ``step``: its sweep measures, its atom masses."""
        for measure in SWEPT:
            self.swept[measure.name][step, view] = measure.of_summary(summary)
        self.masses.add(view, summary)

    @property
    def entropy(self) -> np.ndarray:
        """(steps, views): the view entropy of each step, which ranks the views (a series': conditional)."""
        return self.swept["entropy"]

    @property
    def total(self) -> np.ndarray:
        """Each view's entropy summed over the steps (a single volume's: its entropy)."""
        return self.entropy.sum(axis=0)


def sweep_views(backend: VisibilityBackend, prepared: PreparedRun, sphere: ViewSphere, seen=None):
    """Open the backend on each step and stream its summaries into a ``SweptViews`` (a sub-generator).

    ``seen``: the views as the backend takes them, one per direction of the sphere (``Projection.views``);
    None: the directions, orthographic.
    """
    steps, views = len(prepared.provider.scored), sphere.count
    seen = sphere.directions if seen is None else seen
    scores = SweptViews.empty(prepared, steps, views)
    for i, volume in enumerate(prepared.volumes()):
        backend.open(volume.fields)
        order = backend.sweep_order(seen)
        ordered = [seen[j] for j in order]
        for done, (j, summary) in enumerate(zip(order, backend.summaries(ordered), strict=True)):
            scores.add(i, j, summary)
            where = f"view {done + 1}/{views}" if steps == 1 else f"step {i + 1}/{steps}, view {done + 1}/{views}"
            yield Progress(0.9 * (i * views + done + 1) / (steps * views), where)
    return scores


def view_distances(backend: VisibilityBackend, scores: SweptViews):
    """The JS matrix between the views, on the backend's ``js_matrix_steps``: a generator of fractions done."""
    return (yield from scores.masses.js_steps(backend.js_matrix_steps))


@dataclass(frozen=True)
class ViewMeasures:
    """What the JS matrix says about each view (``values``: each distance measure, ``view_measure.FROM_DISTANCES``),
    and the regions."""

    likelihood_threshold: float
    separation: float
    values: dict[str, np.ndarray]
    partition: Partition
    coverage: CoverageSummary | None = None
    notes: tuple[str, ...] = ()
    seen: Coverage | None = None  # what each view sees of the noteworthy voxels (a single volume's)


def view_measures(
    js: np.ndarray, sphere: ViewSphere, score: np.ndarray, settings: Settings, seen: Coverage | None = None
) -> ViewMeasures:
    """The distance measures (likelihood, instability) and regions from the JS matrix; ``score`` ranks views;
    ``seen``: what each view sees of the noteworthy voxels (``core.coverage``; None for a series)."""
    threshold = measures.auto_threshold(js) if settings.likelihood_threshold is None else settings.likelihood_threshold
    separation = threshold if settings.separation is None else settings.separation
    distances = Distances(js, sphere.neighbours(), threshold)
    values = {measure.name: measure.of_distances(distances) for measure in FROM_DISTANCES}
    options = dict(mode=settings.representative, separation=separation, angular_weight=settings.angular_weight)
    notes = ()
    if settings.cover is None:
        partition = partition_views(js, sphere.directions, score, values["likelihood"], settings.regions(sphere.count),
                                    seen=seen, **options)  # fmt: skip
    elif seen is None:  # blocks without sampled voxels (a backend that reports no samples)
        raise OptionError(Settings.described_option("cover"), f"{OPTION_MARK} needs voxels reported one by one")
    else:
        partition, reached = partition_covering(js, sphere.directions, score, settings.cover, seen,
                                                angular_weight=settings.angular_weight)  # fmt: skip
        if not reached:
            notes = (f"--cover {settings.cover:g}: {seen.summary(partition.representatives).sentence(sphere.count)}, "
                     f"as many as good views (entropy at or above the median) apart from each other reach, "
                     f"up to {MAX_COVER_REGIONS}",)  # fmt: skip
    summary = None if seen is None else seen.summary(partition.representatives)
    return ViewMeasures(threshold, separation, values, partition, summary, notes, seen)


def resolved_settings(
    settings: Settings, sphere: ViewSphere, tf: TransferFunction, value_range, found: ViewMeasures, block, atoms
) -> dict:
    """Every option of a run as it was resolved, for the Result's ``settings``."""
    return asdict(settings) | {
        "sphere": sphere.spec,
        "views": sphere.count,
        "transfer_function": tf.text,
        "tf_points": [list(p) for p in tf.points],
        "tf_range": list(value_range),
        "likelihood_threshold": found.likelihood_threshold,
        "separation": found.separation,
        "partitions": len(found.partition.representatives),
        "atom_block": block,
        "atoms": atoms,
    }


def view_records(sphere: ViewSphere, scores: SweptViews, found: ViewMeasures, series: bool) -> list[ViewRecord]:
    """One ViewRecord per view: each view measure (a sweep measure summed over the steps); a ``series``' views
    carry their conditional entropies too."""
    per_view = {name: values.sum(axis=0) for name, values in scores.swept.items()} | found.values

    def measured(v: int) -> dict:
        values = {measure: float(per_view[measure.name][v]) for measure in VIEW_MEASURES}
        return {m.name: None if m.may_be_none and math.isnan(value) else value for m, value in values.items()}

    total = scores.total
    return [
        ViewRecord(
            direction=[float(c) for c in sphere.directions[v]],
            partition=int(found.partition.labels[v]),
            conditional_entropy=[float(h) for h in scores.entropy[:, v]] if series else None,
            total_entropy=float(total[v]) if series else None,
            **measured(v),
        )
        for v in range(sphere.count)
    ]


@dataclass(frozen=True)
class Outcome:
    """What a run found, for ``assemble_result``: the scores, the measures, a series' section, where it ran."""

    scores: SweptViews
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
    return Result(
        source=first.source,
        shape=list(first.shape),
        spacing=list(first.spacing),
        settings=settings,
        backend=outcome.backend,
        views=view_records(sphere, scores, outcome.found, outcome.section is not None),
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


def measured_views(prepared: PreparedRun, sphere: ViewSphere, scores: SweptViews, js, timings: dict):
    """The views' measures and regions (and a series' section) from the JS matrix, timed as ``regions``."""
    provider = prepared.provider
    clock = time.perf_counter()
    yield Progress(0.97, provider.measures_message)
    seen = None if prepared.coverage is None else Coverage.of(scores.masses, prepared.coverage)
    found = view_measures(js, sphere, scores.total, provider.settings, seen)
    section = provider.section(scores.entropy, sphere, prepared.kept_counts)
    timings["regions"] = time.perf_counter() - clock
    return found, section


def measured_run(provider: FieldProvider, sphere: ViewSphere, backend: VisibilityBackend):
    """The skeleton's steps one by one, without exploring: the Result, its ``ViewMeasures`` (with what each view
    sees, ``seen``) and the JS matrix, for measuring other sets of cameras against the run's (tests, benches)."""
    prepared = run(prepare(provider, sphere, backend))
    with backend:
        scores = run(sweep_views(backend, prepared, sphere))
        js = run(view_distances(backend, scores))
    found, section = run(measured_views(prepared, sphere, scores, js, {}))
    return assemble_result(prepared, sphere, Outcome(scores, found, section, backend.name), {}), found, js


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
        clock = time.perf_counter()
        yield from explore_result(prepared, backend, result, explore)
        timings["explore"] = time.perf_counter() - clock
    timings["total"] = sum(timings.values())
    return result


def evaluate(
    volume: VolumeData,
    tf: TransferFunction,
    sphere: ViewSphere,
    backend: VisibilityBackend,
    settings: Settings = Settings(),
    importance: VolumeData | None = None,
    explore: ExploreOptions = ExploreOptions(),
) -> Generator[Progress, None, Result]:
    """Score every view of ``sphere``; see the module docstring for how to drive it.

    ``backend`` must see in perspective where ``explore`` asks for it (``gpu.select_backend(perspective=True)``).
    """
    started = time.perf_counter()
    settings.check(sphere.count)
    explore.check_values()
    check_perspective(backend, explore.perspective)
    provider = SingleVolume(volume, tf, settings, backend, importance)
    return (yield from score_views(provider, sphere, backend, started, explore))
