# SPDX-License-Identifier: GPL-3.0-or-later
"""What the workers of a Dask cluster run for ``runs.cluster``: each task redoes one part of a local run.

Workers read the files themselves, from the path the client gave (a file system every machine shares);
what travels back is small: a step's facts (its grid, names, value range), its kept voxels as bits, or
per-view sums with the atom masses on the plan's kept blocks only. Every part is computed by the same
functions a local run calls (``SingleVolume``, ``VolumeSeries``, ``prepare``, the backend's ``summaries``
and ``js_matrix_steps``), in the same order, so that the numbers agree with a local run's to the last bits.

A worker process keeps, between the tasks of a run, its recent reads, a single volume's prepared fields
(the volume is read once per worker, whichever of its tasks comes first) and one backend per task thread.
A task is a plain function of plain, picklable arguments (Dask is asked only for a worker's threads).
"""

from __future__ import annotations

import functools
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..core.atoms import AtomPlan, plan_atoms
from ..core.backend import ViewSummary, VisibilityBackend
from ..core.coverage import CoverageVoxels
from ..core.errors import ViewselError
from ..core.framing import kept_outline
from ..core.preparation import PreparedRun, SingleVolume, check_memory, prepare, scored_copy, step_opacity
from ..core.progress import run
from ..core.result import Result
from ..core.settings import SeriesOptions, Settings
from ..core.timevarying import VolumeSeries, conditional_fields
from ..core.transfer_function import TransferFunction
from ..core.view_sphere import ViewSphere
from ..core.volume import VolumeData

RECENT_READS = 3  # volumes a worker keeps read: a step's task reads the step before it, which the last one read


@dataclass(frozen=True, eq=False)
class TaskContext:
    """What every task of one run needs: the run's id (it keys the workers' caches) and its settings.

    (Not ``scene.evaluation.Job``, the steppable run of a Blender operator; a task's context is called ``job``.)
    """

    run: str
    tf: TransferFunction
    sphere: ViewSphere
    settings: Settings
    options: SeriesOptions | None
    backend: str  # the visibility backend each worker starts (``gpu.select_backend``)
    threads: int | None  # numpy threads per task; None: the worker's cores over its task threads


# ----------------------------------------------------------------------------- what travels


@dataclass(frozen=True)
class StepSource:
    """Where a worker reads one step: a file, a ``step`` of a 4D file, or a step of a file holding a whole
    series (``whole``: NetCDF, read whole and kept). ``reading`` are ``read_volume``'s keywords."""

    path: str
    step: int | None = None
    whole: bool = False
    reading: tuple[tuple[str, object], ...] = ()

    @property
    def file(self) -> StepSource:
        """What one read gives: this step, or the whole series of a file that holds one."""
        return replace(self, step=None) if self.whole else self

    def read(self) -> list[VolumeData]:
        """The volumes one read of this source gives: one, or every step of a whole-series file."""
        from ..core import series
        from ..core.formats import read_volume

        if self.whole:
            return series.read_series(self.path, **dict(self.reading))
        return [read_volume(self.path, step=self.step, **dict(self.reading))]

    def pick(self, volumes: list[VolumeData]) -> VolumeData:
        return volumes[self.step if self.whole else 0]


@dataclass(frozen=True)
class VolumeFacts:
    """A volume without its voxels: what a Result says about it."""

    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    name: str
    source: str
    step: int | None
    origin: tuple[float, float, float]
    notes: tuple[str, ...]

    @classmethod
    def of(cls, volume: VolumeData) -> VolumeFacts:
        v = volume
        return cls(v.shape, v.spacing, v.name, v.source, v.step, v.origin, v.notes)

    def hollow(self) -> VolumeData:
        """A stand-in with this grid, names and notes, and no voxels (one zero, broadcast): for the Result."""
        data = np.broadcast_to(np.zeros((), dtype=np.float32), self.shape)
        return VolumeData(data, self.spacing, self.name, self.source, self.step, self.origin, self.notes)


@dataclass(frozen=True)
class StepFacts:
    """One step as read: the original, the copy scored (None: the original itself), its values' min and max."""

    original: VolumeFacts
    scored: VolumeFacts | None
    extremes: tuple[float, float] | None = None

    def volumes(self) -> tuple[VolumeData, VolumeData]:
        """(original, scored) stand-ins; the same object twice when the original is scored as it is."""
        original = self.original.hollow()
        return original, original if self.scored is None else self.scored.hollow()


@dataclass(frozen=True, eq=False)
class KeptVoxels:
    """Which voxels some steps keep (bits, ``np.packbits`` of the flat mask), and how many each step keeps."""

    counts: dict[int, int]
    bits: np.ndarray
    shape: tuple[int, int, int]

    def mask(self) -> np.ndarray:
        size = int(np.prod(self.shape))
        return np.unpackbits(self.bits, count=size).astype(bool).reshape(self.shape)


@dataclass(frozen=True, eq=False)
class ViewSums:
    """The summaries of some views as they travel: their sums, and atom masses on the plan's kept blocks only."""

    views: np.ndarray
    sigma: np.ndarray
    u_log_u: np.ndarray
    atom_mass: np.ndarray  # (views, kept blocks), the backend's dtype
    sample_mass: np.ndarray | None
    backend: str
    failure: str | None

    @classmethod
    def of(cls, views, summaries: list[ViewSummary], backend: VisibilityBackend) -> ViewSums:
        samples = None if summaries[0].sample_mass is None else np.stack([s.sample_mass for s in summaries])
        return cls(
            np.asarray(views, dtype=np.intp),
            np.array([s.sigma for s in summaries], dtype=np.float64),
            np.array([s.u_log_u for s in summaries], dtype=np.float64),
            np.stack([s.atom_mass for s in summaries]),
            samples,
            backend.name,
            backend.failure,
        )

    def summaries(self):
        """(view, ViewSummary) as the backend gave them (masses at the plan's kept blocks)."""
        for k, view in enumerate(self.views):
            samples = None if self.sample_mass is None else self.sample_mass[k]
            yield int(view), ViewSummary(float(self.sigma[k]), float(self.u_log_u[k]), self.atom_mass[k], samples)


@dataclass(frozen=True, eq=False)
class PreparedFacts:
    """A single volume prepared on a worker: its facts, what ``prepare`` resolved, and the backend's sweep order."""

    volume: StepFacts
    importance: VolumeFacts | None
    value_range: tuple[float, float]
    budget: int
    plan: AtomPlan
    kept_counts: list[int]
    order: np.ndarray
    coverage: CoverageVoxels | None = None
    outline: np.ndarray | None = None  # what tight framing fits (``framing.kept_outline``)


# ----------------------------------------------------------------------------- a worker's caches


def cores() -> int:
    """The cores this process may run on (a batch system's share of the machine), else the machine's."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _start_backend(name: str, threads: int | None) -> VisibilityBackend:
    from ..gpu import NumpyBackend, select_backend

    if threads is None:
        try:
            from distributed import get_worker

            threads = max(1, cores() // get_worker().state.nthreads)
        except (ImportError, ValueError):  # not on a worker (a task called directly)
            threads = None
    if name == "numpy":  # NOTE: a task's views lie mostly across one axis: its layouts are built as needed
        return NumpyBackend(threads, ahead=False)
    return select_backend(name, log=lambda message: None)[0]


class _WorkerCache:
    """What a worker process keeps between tasks: recent reads, one run's prepared volume, a backend per thread."""

    def __init__(self):
        self.lock = threading.Lock()
        self.reads: OrderedDict[StepSource, list[VolumeData]] = OrderedDict()
        self.prepared: dict[str, PreparedRun] = {}
        self.local = threading.local()
        self.opened_on: dict[int, tuple[str, VisibilityBackend]] = {}  # thread -> (run, backend opened on its volume)

    def read(self, source: StepSource) -> VolumeData:
        key = source.file
        with self.lock:
            volumes = self.reads.get(key)
            if volumes is not None:
                self.reads.move_to_end(key)
        if volumes is None:
            volumes = key.read()
            with self.lock:
                self.reads[key] = volumes
                while len(self.reads) > RECENT_READS:
                    self.reads.popitem(last=False)
        return source.pick(volumes)

    def backend(self, job: TaskContext) -> VisibilityBackend:
        """This thread's backend of the kind the job asks for (a GPU context is worth keeping)."""
        backends = self.local.__dict__.setdefault("backends", {})
        key = (job.backend, job.threads)
        if key not in backends:
            backends[key] = _start_backend(job.backend, job.threads)
        return backends[key]

    def prepared_volume(self, job: TaskContext, read, read_importance) -> PreparedRun:
        """The run's single volume, prepared as a local run prepares it."""
        # NOTE: built under the lock: the volume is read once per worker, by whichever task comes first.
        with self.lock:
            if job.run not in self.prepared:
                self.prepared.clear()  # one run's volume at a time
                self.prepared[job.run] = self._prepare(job, read, read_importance)
            return self.prepared[job.run]

    def _prepare(self, job: TaskContext, read, read_importance) -> PreparedRun:
        volume = read()
        importance = None if read_importance is None else read_importance(volume)
        backend = self.backend(job)
        provider = SingleVolume(volume, job.tf, job.settings, backend, importance)
        return run(prepare(provider, job.sphere, backend))

    def opened(self, job: TaskContext, prepared: PreparedRun) -> VisibilityBackend:
        """This thread's backend opened on the run's single volume (opened once, kept for the run's other views)."""
        backend = self.backend(job)
        thread = threading.get_ident()
        if self.opened_on.get(thread, (None, None))[0] != job.run:
            backend.open(next(prepared.volumes()).fields)
            with self.lock:
                self.opened_on[thread] = (job.run, backend)
        return backend

    def forget(self, run_id: str) -> None:
        """Drop the run's volume and the reads; close the backends opened on its volume."""
        with self.lock:
            self.reads.clear()
            self.prepared.pop(run_id, None)
            done = [thread for thread, (run_of, _) in self.opened_on.items() if run_of == run_id]
            for thread in done:
                self.opened_on.pop(thread)[1].close()


CACHE = _WorkerCache()


def plain_errors(task: Callable) -> Callable:
    """A task whose ViewselError travels back as a plain ViewselError (message and file), whatever its subclass.

    NOTE: an exception travels pickled, and a subclass with its own constructor (``OptionError``) does not
    unpickle from its message alone.
    """

    @functools.wraps(task)
    def wrapped(*args):
        try:
            return task(*args)
        except ViewselError as error:
            if type(error) is ViewselError:
                raise
            raise ViewselError(error.message, error.path) from None

    return wrapped


# ----------------------------------------------------------------------------- the tasks


@plain_errors
def survey(job: TaskContext, source: StepSource) -> list[StepFacts]:
    """The facts of the step(s) one read of ``source`` gives: grid, names, values' min and max, scored copy."""
    backend = CACHE.backend(job)
    facts = []
    for volume in source.read():
        scored, original = scored_copy(volume, job.settings, backend), volume.original()
        facts.append(StepFacts(VolumeFacts.of(original), None if scored is original else VolumeFacts.of(scored),
                               volume.extremes()))  # fmt: skip
    return facts


class OneStep(VolumeSeries):
    """Step ``current`` of a series, its fields as the whole series gives them: from ``conditional_fields``,
    given the opacity of the step before (all a task needs of it)."""

    def __init__(self, job: TaskContext, value_range, previous: StepSource | None, current: StepSource):
        backend = CACHE.backend(job)
        super().__init__([CACHE.read(current)], job.tf, job.settings, job.options, backend, value_range=value_range)
        self.previous = None if previous is None else scored_copy(CACHE.read(previous), job.settings, backend)

    def fields(self):
        before = None if self.previous is None else step_opacity(self.previous, self.tf, self.value_range)
        yield conditional_fields(self.scored[0], before, self.tf, self.value_range, self.settings, self.options)


@plain_errors
def kept_voxels(
    job: TaskContext, value_range, index: int, previous: StepSource | None, current: StepSource
) -> KeptVoxels:
    """The voxels step ``index`` keeps (given the step before it), as bits."""
    provider = OneStep(job, value_range, previous, current)
    (scored,) = provider.scored
    check_memory(scored.shape, job.sphere.count, provider.budget(), scored.source, CACHE.backend(job))
    ((_, inverse),) = provider.fields()
    kept = inverse > 0
    return KeptVoxels({index: int(np.count_nonzero(kept))}, np.packbits(kept.ravel()), kept.shape)


def union(*parts: KeptVoxels) -> KeptVoxels:
    """The voxels any of ``parts`` keeps."""
    bits = parts[0].bits.copy()
    for part in parts[1:]:
        bits |= part.bits
    counts = {step: count for part in parts for step, count in part.counts.items()}
    return KeptVoxels(counts, bits, parts[0].shape)


@dataclass(frozen=True, eq=False)
class Planned:
    """The atom plan on the voxels any step keeps (None when none does), and how many each step keeps."""

    atoms: AtomPlan | None
    kept_counts: list[int]
    outline: np.ndarray | None = None  # what tight framing fits (``framing.kept_outline``)


@plain_errors
def plan(job: TaskContext, kept: KeptVoxels, budget: int, samples: bool, spacing, origin) -> Planned:
    """Plan the atoms as ``preparation.prepare`` does, on the union of every step's kept voxels (on a grid of
    ``spacing`` and ``origin``, for the outline tight framing fits)."""
    counts = [kept.counts[step] for step in sorted(kept.counts)]
    mask = kept.mask()
    if not mask.any():
        return Planned(None, counts)
    atoms = plan_atoms(mask, budget, samples and CACHE.backend(job).supports_samples)
    return Planned(atoms, counts, kept_outline(mask, spacing, origin))


@plain_errors
def sweep_step(
    job: TaskContext, value_range, planned: Planned, previous: StepSource | None, current: StepSource
) -> ViewSums:
    """Every view of one step, as the local run sweeps it: in the backend's order, then sorted back."""
    atoms = planned.atoms
    provider = OneStep(job, value_range, previous, current)
    (volume,) = PreparedRun(provider, provider.budget(), atoms, [0]).volumes()
    directions = job.sphere.directions
    with CACHE.backend(job) as backend:  # closed after: frees the step's fields
        backend.open(volume.fields)
        order = backend.sweep_order(directions)
        summaries = list(backend.summaries(directions[order]))
        return ViewSums.of(order, summaries, backend)


@plain_errors
def prepare_volume(job: TaskContext, read, read_importance) -> PreparedFacts:
    """A single volume read and prepared on this worker (kept for the run's view tasks here)."""
    prepared = CACHE.prepared_volume(job, read, read_importance)
    order = CACHE.opened(job, prepared).sweep_order(job.sphere.directions)  # NOTE: it may depend on the volume
    provider = prepared.provider
    (original,), (scored,) = provider.originals, provider.scored
    facts = StepFacts(VolumeFacts.of(original), None if scored is original else VolumeFacts.of(scored))
    importance = None if provider.importance is None else VolumeFacts.of(provider.importance)
    return PreparedFacts(
        facts,
        importance,
        provider.value_range,
        prepared.budget,
        prepared.plan,
        prepared.kept_counts,
        order,
        prepared.coverage,
        prepared.outline,
    )


@plain_errors
def sweep_views(job: TaskContext, read, read_importance, views: np.ndarray) -> ViewSums:
    """Some views of the run's single volume (in the backend's sweep order), read once per worker."""
    prepared = CACHE.prepared_volume(job, read, read_importance)
    backend = CACHE.opened(job, prepared)
    summaries = list(backend.summaries(job.sphere.directions[views]))
    return ViewSums.of(views, summaries, backend)


@plain_errors
def js_part(job: TaskContext, probabilities: np.ndarray) -> np.ndarray:
    """The JS matrix over some atoms: a partial matrix, which adds up with the others' to the whole."""
    return run(CACHE.backend(job).js_matrix_steps(probabilities))


@plain_errors
def evaluate_whole(job: TaskContext, read) -> Result:
    """One volume evaluated whole on this worker, as a local run would (for a batch of volumes)."""
    from ..core.pipeline import evaluate

    with CACHE.backend(job) as backend:
        return run(evaluate(read(), job.tf, job.sphere, backend, job.settings))


def forget(run_id: str) -> None:
    """Drop what this worker keeps for the run (``Client.run`` calls it on every worker at the end)."""
    CACHE.forget(run_id)
