# SPDX-License-Identifier: GPL-3.0-or-later
"""Scoring a time series' views over time: conditional entropy, the best fixed view, segments and a camera path.

(Finding and reading the steps is ``series``'s job; this module scores them once read.)

For steps t_1..t_n, the noteworthiness of voxel j at step i given step i-1 is
W_j(t_i | t_{i-1}) = (k |a_j(t_i) - a_j(t_{i-1})| + (1 - k) a_j(t_i)) I_j(t_i)
(step 1 uses the static W = a I). The visual probability q_j = v_j(t_i) / W_j,
normalised, has the entropy H_V(t_i | t_{i-1}); a view's total is their sum.
Every step shares one transfer-function value range (the series' min and max
unless the transfer function sets one), so opacities compare across steps.

``evaluate_series`` runs the skeleton of ``pipeline`` over a ``VolumeSeries`` (its field provider): it
yields ``Progress`` and returns a ``Result``. The Result keeps the static schema
(``views[*].entropy`` is the total over the series, ``best`` the best fixed
view, regions from JS distances between the views' time-averaged q) and adds
``Result.series`` (``steps``, ``best_fixed``, ``segments``, ``path``, ``path_summary`` in the JSON);
each view gains ``conditional_entropy`` (one per step) and ``total_entropy``. The path search and the
segments are in ``path_search``; ``result.conditional_entropies`` and ``result.path_views`` read them back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator, Iterator

import numpy as np

from .atoms import AtomPlan, SummedMasses, TimeAveragedQ
from .backend import VisibilityBackend
from .errors import ViewselError
from .noteworthiness import inverse_noteworthiness, noteworthiness, value_information
from .path_search import angle_matrix, best_path, find_segments
from .pipeline import score_views
from .preparation import FieldProvider, scored_copy, step_opacity
from .progress import Progress
from .result import BestFixed, PathStep, PathSummary, Result, Segment, SeriesSection, SeriesStep
from .series import check_steps, frame_number
from .settings import SeriesOptions, Settings
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .volume import VolumeData


def conditional_inverse_weight(
    opacity: np.ndarray,
    previous: np.ndarray | None,
    information: np.ndarray,
    k: float,
    opacity_threshold: float,
    change_threshold: float,
) -> np.ndarray:
    """1 / W_j(t_i | t_{i-1}) on kept voxels, 0 elsewhere; the static 1 / (a I) when ``previous`` is None.

    A voxel is kept when its opacity or its change of opacity reaches its threshold, and W > 0.
    With no change this keeps exactly the static voxels, and W is (1 - k) times the static W, which
    the normalisation of q cancels: a still series scores as its static step does.
    """
    if previous is None:
        return inverse_noteworthiness(opacity, noteworthiness(opacity, information), opacity_threshold)
    change = np.abs(opacity - previous)
    weight = (np.float32(k) * change + np.float32(1.0 - k) * opacity) * information
    kept = ((opacity >= opacity_threshold) | (change >= change_threshold)) & (weight > 0)
    inverse = np.zeros(weight.shape, dtype=np.float32)
    np.divide(1.0, weight, out=inverse, where=kept)
    return inverse


def series_value_range(steps: list[VolumeData], tf: TransferFunction) -> tuple[float, float]:
    """One value range for every step: the transfer function's, else the series' min and max."""
    if tf.value_range is not None:
        return tf.value_range
    extremes = [s.extremes() for s in steps]  # a copy downsampled as it was read: its full volume's
    return min(lo for lo, _ in extremes), max(hi for _, hi in extremes)


def change_threshold(settings: Settings, options: SeriesOptions) -> float:
    """The change of opacity that keeps a voxel: the option, else the opacity threshold."""
    return settings.opacity_threshold if options.change_threshold is None else options.change_threshold


def conditional_fields(
    step: VolumeData, previous: np.ndarray | None, tf: TransferFunction, value_range: tuple[float, float],
    settings: Settings, options: SeriesOptions,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(opacity, conditional 1/W) of one step, given the previous step's opacity (None for the first step)."""
    opacity = step_opacity(step, tf, value_range)
    information = value_information(step.data, settings.bins, step.empty)
    inverse = conditional_inverse_weight(
        opacity, previous, information, options.k, settings.opacity_threshold, change_threshold(settings, options)
    )
    return opacity, inverse


class VolumeSeries(FieldProvider):
    """A time series: each step's opacity and conditional 1/W given the step before (the first: static W)."""

    samples = False  # NOTE: blocks only (no sampled lattice): the JS here is between time-averaged distributions
    measures_message = "regions, segments and path"

    def __init__(self, steps: list[VolumeData], tf: TransferFunction, settings: Settings, options: SeriesOptions,
                 backend: VisibilityBackend, *, scored: list[VolumeData] | None = None,
                 value_range: tuple[float, float] | None = None):  # fmt: skip
        """``scored`` and ``value_range`` where they were found elsewhere already (by the workers of a cluster)."""
        scored = [scored_copy(s, settings, backend) for s in steps] if scored is None else scored
        value_range = series_value_range(steps, tf) if value_range is None else value_range
        super().__init__([s.original() for s in steps], scored, tf, settings, value_range)
        self.options = options

    def fields(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Recomputed on each pass rather than held: 2 fields per step is a lot."""
        previous = None
        for step in self.scored:
            opacity, inverse = conditional_fields(
                step, previous, self.tf, self.value_range, self.settings, self.options
            )
            yield opacity, inverse
            previous = opacity

    def budget(self, kept: int = 0, views: int = 0) -> int:
        cap = self.options.atom_budget
        return min(self.settings.atom_budget or cap, cap)

    def nothing_to_score(self) -> ViewselError:
        lo, hi = self.value_range
        return ViewselError(
            f"transfer function {self.tf.spec or self.tf.points} leaves no voxel with opacity >= "
            f"{self.settings.opacity_threshold:g} at any step over values {lo:g}..{hi:g}: nothing to score",
            self.originals[0].source or None,
        )

    def masses(self, plan: AtomPlan, views: int) -> SummedMasses:
        return TimeAveragedQ(plan, views)

    def resolved(self, budget: int, masses: SummedMasses) -> dict:
        options = self.options
        return super().resolved(budget, masses) | {
            "k": options.k,
            "segments": options.segments,
            "path_penalty": options.path_penalty,
            "max_turn": options.max_turn,
            "change_threshold": change_threshold(self.settings, options),
        }

    def notes(self, kept_counts: list[int]) -> list[str]:
        notes = list(dict.fromkeys(n for s in self.scored for n in s.notes))
        empty = [i for i, c in enumerate(kept_counts) if c == 0]
        if empty:
            notes.append(f"steps with no voxel to score (entropy 0 there): {', '.join(map(str, empty))}")
        return notes

    def section(self, entropy: np.ndarray, sphere: ViewSphere, kept_counts: list[int]) -> SeriesSection:
        return series_section(self.originals, kept_counts, entropy, sphere.directions, self.options)


def series_section(
    originals: list[VolumeData], kept_counts: list[int], entropy: np.ndarray, directions: np.ndarray,
    options: SeriesOptions,
) -> SeriesSection:  # fmt: skip
    """The steps, the best fixed view, the segments and the camera path of (steps, views) ``entropy``."""
    total = entropy.sum(axis=0)
    best_fixed = int(np.argmax(total))
    segments = find_segments(entropy, options.segments)
    path, score = best_path(entropy, directions, options.path_penalty, options.max_turn)
    angles = angle_matrix(directions)

    def direction(v: int) -> list[float]:
        return [float(c) for c in directions[v]]

    moves = [0.0] + [float(angles[a, b]) for a, b in zip(path[:-1], path[1:], strict=True)]
    return SeriesSection(
        steps=[
            SeriesStep(i, s.source, s.name, frame_number(s.source), kept_counts[i]) for i, s in enumerate(originals)
        ],
        best_fixed=BestFixed(best_fixed, direction(best_fixed), float(total[best_fixed])),
        segments=[Segment(a, b, v, direction(v), float(entropy[a : b + 1, v].sum())) for a, b, v in segments],
        path=[
            PathStep(i, int(v), direction(v), float(entropy[i, v]), math.degrees(moves[i])) for i, v in enumerate(path)
        ],
        path_summary=PathSummary(
            score, float(entropy[np.arange(len(path)), path].sum()), float(sum(moves)), math.degrees(max(moves))
        ),
    )


def evaluate_series(
    steps: list[VolumeData],
    tf: TransferFunction,
    sphere: ViewSphere,
    backend: VisibilityBackend,
    settings: Settings = Settings(),
    options: SeriesOptions = SeriesOptions(),
) -> Generator[Progress, None, Result]:
    """Score every view at every step; yields ``Progress``, returns the ``Result`` (see the module docstring)."""
    started = time.perf_counter()
    steps = check_steps(steps)
    options.check(len(steps))
    settings.check(sphere.count, series=True)
    provider = VolumeSeries(steps, tf, settings, options, backend)
    return (yield from score_views(provider, sphere, backend, started))
