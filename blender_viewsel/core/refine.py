# SPDX-License-Identifier: GPL-3.0-or-later
"""Past the samples: a local search for better views around the representatives, and the starting points.

The sampled views are some 20 degrees apart (128 views), so the best view is never better than the
nearest sample. ``refine_view`` searches the sphere around a start with a compass (pattern) search: at
each step it tries the four directions ``step`` degrees away along two tangent axes, moves to the best
that scores higher, and halves the step when none does, until the step is under ``MIN_STEP`` degrees.
It is derivative-free (the entropy of a sweep has no useful gradient: each candidate is one sweep) and
each step's four candidates are one batch for the backend. A candidate must stay in the start's region:
nearer one of its region's samples than any other region's.

``starting_points`` are the paper's suggestion for interactive exploration: the most unstable views,
where a small move of the camera changes the picture most.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Generator

import numpy as np

from .errors import ViewselError
from .progress import Progress, relay
from .result import RefinedView, RefineStep, Result, StartingPoint
from .settings import ExploreOptions

MIN_STEP = 0.5  # degrees: the search stops when its step falls under this
MAX_EVALUATIONS = 120  # views scored per search at most (30 rounds of 4)
_GAIN = 1e-9  # bits a move must gain: rounding noise does not move the search


def first_step(result: Result, view: int) -> float:
    """Half the angle (degrees) from sampled view ``view`` to its nearest other sample: the search's first step
    reaches the middle between samples, the edge of where the samples say the view stands."""
    directions = np.asarray([v.direction for v in result.views], dtype=np.float64)
    cosines = directions @ directions[view]
    cosines[view] = -1.0
    return 0.5 * math.degrees(math.acos(min(1.0, float(cosines.max())))) if len(directions) > 1 else 45.0


def region_keeper(result: Result, region: int) -> Callable[[np.ndarray], bool]:
    """Whether a direction stays in ``region``: its nearest sampled view is one of the region's."""
    directions = np.asarray([v.direction for v in result.views], dtype=np.float64)
    labels = np.asarray([v.partition for v in result.views])
    return lambda direction: bool(labels[int(np.argmax(directions @ direction))] == region)


def tangent_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors across ``direction`` and each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    first = np.cross(direction, helper)
    first /= np.linalg.norm(first)
    return first, np.cross(direction, first)


def compass(direction: np.ndarray, step: float) -> np.ndarray:
    """The four directions ``step`` degrees from ``direction`` along its tangent axes, (4, 3)."""
    angle = math.radians(step)
    first, second = tangent_basis(direction)
    out = np.array([math.cos(angle) * direction + math.sin(angle) * sign * axis
                    for axis in (first, second) for sign in (1.0, -1.0)])  # fmt: skip
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def refine_view(
    entropies: Callable[[np.ndarray], np.ndarray], start, start_entropy: float, step: float,
    allowed: Callable[[np.ndarray], bool] = lambda d: True, min_step: float = MIN_STEP,
    max_evaluations: int = MAX_EVALUATIONS,
) -> Generator[Progress, None, tuple[np.ndarray, float, list[RefineStep], int]]:  # fmt: skip
    """Compass search from ``start`` (a generator of progress): (direction, entropy, path, views scored).

    ``entropies`` scores a batch of directions (n, 3); ``allowed`` keeps a candidate; ``step`` is the first
    step in degrees. The path lists the start and each move, with the step that made it.
    """
    here = np.asarray(start, dtype=np.float64) / np.linalg.norm(start)
    best = float(start_entropy)
    path = [RefineStep(_listed(here), best, 0.0)]
    evaluations = 0
    while step >= min_step and evaluations < max_evaluations:
        candidates = [c for c in compass(here, step) if allowed(c)]
        if candidates:
            scores = entropies(np.asarray(candidates))
            evaluations += len(candidates)
            k = int(np.argmax(scores))
            if scores[k] > best + _GAIN:
                here, best = candidates[k], float(scores[k])
                path.append(RefineStep(_listed(here), best, step))
                yield Progress(0.0, f"refining: {best:.4f} bits, step {step:.2f} deg")
                continue
        step *= 0.5
        yield Progress(0.0, f"refining: step {step:.2f} deg")
    return here, best, path, evaluations


def refine_representatives(scorer, result: Result, views: list[int] | None = None):
    """A ``RefinedView`` per representative (or per view of ``views``), each kept in its region (a generator of
    progress; returns the list). ``scorer`` is a ``scoring.ViewScorer`` seeing views as ``result`` did."""
    starts = result.representatives if views is None else views
    refined = []
    for done, view in enumerate(starts):
        record = result.views[view]
        search = refine_view(scorer.entropies, record.direction, record.entropy, first_step(result, view),
                             region_keeper(result, record.partition))  # fmt: skip
        told = functools.partial(_placed, (done + 0.5) / len(starts), f"view {done + 1}/{len(starts)}: ")
        direction, entropy, path, evaluations = yield from relay(search, told)
        refined.append(refined_view(view, record, direction, entropy, path, evaluations))
    return refined


def refined_view(view: int, record, direction, entropy: float, path, evaluations: int) -> RefinedView:
    """The record of one search from sampled view ``view`` (its ``ViewRecord`` ``record``)."""
    from .scoring import angle_between

    return RefinedView(
        view=view, region=record.partition, start=list(record.direction), direction=_listed(direction),
        start_entropy=record.entropy, entropy=entropy, gain=entropy - record.entropy,
        angle_degrees=angle_between(record.direction, direction), evaluations=evaluations, path=path,
    )  # fmt: skip


def _placed(fraction: float, prefix: str, progress: Progress) -> Progress:
    return Progress(fraction, prefix + progress.message)


def starting_points(result: Result, count: int) -> list[StartingPoint]:
    """The ``count`` most unstable views, most unstable first (views without neighbours have no instability)."""
    ranked = sorted(
        (i for i, v in enumerate(result.views) if v.instability is not None),
        key=lambda i: (-result.views[i].instability, i),
    )
    return [StartingPoint(i, result.views[i].instability, list(result.views[i].direction)) for i in ranked[:count]]


def explore_result(prepared, backend, result: Result, explore: ExploreOptions):
    """What ``explore`` adds to a Result of the pipeline (a generator of progress): refined representatives,
    scored on ``backend`` reopened on the prepared volume, and the starting points."""
    if explore.starting_points:
        result.starting_points = starting_points(result, explore.starting_points)
    if not explore.refine:
        return
    if len(prepared.provider.scored) != 1:
        raise ViewselError("--refine searches the views of one volume; a time series has no single entropy per view")
    from .scoring import ViewScorer

    with backend:
        scorer = ViewScorer(prepared, backend, explore)
        searches = refine_representatives(scorer, result)
        result.refined = yield from relay(searches, lambda p: Progress(0.97 + 0.03 * p.fraction, p.message))


def _listed(direction) -> list[float]:
    return [float(c) for c in direction]
