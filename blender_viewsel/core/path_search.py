# SPDX-License-Identifier: GPL-3.0-or-later
"""Choosing views over time from a (steps, views) table of entropies: a camera path and fixed-view segments.

``best_path`` picks a view per step maximising the summed entropy minus a penalty on angular camera
motion (dynamic programming over the view graph); ``find_segments`` splits the steps into runs that
each keep one view. Both read only the entropies and the view directions (numpy only).
"""

from __future__ import annotations

import math

import numpy as np

# Angles within this of --max-turn count as allowed: sample spacings are computed in floating point.
_ANGLE_SLACK = 1e-9
MIN_SEGMENT_STEPS = 2
TIE_BITS = 1e-4  # entropies this close are the same score (symmetric views differ by rounding)


def angle_matrix(directions: np.ndarray) -> np.ndarray:
    """Angles in radians between all pairs of (unit) directions."""
    unit = np.asarray(directions, dtype=np.float64)
    unit = unit / np.linalg.norm(unit, axis=1, keepdims=True)
    return np.arccos(np.clip(unit @ unit.T, -1.0, 1.0))


def best_path(entropy: np.ndarray, directions: np.ndarray, penalty: float, max_turn: float) -> tuple[np.ndarray, float]:
    """The view per step maximising sum H[i, v_i] - penalty * sum angle(v_{i-1}, v_i), by dynamic programming.

    ``entropy`` is (steps, views); a move is allowed when its angle is at most ``max_turn`` degrees
    (staying is always allowed). Exact, O(steps * views^2). Ties go to the lowest view index.
    Returns (view per step, score).
    """
    entropy = np.asarray(entropy, dtype=np.float64)
    angles = angle_matrix(directions)
    # transition[u, v]: what moving from u to v costs; -inf where the turn is too fast.
    transition = np.where(angles <= math.radians(max_turn) + _ANGLE_SLACK, -penalty * angles, -np.inf)
    np.fill_diagonal(transition, 0.0)
    score = entropy[0].copy()
    back = np.zeros(entropy.shape, dtype=np.int64)
    for i in range(1, len(entropy)):
        candidates = score[:, None] + transition
        back[i] = np.argmax(candidates, axis=0)
        score = candidates[back[i], np.arange(entropy.shape[1])] + entropy[i]
    views = np.empty(len(entropy), dtype=np.int64)
    views[-1] = int(np.argmax(score))
    for i in range(len(entropy) - 1, 0, -1):
        views[i - 1] = back[i, views[i]]
    return views, float(score[views[-1]])


def path_score(entropy: np.ndarray, directions: np.ndarray, views, penalty: float) -> float:
    """Summed entropy of a path minus its motion penalty (what ``best_path`` maximises)."""
    views = np.asarray(views)
    angles = angle_matrix(directions)
    gain = float(np.asarray(entropy)[np.arange(len(views)), views].sum())
    return gain - penalty * float(angles[views[:-1], views[1:]].sum())


def find_segments(entropy: np.ndarray, count: int | None = None) -> list[tuple[int, int, int]]:
    """(first step, last step, view) per segment: the view with the highest summed entropy over it.

    ``count`` splits the steps into that many near-equal runs. Without it, a run goes on while its
    view stays within ``TIE_BITS`` of the step's best (symmetric views tie up to rounding, and a tie
    is no reason to cut); a run shorter than ``MIN_SEGMENT_STEPS`` joins the neighbour whose view
    scores higher on it, so that one odd step (often the step where the change happens) does not
    make a segment of its own; neighbours that end up with the same view merge.
    """
    entropy = np.asarray(entropy, dtype=np.float64)
    steps = len(entropy)

    def view_of(a: int, b: int) -> int:
        return int(np.argmax(entropy[a : b + 1].sum(axis=0)))

    if count is not None:
        runs = [(int(r[0]), int(r[-1])) for r in np.array_split(np.arange(steps), count)]
        return [(a, b, view_of(a, b)) for a, b in runs]
    runs, current = [[0, 0]], int(np.argmax(entropy[0]))
    for i in range(1, steps):
        if entropy[i, current] >= entropy[i].max() - TIE_BITS:
            runs[-1][1] = i
        else:
            runs.append([i, i])
            current = int(np.argmax(entropy[i]))
    while len(runs) > 1:
        short = next((r for r, (a, b) in enumerate(runs) if b - a + 1 < MIN_SEGMENT_STEPS), None)
        if short is None:
            break
        a, b = runs[short]
        neighbours = [n for n in (short - 1, short + 1) if 0 <= n < len(runs)]
        into = max(neighbours, key=lambda n: (entropy[a : b + 1, view_of(*runs[n])].sum(), -n))
        lo, hi = sorted((short, into))
        runs[lo : hi + 1] = [[runs[lo][0], runs[hi][1]]]
    segments: list[tuple[int, int, int]] = []
    for a, b in runs:
        view = view_of(a, b)
        if segments and segments[-1][2] == view:
            segments[-1] = (segments[-1][0], b, view)
        else:
            segments.append((a, b, view))
    return segments
