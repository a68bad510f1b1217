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
from dataclasses import asdict, dataclass

import numpy as np

from . import measures
from .errors import ViewselError
from .noteworthiness import (
    DEFAULT_BINS,
    DEFAULT_OPACITY_THRESHOLD,
    inverse_noteworthiness,
    noteworthiness,
    value_information,
)
from .partition import partition_views
from .result import Result, ViewRecord
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .visibility import block_shape
from .volume import VolumeData, downsample

# Bytes of working memory per voxel: the float32 fields (data, opacity,
# information, weight, 1/W, log transmittance) and the per-axis permuted copies.
_BYTES_PER_VOXEL = 4 * 14


@dataclass(frozen=True)
class Settings:
    """Every option of an evaluation; recorded in the Result as given and as resolved."""

    bins: int = DEFAULT_BINS
    opacity_threshold: float = DEFAULT_OPACITY_THRESHOLD
    importance_mode: str = "multiply"
    partitions: int = 5
    representative: str = "entropy"
    likelihood_threshold: float | None = None  # None: the 10th percentile of the JS distances
    separation: float | None = None  # None: the likelihood threshold
    angular_weight: float = 0.0
    max_resolution: int | None = None
    atom_budget: int = 1 << 16  # most atoms (voxel blocks) in the JS matrix; exact when voxels fit


@dataclass(frozen=True)
class Progress:
    fraction: float
    message: str


def run(generator: Generator) -> Result:
    """Drain a pipeline generator and return its result (the background path)."""
    while True:
        try:
            next(generator)
        except StopIteration as stop:
            return stop.value


def atom_block(inverse_weight: np.ndarray, budget: int) -> int:
    """The smallest block edge whose blocks holding kept voxels number at most ``budget``."""
    kept = inverse_weight > 0
    block = 1
    while True:
        bx, by, bz = block_shape(kept.shape, block)
        padded = np.zeros((bx * block, by * block, bz * block), dtype=bool)
        padded[: kept.shape[0], : kept.shape[1], : kept.shape[2]] = kept
        count = int(padded.reshape(bx, block, by, block, bz, block).any(axis=(1, 3, 5)).sum())
        if count <= budget or block >= max(kept.shape):
            return block
        block += 1


def check_memory(shape: tuple[int, int, int], views: int, source: str) -> None:
    """Refuse a volume that cannot fit, and say what --max-resolution would."""
    available = _available_memory()
    if available is None:
        return
    voxels = int(np.prod(shape))
    needed = voxels * _BYTES_PER_VOXEL + views * (1 << 16) * 8
    if needed <= available:
        return
    fit = int(max(shape) * (available / needed) ** (1 / 3))
    raise ViewselError(
        f"volume {'x'.join(map(str, shape))} needs about {needed / 2**30:.1f} GiB, "
        f"{available / 2**30:.1f} GiB is free; try --max-resolution {max(fit, 2)}",
        source or None,
    )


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
    information = value_information(volume.data, settings.bins)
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
    if settings.partitions > sphere.count:
        raise ViewselError(f"--partitions {settings.partitions} is more than the {sphere.count} views")
    limit = settings.max_resolution
    backend_limit = getattr(backend, "max_resolution", lambda: None)()
    if backend_limit is not None and max(volume.shape) > backend_limit:
        limit = backend_limit if limit is None else min(limit, backend_limit)
    if limit is not None:
        volume = downsample(volume, limit)
        if importance is not None:
            importance = downsample(importance, limit)
    check_memory(volume.shape, sphere.count, volume.source)
    yield Progress(0.0, "transfer function and noteworthiness")
    value_range = tf.resolved_range(original.data)
    opacity, inverse = prepare_fields(
        volume, tf, settings, None if importance is None else importance.data, value_range
    )
    if not inverse.any():
        raise _nothing_to_score(volume, tf, settings.opacity_threshold)
    block = atom_block(inverse, settings.atom_budget)
    timings["prepare"] = time.perf_counter() - clock

    clock = time.perf_counter()
    summaries = []
    with backend:
        backend.open(opacity, volume.spacing, inverse, block)
        for i, summary in enumerate(backend.summaries(sphere.directions)):
            summaries.append(summary)
            yield Progress(0.9 * (i + 1) / sphere.count, f"view {i + 1}/{sphere.count}")
        backend_name = backend.name
        js_on_backend = getattr(backend, "js_matrix", None)
        timings["visibility"] = time.perf_counter() - clock

        clock = time.perf_counter()
        yield Progress(0.9, "view distances")
        entropy = np.array([s.entropy for s in summaries])
        masses = np.stack([s.atom_mass for s in summaries])
        probabilities = measures.atom_probabilities(masses[:, masses.any(axis=0)])
        js = js_on_backend(probabilities) if js_on_backend else measures.js_matrix(probabilities)
    timings["js_matrix"] = time.perf_counter() - clock

    clock = time.perf_counter()
    yield Progress(0.97, "likelihood, instability, regions")
    threshold = settings.likelihood_threshold
    if threshold is None:
        threshold = measures.auto_threshold(js)
    separation = threshold if settings.separation is None else settings.separation
    likely = measures.likelihood(js, threshold)
    unstable = measures.instability(js, sphere.neighbours())
    partition = partition_views(
        js, sphere.directions, entropy, likely, settings.partitions,
        settings.representative, separation, settings.angular_weight,
    )  # fmt: skip
    timings["regions"] = time.perf_counter() - clock

    resolved = asdict(settings) | {
        "sphere": sphere.spec,
        "views": sphere.count,
        "transfer_function": tf.spec or ",".join(f"{p:g}:{a:g}" for p, a in tf.points),
        "tf_points": [list(p) for p in tf.points],
        "tf_range": list(value_range),
        "likelihood_threshold": threshold,
        "separation": separation,
        "atom_block": block,
        "atoms": int(probabilities.shape[1]),
        "importance": importance.source if importance is not None else None,
    }
    views = [
        ViewRecord(
            direction=[float(c) for c in sphere.directions[i]],
            entropy=float(entropy[i]),
            likelihood=float(likely[i]),
            instability=None if np.isnan(unstable[i]) else float(unstable[i]),
            partition=int(partition.labels[i]),
        )
        for i in range(sphere.count)
    ]
    representatives = sorted(partition.representatives.tolist(), key=lambda v: (-entropy[v], v))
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
        notes=list(volume.notes),
        center=[float(c) for c in original.center],
        extent=[float(e) for e in original.extent],
    )
