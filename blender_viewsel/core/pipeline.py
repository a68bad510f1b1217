# SPDX-License-Identifier: GPL-3.0-or-later
"""From a volume and a transfer function to scored views, regions and a Result.

``evaluate`` is a generator: it yields ``Progress`` as it goes and returns the
``Result`` (``result = yield from evaluate(...)``, or ``run(evaluate(...))``).
The CLI drains it; the Blender operator steps it from a modal timer so that
Esc can stop it between views. The visibility backend is passed in: the core
knows only its interface.
"""

from __future__ import annotations

import os
import time
from collections.abc import Generator
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import measures
from .errors import ViewselError
from .noteworthiness import (
    inverse_noteworthiness,
    noteworthiness,
    value_information,
)
from .partition import Partition, partition_views
from .progress import Progress, relay, run  # noqa: F401 - run drains evaluate(): part of this API
from .result import Result, ViewRecord
from .settings import Settings, default_atom_budget
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .visibility import block_shape, rescaled_opacity
from .volume import VolumeData, downsample

# Bytes of working memory per voxel: the float32 fields (data, opacity,
# information, weight, 1/W, log transmittance) and the per-axis permuted copies.
_BYTES_PER_VOXEL = 4 * 14
# Per atom and view: the float32 masses and the JS matrix's float32 working copy.
_BYTES_PER_ATOM_AND_VIEW = 4 * 2
# Seconds per atom and pair of views of the numpy JS matrix on a slow CPU core, to refuse runs that
# would take hours rather than start them.
_JS_SECONDS_PER_ATOM_PAIR = 2e-9
MAX_JS_SECONDS = 600  # ten minutes of view distances is the most a run may ask for


@dataclass(frozen=True)
class AtomPlan:
    """How the JS matrix sums voxels: blocks of ``block`` voxels, and a lattice of sampled blocks.

    ``kept_blocks`` are the flat indices (block grid, C order) of the blocks
    holding kept voxels: the columns stored per view. ``samples`` are the
    flat [x, y, z] indices of the kept voxels inside the sampled blocks
    (every ``period``-th block along each axis), whose masses the backend
    reports one by one; ``sample_columns`` the sampled blocks' columns;
    ``sampled_fraction`` their share of the kept blocks.
    """

    block: int
    grid: tuple[int, int, int]
    kept_blocks: np.ndarray
    period: int | None = None
    samples: np.ndarray | None = None
    sample_columns: np.ndarray | None = None
    sampled_fraction: float = 1.0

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


MAX_PERIOD = 6  # sparser lattices than 1 block in 216 estimate the merging loss too coarsely


def plan_atoms(inverse_weight: np.ndarray, budget: int, samples: bool = True) -> AtomPlan:
    """The finest atoms within ``budget``: voxels if they fit, else blocks plus a lattice of voxel samples.

    Blocks take at most three quarters of the budget; the densest lattice
    whose voxels fit in the rest is sampled.
    """
    if budget < 1:
        raise ViewselError(f"--atom-budget must be at least 1, got {budget}")
    kept = inverse_weight > 0
    block = 1
    while True:
        grid = block_shape(kept.shape, block)
        padded = np.zeros(tuple(g * block for g in grid), dtype=np.int32)
        padded[: kept.shape[0], : kept.shape[1], : kept.shape[2]] = kept
        counts = padded.reshape(grid[0], block, grid[1], block, grid[2], block).sum(axis=(1, 3, 5))
        kept_blocks = np.flatnonzero(counts)
        if len(kept_blocks) <= (budget if block == 1 else budget * 3 // 4) or block >= max(kept.shape):
            break
        block += 1
    if block == 1 or not samples:
        return AtomPlan(block, grid, kept_blocks)
    for period in range(2, MAX_PERIOD + 1):
        lattice = np.zeros(grid, dtype=bool)
        lattice[period // 2 :: period, period // 2 :: period, period // 2 :: period] = True
        lattice &= counts > 0
        if lattice.any() and len(kept_blocks) + int(counts[lattice].sum()) <= budget:
            in_lattice = np.repeat(np.repeat(np.repeat(lattice, block, 0), block, 1), block, 2)
            voxels = np.flatnonzero(in_lattice[: kept.shape[0], : kept.shape[1], : kept.shape[2]] & kept)
            columns = np.searchsorted(kept_blocks, np.flatnonzero(lattice))
            fraction = float(lattice.sum()) / len(kept_blocks)
            return AtomPlan(block, grid, kept_blocks, period, voxels, columns, fraction)
    return AtomPlan(block, grid, kept_blocks)


def check_memory(shape: tuple[int, int, int], views: int, budget: int, source: str) -> None:
    """Refuse a volume that cannot fit, and say what --max-resolution would."""
    available = _available_memory()
    if available is None:
        return
    voxels = int(np.prod(shape))
    per_views = views * min(budget, voxels) * _BYTES_PER_ATOM_AND_VIEW
    needed = voxels * _BYTES_PER_VOXEL + per_views
    if needed <= available:
        return
    # The atoms per view are at most the voxels: solve with atoms = voxels, then with atoms = budget.
    fitting_voxels = available / (_BYTES_PER_VOXEL + views * _BYTES_PER_ATOM_AND_VIEW)
    if fitting_voxels > budget:
        fitting_voxels = (available - views * budget * _BYTES_PER_ATOM_AND_VIEW) / _BYTES_PER_VOXEL
    if fitting_voxels < 8:
        advice = f"try a smaller --atom-budget (now {budget}) or fewer views (now {views})"
    else:
        advice = f"try --max-resolution {max(2, int(max(shape) * (fitting_voxels / voxels) ** (1 / 3)))}"
    raise ViewselError(
        f"volume {'x'.join(map(str, shape))} needs about {_size(needed)}, {_size(available)} is free; {advice}",
        source or None,
    )


def check_js_time(views: int, atoms: int) -> None:
    """Refuse a JS matrix that would take over ten minutes: views^2 grows fast (20,480 views are 2e8 pairs)."""
    seconds = views * (views - 1) / 2 * atoms * _JS_SECONDS_PER_ATOM_PAIR
    if seconds > MAX_JS_SECONDS:
        raise ViewselError(
            f"the distances between {views} views over {atoms} atoms would take about {seconds / 60:.0f} minutes; "
            "use fewer views (--views) or a smaller --atom-budget"
        )


def _size(count: float) -> str:
    return f"{count / 2**30:.1f} GiB" if count >= 2**30 else f"{count / 2**20:.0f} MiB"


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def prepare_fields(
    volume: VolumeData,
    tf: TransferFunction,
    settings: Settings,
    importance: np.ndarray | None = None,
    value_range: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Opacity and inverse noteworthiness (1/W on kept voxels, else 0) of a volume."""
    opacity = tf.opacity(volume.data, value_range)
    if volume.empty is not None:
        opacity[volume.empty] = 0.0
    information = value_information(volume.data, settings.bins, volume.empty)
    weight = noteworthiness(opacity, information, importance, settings.importance_mode)
    inverse = inverse_noteworthiness(opacity, weight, settings.opacity_threshold)
    return opacity, inverse


def _nothing_to_score(volume: VolumeData, tf: TransferFunction, threshold: float) -> ViewselError:
    lo, hi = float(volume.data.min()), float(volume.data.max())
    if hi <= lo:
        return ViewselError(f"the volume is constant ({lo:g}): every value is equally common, nothing to score",
                            volume.source or None)  # fmt: skip
    return ViewselError(
        f"transfer function {tf.spec or tf.points} leaves no voxel with opacity >= {threshold:g} "
        f"over values {lo:g}..{hi:g}: nothing to score",
        volume.source or None,
    )


def scored_copy(volume: VolumeData, settings: Settings, backend) -> VolumeData:
    """The volume to score: downsampled to --max-resolution, and further to what the backend can hold."""
    limit = settings.max_resolution
    backend_limit = getattr(backend, "max_resolution", lambda: None)()
    if backend_limit is not None and max(volume.shape) > backend_limit and (limit is None or limit > backend_limit):
        scored = downsample(volume, backend_limit)
        note = f"the {backend.name} backend holds at most {backend_limit} voxels along an axis"
        return replace(scored, notes=scored.notes + (note,))
    return volume if limit is None else downsample(volume, limit)


@dataclass(frozen=True)
class ViewMeasures:
    """What the JS matrix says about each view, and the regions."""

    likelihood_threshold: float
    separation: float
    likelihood: np.ndarray
    instability: np.ndarray
    partition: Partition


def view_measures(js: np.ndarray, sphere: ViewSphere, score: np.ndarray, settings: Settings) -> ViewMeasures:
    """Likelihood, instability and regions from the JS matrix; ``score`` ranks views (their entropy)."""
    threshold = measures.auto_threshold(js) if settings.likelihood_threshold is None else settings.likelihood_threshold
    separation = threshold if settings.separation is None else settings.separation
    likely = measures.likelihood(js, threshold)
    partition = partition_views(
        js, sphere.directions, score, likely, settings.regions(sphere.count),
        settings.representative, separation, settings.angular_weight,
    )  # fmt: skip
    return ViewMeasures(threshold, separation, likely, measures.instability(js, sphere.neighbours()), partition)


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
        "partitions": settings.regions(sphere.count),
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


def stream_views(backend, sphere: ViewSphere, plan: AtomPlan):
    """Stream the backend's summaries into entropies and per-view normalised masses (a sub-generator)."""
    entropy = np.empty(sphere.count)
    masses = np.empty((sphere.count, len(plan.kept_blocks)), dtype=np.float32)
    sample_masses = None if plan.samples is None else np.empty((sphere.count, len(plan.samples)), np.float32)
    for i, summary in enumerate(backend.summaries(sphere.directions)):
        entropy[i] = summary.entropy
        # NOTE: divided by sigma here so that float32 keeps full relative precision at any scale.
        scale = 1.0 / summary.sigma if summary.sigma > 0 else 0.0
        masses[i] = summary.atom_mass[plan.kept_blocks] * scale
        if sample_masses is not None:
            sample_masses[i] = summary.sample_mass * scale
        yield Progress(0.9 * (i + 1) / sphere.count, f"view {i + 1}/{sphere.count}")
    return entropy, masses, sample_masses


def js_for_plan(masses: np.ndarray, sample_masses: np.ndarray | None, plan: AtomPlan, js=measures.js_matrix_steps):
    """The JS matrix over the plan's atoms, as a generator of fractions done (see ``measures.js_matrix_steps``).

    ``masses`` are (V, kept blocks), normalised per view.
    """
    if sample_masses is None:
        return (yield from js(masses))
    return (
        yield from measures.corrected_block_js(
            masses, sample_masses, masses[:, plan.sample_columns], plan.sampled_fraction, js
        )
    )


def evaluate(
    volume: VolumeData,
    tf: TransferFunction,
    sphere: ViewSphere,
    backend,
    settings: Settings = Settings(),
    importance: VolumeData | None = None,
) -> Generator[Progress, None, Result]:
    """Score every view of ``sphere``; see the module docstring for how to drive it."""
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    original = volume
    settings.check(sphere.count)
    volume = scored_copy(volume, settings, backend)
    if importance is not None and volume is not original:
        importance = downsample(importance, max(volume.shape))
    budget = settings.atom_budget or default_atom_budget(int(np.prod(volume.shape)))
    check_memory(volume.shape, sphere.count, budget, volume.source)
    yield Progress(0.0, "transfer function and noteworthiness")
    value_range = tf.resolved_range(original.data)
    opacity, inverse = prepare_fields(
        volume, tf, settings, None if importance is None else importance.data, value_range
    )
    if not inverse.any():
        if importance is not None and (opacity >= settings.opacity_threshold).any():
            raise ViewselError("the importance is 0 on every voxel the transfer function shows", importance.source)
        raise _nothing_to_score(volume, tf, settings.opacity_threshold)
    plan = plan_atoms(inverse, budget, getattr(backend, "supports_samples", False))
    check_js_time(sphere.count, plan.atoms)
    timings["prepare"] = time.perf_counter() - clock

    clock = time.perf_counter()
    with backend:
        extra = {} if plan.samples is None else {"samples": plan.samples}
        swept = rescaled_opacity(opacity, min(original.spacing), min(volume.spacing))
        backend.open(swept, volume.spacing, inverse, plan.block, **extra)
        entropy, masses, sample_masses = yield from stream_views(backend, sphere, plan)
        timings["visibility"] = time.perf_counter() - clock

        clock = time.perf_counter()
        yield Progress(0.9, "view distances")
        on_backend = getattr(backend, "js_matrix", None)
        js_steps = measures.as_steps(on_backend) if on_backend else measures.js_matrix_steps
        js = yield from relay(
            js_for_plan(masses, sample_masses, plan, js_steps), lambda f: Progress(0.9 + 0.07 * f, "view distances")
        )
        backend_name = backend.name  # after the JS matrix: a GPU backend may have fallen back by then
        failure = getattr(backend, "failure", None)
    timings["js_matrix"] = time.perf_counter() - clock

    clock = time.perf_counter()
    yield Progress(0.97, "likelihood, instability, regions")
    found = view_measures(js, sphere, entropy, settings)
    timings["regions"] = time.perf_counter() - clock

    resolved = resolved_settings(settings, sphere, tf, value_range, found, plan.block, plan.atoms) | {
        "atom_budget": budget,
        "js_method": plan.method,
        "importance": importance.source if importance is not None else None,
    }
    views = view_records(sphere, entropy, found)
    representatives = found.partition.representatives.tolist()  # region order: ranked by the representative kind
    timings["total"] = sum(timings.values())
    return Result(
        source=original.source,
        shape=list(original.shape),
        spacing=list(original.spacing),
        settings=resolved,
        backend=backend_name,
        views=views,
        representatives=representatives,
        best=int(np.argmax(entropy)),
        timings=timings,
        scored_shape=list(volume.shape) if volume is not original else None,
        notes=list(volume.notes) + ([f"the GPU backend failed, numpy finished the run: {failure}"] if failure else []),
        center=[float(c) for c in original.center],
        extent=[float(e) for e in original.extent],
    )
