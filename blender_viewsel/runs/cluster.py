# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation on a Dask cluster: the skeleton of ``pipeline``, its independent parts run as tasks.

``connect("tcp://HOST:8786")`` reaches a running Dask scheduler, ``connect("local:N")`` starts N worker
processes here; ``evaluate_volume`` and ``evaluate_series`` are generators like ``pipeline.evaluate``
(they yield ``Progress`` as tasks finish and return the ``Result``). How the work is split:

- a series: one task per step and pass. The workers read the files from the path given (every machine
  must see it at the same path). Pass 1 reads each file for its grid and its values' min and max (the
  series' value range); pass 2 finds the voxels each step keeps given the step before it, OR-ed as bits
  in a tree of tasks, and one task plans the atoms on their union; pass 3 sweeps every view of each step
  from its own two files. What comes back is a step's per-view sums and its atom masses on the kept blocks.
- a single volume: one task prepares it; then the views in groups, each on a worker that read the
  volume once (a group keeps the views a backend sweeps side by side together, so no sum changes).
- the JS matrix: chunks of atoms as tasks, scattered straight to the workers; their partial matrices
  add up to the whole. Chunk edges fall on multiples of ``ATOMS_PER_TASK``, so that every float32 sum is
  the one a local run takes; a pair whose partial sum rounded below 0 in some chunk (and was clipped
  there) is taken again over all the atoms.

The client gathers the per-view sums into the same ``SummedMasses`` a local run fills, in the same
order, and assembles the Result with ``pipeline``'s own steps: with ``--no-timings`` its JSON differs
from a local run's only in ``backend``, ``notes`` and ``settings.scheduler``. Dask reruns the tasks of a
worker that dies; chunks of atoms it held are scattered again. Stopping the generator (Ctrl-C) cancels
the run's tasks. The task functions are in ``cluster_tasks``.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
import uuid
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field, fields, is_dataclass

import numpy as np

from ..core.errors import USER_ERRORS, ViewselError
from ..core.options import Options, option
from ..core.pipeline import Outcome, SweptViews, assemble_result, measured_views
from ..core.preparation import PreparedRun, SingleVolume, check_js_time
from ..core.progress import Progress, relay
from ..core.result import Result
from ..core.settings import SeriesOptions, Settings
from ..core.transfer_function import TransferFunction
from ..core.view_sphere import ViewSphere
from . import cluster_tasks as tasks
from .cluster_tasks import StepSource, TaskContext

INSTALL = "pip install 'dask[distributed]'"
DEFAULT_TIMEOUT = 10.0
# Fewest atoms in a task of the JS matrix. NOTE: ``measures.js_matrix_steps`` sums float32 over chunks of
# 2^10 atoms once there are 2^14 or more (fewer atoms, smaller chunks): tasks that start on multiples of
# 2^14 and hold at least 2^14 atoms (the last one takes the rest) sum the very chunks one process sums.
ATOMS_PER_TASK = 1 << 14
GROUPS_PER_THREAD = 2  # view groups per worker thread, for a single volume: a slow worker is caught up
FAN_IN = 8  # kept-voxel bit masks OR-ed per task
MOST_LOCAL_WORKERS_PER_CORE = 4  # local:N beyond this only adds processes that fight for the cores
RESCATTERS = 3  # times a chunk of atoms is scattered again after the worker holding it died


@dataclass(frozen=True)
class ClusterOptions(Options):
    """Where the work runs: a Dask scheduler, or worker processes started here."""

    scheduler: str | None = option(
        None, "Scheduler", "run on a Dask cluster: tcp://HOST:8786 (a running `dask scheduler`), or local:N "
        f"(N worker processes here); needs {INSTALL}", automatic_means="this process", panel=False,
    )  # fmt: skip
    scheduler_timeout: float = option(
        DEFAULT_TIMEOUT, "Scheduler Timeout", "how long to wait for the scheduler and a first worker",
        greater_than=0.0, unit="seconds", panel=False,
    )  # fmt: skip


def _distributed():
    try:
        import distributed
    except ModuleNotFoundError:
        raise ViewselError(
            f"--scheduler needs Dask's distributed scheduler, which is not installed: {INSTALL}"
        ) from None
    return distributed


def _local_workers(scheduler: str) -> int | None:
    """N of ``local:N`` (``local``: one per core), None for a scheduler's address."""
    if scheduler != "local" and not scheduler.startswith("local:"):
        return None
    count = scheduler.partition(":")[2] or str(tasks.cores())
    if not (count.isascii() and count.isdigit()) or int(count) < 1:  # isdigit alone takes "²"
        raise ViewselError(f"--scheduler local:N needs a number of workers N >= 1, got {scheduler!r}")
    most = MOST_LOCAL_WORKERS_PER_CORE * tasks.cores()
    if int(count) > most:
        raise ViewselError(
            f"--scheduler {scheduler}: at most {most} worker processes here ({MOST_LOCAL_WORKERS_PER_CORE} per "
            f"core; each holds its own copy of the data): use a cluster (tcp://HOST:8786) for more"
        )
    return int(count)


@dataclass
class Cluster:
    """A client connected to a Dask scheduler; ``local`` is the cluster it started itself (``local:N``)."""

    client: object
    scheduler: str  # as the user named it: tcp://HOST:PORT or local:N
    local: object | None = None
    threads: int | None = None  # numpy threads per task; None: each worker's cores over its task threads
    # What the runs sent: bytes of data scattered and of results taken (``payload_bytes``), chunks of atoms
    # scattered again after a worker died (for ``make bench`` and the tests).
    counters: dict = field(default_factory=lambda: {"bytes to workers": 0, "bytes from workers": 0, "rescattered": 0})
    timeout: float = DEFAULT_TIMEOUT  # seconds without a worker before a run gives up

    @property
    def workers(self) -> int:
        return len(self.client.nthreads())

    @property
    def task_threads(self) -> int:
        """Tasks the cluster runs at once."""
        return max(1, sum(self.client.nthreads().values()))

    def job(self, tf, sphere, settings, options=None, backend="numpy") -> TaskContext:
        return TaskContext(uuid.uuid4().hex[:12], tf, sphere, settings, options, backend, self.threads)


@contextlib.contextmanager
def _quiet_logs():
    """Dask's own log lines (a worker lost, a task failed) stay out of the terminal: the run says what matters."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _started_quietly(start, *args, **kwargs):
    """``start(...)`` with Ctrl-C ignored, so the worker processes it spawns inherit that: a Ctrl-C at the
    terminal reaches this process alone, which stops them (no traceback from each)."""
    with contextlib.ExitStack() as stack:
        if threading.current_thread() is threading.main_thread():
            stack.callback(signal.signal, signal.SIGINT, signal.signal(signal.SIGINT, signal.SIG_IGN))
        return start(*args, **kwargs)


@contextlib.contextmanager
def connect(scheduler: str, timeout: float = DEFAULT_TIMEOUT) -> Iterator[Cluster]:
    """A ``Cluster`` on ``scheduler`` (tcp://HOST:PORT, or local:N to start N worker processes here)."""
    distributed = _distributed()
    count = _local_workers(scheduler)
    with _quiet_logs(), contextlib.ExitStack() as stack:
        local = None
        if count is not None:
            local = _started_quietly(distributed.LocalCluster,
                n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL,
            )  # fmt: skip
            stack.callback(local.close)
        try:
            # NOTE: results come straight from the workers, not through the scheduler (which falls back to
            # relaying them where a worker cannot be reached).
            client = distributed.Client(
                local or scheduler, timeout=timeout, set_as_default=False, direct_to_workers=True
            )  # fmt: skip
        except (OSError, ValueError, TypeError) as error:
            first = (str(error).strip().splitlines() or [type(error).__name__])[0]
            raise ViewselError(
                f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s ({first})"
            ) from None
        stack.callback(client.close)
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            raise ViewselError(
                f"the Dask scheduler at {scheduler} has no workers after {timeout:g} s: "
                f"start `dask worker {scheduler}` on each machine"
            ) from None
        threads = None if count is None else max(1, tasks.cores() // count)
        yield Cluster(client, scheduler, local, threads, timeout=timeout)


# ----------------------------------------------------------------------------- the tasks of one run


@contextlib.contextmanager
def connected(options: ClusterOptions, backend: str, log=print) -> Iterator[Cluster]:
    """``connect`` with the options checked, saying where the work goes (``log``)."""
    options.check_values()
    with connect(options.scheduler, options.scheduler_timeout) as cluster:
        log(f"scheduler: {options.scheduler}, {cluster.workers} workers; backend: {backend} on each")
        yield cluster


class Dropped(ViewselError):
    """A task the scheduler gave up: cancelled, or its input lost with a worker (scattered data is not rerun)."""


class _Completed:
    """The futures of an ``as_completed`` as they finish; a ViewselError once no worker is left for
    ``cluster.timeout`` seconds (the scheduler would wait for one forever)."""

    POLL = 0.02  # seconds between looks at the finished futures
    LOOK = 0.5  # seconds between asking the scheduler for its workers

    def __init__(self, waiting, cluster: Cluster):
        self.waiting, self.cluster = waiting, cluster

    def add(self, future) -> None:
        self.waiting.add(future)

    def __iter__(self):
        alone_since, looked = None, 0.0
        while not self.waiting.is_empty():
            if self.waiting.has_ready():
                alone_since = None
                yield from self.waiting.next_batch(block=False)
                continue
            now = time.monotonic()
            if now - looked >= self.LOOK:
                looked = now
                alone_since = None if self.cluster.client.nthreads() else alone_since or now
                if alone_since is not None and now - alone_since >= self.cluster.timeout:
                    raise ViewselError(
                        f"no Dask worker is left on {self.cluster.scheduler}: gave up after "
                        f"{self.cluster.timeout:g} s (--scheduler-timeout)"
                    )
            time.sleep(self.POLL)


class _Run:
    """The tasks of one run: submitted, waited on (yielding progress), their errors told as a local run tells
    them, and cancelled if the run stops early. Used as a context manager around the run."""

    def __init__(self, cluster: Cluster, job: TaskContext):
        self.cluster, self.client, self.job = cluster, cluster.client, job
        self.counters = cluster.counters
        self.distributed = _distributed()
        self.pending: set = set()  # futures whose results the run still wants: cancelled if it stops
        self.count = 0
        self.backends: set[str] = set()
        self.failure: str | None = None
        self.workers = cluster.workers

    def __enter__(self) -> _Run:
        self.quiet = _quiet_logs()
        self.quiet.__enter__()
        return self

    def __exit__(self, kind, error, trace) -> None:
        try:
            if self.pending:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(self.pending))
            with contextlib.suppress(Exception):
                self.client.run(tasks.forget, self.job.run, on_error="ignore")
        finally:
            self.pending.clear()
            self.quiet.__exit__(kind, error, trace)

    def submit(self, name: str, function: Callable, *args):
        self.count += 1
        future = self.client.submit(function, *args, key=f"viewsel-{name}-{self.count}-{self.job.run}")
        self.pending.add(future)
        return future

    def completed(self, futures: list):
        """``distributed.as_completed`` on this run's client (which is not Dask's default one), giving up when
        the cluster has had no worker for the scheduler timeout."""
        return _Completed(self.distributed.as_completed(futures, loop=self.client.loop), self.cluster)

    def result(self, future):
        """A finished future's result; its error as the run's (a ViewselError naming the file, as locally)."""
        self.pending.discard(future)
        for _ in self.completed([future]) if not future.done() else ():  # giving up if no worker is left
            pass
        try:
            value = future.result()
        except (*USER_ERRORS, self.distributed.KilledWorker, self.distributed.CancelledError) as error:
            # NOTE: the future keeps its error, and a traceback through the run's frames would keep the
            # future (and its result on a worker) alive after the run: the run raises a fresh error.
            error.__traceback__ = None
            raise self._told(error) from None
        self.counters["bytes from workers"] += payload_bytes(value)
        return value

    def _told(self, error: BaseException) -> BaseException:
        if isinstance(error, ViewselError):
            return ViewselError(error.message, error.path)
        if isinstance(error, ModuleNotFoundError):
            return ModuleNotFoundError(str(error), name=error.name)
        if isinstance(error, self.distributed.KilledWorker):
            return ViewselError(
                "Dask workers kept dying while running one task of this run (out of memory? see the workers' logs)"
            )
        return Dropped("the Dask scheduler dropped a task of this run (was it restarted?)")

    def results(self, futures: list, progress: Callable[[int], Progress]) -> Generator[Progress, None, list]:
        """Wait for ``futures``, yielding ``progress(done)`` as each finishes; their results, in order."""
        for done, future in enumerate(self.completed(futures), 1):
            if future.status != "finished":
                self.result(future)  # raises its error
            yield progress(done)
        return [self.result(future) for future in futures]

    def watch(self, futures: list, progress: Callable[[int], Progress]) -> Generator[Progress, None, None]:
        """Yield ``progress(done)`` as each of ``futures`` finishes, raising the first error, without taking
        the results. ``futures`` is emptied: a finished one is freed on its worker once its dependents have it."""
        waiting = self.completed(futures)
        futures.clear()
        for done, future in enumerate(waiting, 1):
            self.pending.discard(future)
            if future.status != "finished":
                self.result(future)
            yield progress(done)

    def fold(self, sums: tasks.ViewSums, scores: SweptViews, step: int) -> None:
        """Fold a task's sums into ``scores`` at ``step``; note which backend ran it (and why a GPU one fell back)."""
        self.backends.add(sums.backend)
        self.failure = self.failure or sums.failure
        for view, summary in sums.summaries():
            scores.add(step, view, summary)

    def label(self, backends: set[str] | None = None) -> str:
        """Where the run went: its workers' backends (``backends``, else every one its tasks told of)."""
        names = "/".join(sorted(self.backends if backends is None else backends)) or "numpy"
        return f"{names} on {self.workers} Dask worker{'s' if self.workers != 1 else ''}"

    def js_steps(self, probabilities: np.ndarray):
        """``measures.js_matrix_steps`` on the cluster: chunks of atoms as tasks, their partial matrices added up."""
        count = probabilities.shape[1]
        edges = [ATOMS_PER_TASK * k for k in range(atom_tasks(count))] + [count]
        chunks = [np.ascontiguousarray(probabilities[:, a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        parts = yield from relay(self._js_parts(chunks), lambda f: 0.9 * f)
        total = parts[0]
        for part in parts[1:]:
            total = total + part
        # NOTE: each part is clipped at 0 as a whole matrix is: where float32 rounding took a pair's sum over
        # a task's atoms below 0, the parts add up to a little more than the whole. Those pairs (a few, where
        # two views see some atoms alike) are taken again over all the atoms, their views' rows in one task.
        clipped = np.zeros(total.shape, dtype=bool)
        for part in parts if len(parts) > 1 else ():
            clipped |= part == 0.0
        np.fill_diagonal(clipped, False)
        if clipped.any():
            rows = np.flatnonzero(clipped.any(axis=0))
            (again,) = yield from relay(self._js_parts([probabilities[rows]]), lambda f: 0.9 + 0.1 * f)
            pairs = np.ix_(rows, rows)
            total[pairs] = np.where(clipped[pairs], again, total[pairs])
        return np.clip(total, 0.0, 2.0)

    def scatter(self, data: list) -> list:
        """``data`` sent straight to the workers (through the scheduler where they cannot be reached)."""
        self.counters["bytes to workers"] += sum(payload_bytes(item) for item in data)
        try:
            return self.client.scatter(data, hash=False, direct=True)
        except OSError:
            return self.client.scatter(data, hash=False, direct=False)

    def _js_parts(self, chunks: list[np.ndarray]):
        scattered = self.scatter(chunks)
        which = {self.submit("js", tasks.js_part, self.job, data): k for k, data in enumerate(scattered)}
        del scattered  # held by the tasks now: a chunk is freed on its worker once its part is done
        parts, rescattered = [None] * len(chunks), [0] * len(chunks)
        waiting = self.completed(list(which))
        for future in waiting:
            k = which.pop(future)
            try:
                parts[k] = self.result(future)
            except Dropped:
                # The worker holding the chunk (or its part) died: scattered data has no task to rerun it.
                if rescattered[k] == RESCATTERS:
                    raise
                rescattered[k] += 1
                self.counters["rescattered"] += 1
                (data,) = self.scatter([chunks[k]])
                again = self.submit("js", tasks.js_part, self.job, data)
                which[again] = k
                waiting.add(again)
                continue
            yield sum(part is not None for part in parts) / len(parts)
        return parts

    def mark(self, result: Result) -> Result:
        """The Result as a cluster made it: its scheduler in the settings, a note of where it ran."""
        result.settings["scheduler"] = self.cluster.scheduler
        result.notes.append(f"evaluated on the Dask cluster {self.cluster.scheduler} ({result.backend})")
        return result


def _finish(work: _Run, prepared: PreparedRun, scores: SweptViews, timings: dict) -> Generator[Progress, None, Result]:
    """View distances, measures and the Result, as ``pipeline.score_views`` ends a run."""
    sphere = work.job.sphere
    clock = time.perf_counter()
    yield Progress(0.9, "view distances")
    js = yield from relay(
        scores.masses.js_steps(work.js_steps), lambda f: Progress(between(0.9, 0.97, f), "view distances")
    )
    timings["js_matrix"] = time.perf_counter() - clock
    found, section = yield from measured_views(prepared, sphere, scores, js, timings)
    timings["total"] = sum(timings.values())
    outcome = Outcome(scores, found, section, work.label(), work.failure)
    return work.mark(assemble_result(prepared, sphere, outcome, timings))


# ----------------------------------------------------------------------------- a single volume


def evaluate_volume(
    cluster: Cluster,
    read: Callable,
    tf: TransferFunction,
    sphere: ViewSphere,
    settings: Settings = Settings(),
    backend: str = "numpy",
    read_importance: Callable | None = None,
) -> Generator[Progress, None, Result]:
    """``pipeline.evaluate`` on the cluster. ``read()`` gives the volume and ``read_importance(volume)`` its
    importance, on a worker: both must pickle (a module's function, or a ``functools.partial`` of one)."""
    started = time.perf_counter()
    settings.check(sphere.count)
    job = cluster.job(tf, sphere, settings, backend=backend)
    with _Run(cluster, job) as work:
        yield Progress(0.0, "transfer function and noteworthiness")
        [facts] = yield from work.results(
            [work.submit("prepare", tasks.prepare_volume, job, read, read_importance)],
            lambda done: Progress(0.1, "transfer function and noteworthiness"),
        )
        original, scored = facts.volume.volumes()
        importance = None if facts.importance is None else facts.importance.hollow()
        provider = SingleVolume(
            original, tf, settings, None, importance, scored=scored, value_range=facts.value_range
        )  # fmt: skip
        prepared = PreparedRun(provider, facts.budget, facts.plan, facts.kept_counts, facts.coverage, facts.outline)
        timings = {"prepare": time.perf_counter() - started}
        clock = time.perf_counter()
        groups = view_groups(facts.order, sphere.directions, scored.spacing, GROUPS_PER_THREAD * cluster.task_threads)
        scores = yield from _sweep_volume(work, prepared, groups, read, read_importance)
        timings["visibility"] = time.perf_counter() - clock
        return (yield from _finish(work, prepared, scores, timings))


def view_groups(order: np.ndarray, directions: np.ndarray, spacing, parts: int) -> list[np.ndarray]:
    """The views in sweep ``order``, cut into about ``parts`` groups, only where the sweep's axis or side changes.

    NOTE: a backend sweeps views of one axis and side side by side (the numpy backend stacks them in
    batches), and its float32 sums depend on which views share a batch: a cut elsewhere would change the
    last bits of some views' sums.
    """
    from ..core.visibility import sweep_geometry

    sides = [(g.axis, g.reverse) for g in (sweep_geometry(directions[v], spacing) for v in order)]
    cuts = [k for k in range(1, len(order)) if sides[k] != sides[k - 1]] + [len(order)]
    size = len(order) / max(1, parts)
    groups, start = [], 0
    for cut in cuts:
        if cut - start >= size or cut == len(order):
            groups.append(np.asarray(order[start:cut]))
            start = cut
    return groups


def _sweep_volume(work: _Run, prepared: PreparedRun, groups, read, read_importance):
    views = work.job.sphere.count
    scores = SweptViews.empty(prepared, 1, views)
    futures = [work.submit("views", tasks.sweep_views, work.job, read, read_importance, group) for group in groups]
    swept = 0
    for future in work.completed(futures):
        sums = work.result(future)
        work.fold(sums, scores, 0)
        swept += len(sums.views)
        yield Progress(between(0.1, 0.9, swept / views), f"view {swept}/{views}")
    return scores


# ----------------------------------------------------------------------------- a time series


def evaluate_series(
    cluster: Cluster,
    sources: list[StepSource],
    tf: TransferFunction,
    sphere: ViewSphere,
    settings: Settings = Settings(),
    options: SeriesOptions = SeriesOptions(),
    backend: str = "numpy",
) -> Generator[Progress, None, Result]:
    """``timevarying.evaluate_series`` on the cluster, over the steps ``series_sources`` found."""
    from ..core.series import check_steps
    from ..core.timevarying import VolumeSeries

    started = time.perf_counter()
    settings.check(sphere.count, series=True)
    job = cluster.job(tf, sphere, settings, options, backend)
    with _Run(cluster, job) as work:
        yield Progress(0.0, "reading the steps")
        surveyed = yield from work.results(
            [work.submit("survey", tasks.survey, job, source.file) for source in sources],
            lambda done: Progress(between(0.0, 0.03, done / len(sources)), "reading the steps"),
        )
        sources, facts = _steps(sources, surveyed)
        stand_ins = [f.volumes() for f in facts]
        originals = check_steps([original for original, _ in stand_ins])
        scored = [original if s is o else s for (o, s), original in zip(stand_ins, originals, strict=True)]
        options.check(len(originals))
        value_range = tf.value_range
        if value_range is None:  # the series' min and max, as ``timevarying.series_value_range`` takes them
            value_range = min(f.extremes[0] for f in facts), max(f.extremes[1] for f in facts)
        provider = VolumeSeries(originals, tf, settings, options, None, scored=scored, value_range=value_range)
        prepared, atoms = yield from _prepare_series(work, provider, sources)
        timings = {"prepare": time.perf_counter() - started}
        clock = time.perf_counter()
        scores = yield from _sweep_series(work, prepared, atoms, sources)
        timings["visibility"] = time.perf_counter() - clock
        return (yield from _finish(work, prepared, scores, timings))


def _steps(sources: list[StepSource], surveyed: list[list]) -> tuple[list[StepSource], list]:
    """One source and its facts per step: a whole-series file stands for each of its steps."""
    steps, facts = [], []
    for source, found in zip(sources, surveyed, strict=True):
        steps += (
            [StepSource(source.path, k, True, source.reading) for k in range(len(found))] if source.whole else [source]
        )
        facts += found
    return steps, facts


def _prepare_series(work: _Run, provider, sources: list[StepSource]):
    """Pass 2: each step's kept voxels, their union in a tree of tasks, and the atom plan on it."""
    job, value_range = work.job, provider.value_range
    previous = [None, *sources[:-1]]
    kept = [
        work.submit("kept", tasks.kept_voxels, job, value_range, i, before, source)
        for i, (before, source) in enumerate(zip(previous, sources, strict=True))
    ]
    level, unions = kept, []
    while len(level) > 1:
        level = [work.submit("union", tasks.union, *level[i : i + FAN_IN]) for i in range(0, len(level), FAN_IN)]
        unions += level
    budget = provider.budget()
    grid = provider.scored[0]
    atoms = work.submit("plan", tasks.plan, job, level[0], budget, provider.samples, grid.spacing, grid.origin)
    # NOTE: only the plan is cancelled if the run stops: cancelling it releases what it needs, whereas the
    # scheduler fails to cancel a task whose dependents no client holds.
    work.pending.difference_update(kept + unions)
    del level, unions
    steps = len(kept)
    yield from work.watch(kept, lambda done: Progress(between(0.03, 0.1, done / steps), "kept voxels"))
    planned = work.result(atoms)
    plan, counts = planned.atoms, planned.kept_counts
    if plan is None:
        raise provider.nothing_to_score()
    check_js_time(job.sphere.count, plan.atoms)
    return PreparedRun(provider, budget, plan, counts, None, planned.outline), atoms


def _sweep_series(work: _Run, prepared: PreparedRun, atoms, sources: list[StepSource]):
    """Pass 3: every view of every step; each step's sums are added in step order, as a local run adds them."""
    job, steps, views = work.job, len(sources), work.job.sphere.count
    value_range = prepared.provider.value_range
    previous = [None, *sources[:-1]]
    futures = [
        work.submit("sweep", tasks.sweep_step, job, value_range, atoms, before, source)
        for before, source in zip(previous, sources, strict=True)
    ]
    step_of = {future.key: i for i, future in enumerate(futures)}
    scores = SweptViews.empty(prepared, steps, views)
    arrived, folded = {}, 0
    for done, future in enumerate(work.completed(futures), 1):
        arrived[step_of[future.key]] = future
        while folded in arrived:
            work.fold(work.result(arrived.pop(folded)), scores, folded)
            futures[folded] = None  # its sums are in: let its worker free them
            folded += 1
        yield Progress(between(0.1, 0.9, done / steps), f"step {done}/{steps}")
    return scores


# ----------------------------------------------------------------------------- a batch of volumes


def evaluate_each(
    cluster: Cluster,
    readers: list[Callable],
    tf: TransferFunction,
    sphere: ViewSphere,
    settings: Settings,
    finished: Callable[[int, object], None],
    backend: str = "numpy",
) -> Generator[Progress, None, None]:
    """Each volume (``readers[k]()`` on a worker) evaluated whole by one task, as ``pipeline.evaluate`` would;
    ``finished(k, result_or_error)`` hears of each as it is done, its Result marked as a cluster's."""
    settings.check(sphere.count)
    job = cluster.job(tf, sphere, settings, backend=backend)
    with _Run(cluster, job) as work:
        futures = [work.submit("volume", tasks.evaluate_whole, job, read) for read in readers]
        index = {future.key: k for k, future in enumerate(futures)}
        for done, future in enumerate(work.completed(futures), 1):
            try:
                result = work.result(future)
            except USER_ERRORS as error:
                finished(index[future.key], error)
            else:
                result.backend = work.label({result.backend})
                finished(index[future.key], work.mark(result))
            futures[index[future.key]] = None
            yield Progress(done / len(readers), f"volume {done}/{len(readers)}")


# ----------------------------------------------------------------------------- where a series' steps are


def series_sources(paths, **reading) -> list[StepSource]:
    """The steps ``series.read_series(paths, **reading)`` reads, found from names and headers alone."""
    from ..core import series

    return step_sources(series.series_files(paths), **reading)


def step_sources(files, **reading) -> list[StepSource]:
    """Where the workers read the steps ``files`` (``series.series_files``) name, with ``read_volume``'s keywords.

    A file that holds a whole series (NetCDF) stands for all its steps until a worker has read it.
    """
    kw = tuple(sorted(reading.items()))
    return [StepSource(str(f.path), f.step, f.whole, kw) for f in files]


def atom_tasks(atoms: int) -> int:
    """How many tasks the JS matrix over ``atoms`` atoms takes (the last holds the remainder too)."""
    return max(1, atoms // ATOMS_PER_TASK)


def between(low: float, high: float, share: float) -> float:
    """The fraction done ``share`` of the way from ``low`` to ``high`` (never past ``high``)."""
    return min(high, low + (high - low) * share)


def payload_bytes(value) -> int:
    """The bytes of the arrays in a task's argument or result (what crosses between processes, about)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, (list, tuple)):
        return sum(payload_bytes(item) for item in value)
    if isinstance(value, dict):
        return sum(payload_bytes(item) for item in value.values())
    if is_dataclass(value) and not isinstance(value, type):
        return sum(payload_bytes(getattr(value, f.name)) for f in fields(value))
    return 0
