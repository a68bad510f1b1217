# SPDX-License-Identifier: GPL-3.0-or-later
"""Regions of the view sphere and the representative view of each.

The regions are k-medoids of the view distance (``view_distance``) whose medoids are good views (entropy at
or above the median): every view joins its nearest medoid, so each region is a compact group of views that
look alike, and each holds at least one good view. Unlike average linkage, which chains the typical views
into one region and leaves the outliers as tiny ones, this keeps the regions of comparable size (measured in
``bench/bench_partition.py``).

Each region's representative is one of its good views, chosen by the representative kind (``REPRESENTATIVES``):
``coverage`` (the default) picks, together over all regions, the views that see the most of the noteworthy
voxels (``core.coverage``); ``entropy`` the region's highest-entropy view, as the paper does; ``likely`` and
``unlikely`` its most and least likely. Representatives keep apart: going down the rank, a region whose pick
is within ``separation`` bits (JS) or ``min_angle`` degrees of one chosen already takes its next candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coverage import Coverage
from .errors import ViewselError

REPRESENTATIVES = ("coverage", "entropy", "likely", "unlikely")
MIN_CAMERA_ANGLE = 30.0  # degrees between two representatives, where a region has a candidate that far
MAX_COVER_REGIONS = 12  # the most cameras --cover may take
_MAX_SWAPS = 200  # k-medoids improvements; each lowers the total distance, so this is only a guard
_COVERAGE_ROUNDS = 5  # passes of the coverage choice over the regions; it settles in two or three


@dataclass(frozen=True)
class Partition:
    """``labels[v]`` is the region of view v; regions are numbered by rank (0 = best)."""

    labels: np.ndarray
    representatives: np.ndarray  # one view per region, region order


def view_distance(js: np.ndarray, directions: np.ndarray, angular_weight: float = 0.0) -> np.ndarray:
    """Distance for clustering, in [0, 1]: sqrt(JS / 2) (a metric), blended with angle / pi.

    The angular term pulls regions together on the sphere; 0 clusters by content alone.
    """
    if not 0.0 <= angular_weight <= 1.0:
        raise ViewselError(f"--angular-weight must be in [0, 1], got {angular_weight}")
    content = np.sqrt(np.clip(js, 0.0, 2.0) / 2.0)
    if angular_weight == 0:
        return content
    return (1.0 - angular_weight) * content + angular_weight * _angles(directions) / 180.0


def _angles(directions: np.ndarray) -> np.ndarray:
    """Degrees between every two directions."""
    return np.degrees(np.arccos(np.clip(directions @ directions.T, -1.0, 1.0)))


def good_views(entropy: np.ndarray, regions: int) -> np.ndarray:
    """The views at or above the median entropy (at least ``regions`` of them, the best), in index order."""
    count = max(regions, int(np.count_nonzero(entropy >= np.median(entropy))))
    best_first = np.lexsort((np.arange(len(entropy)), -entropy))
    return np.sort(best_first[:count])


def cluster_views(distance: np.ndarray, regions: int, medoids_from: np.ndarray | None = None) -> np.ndarray:
    """k-medoids (PAM: build, then swap) into exactly ``regions`` groups, labels 0..regions-1 (unordered).

    Medoids are taken from ``medoids_from`` (default: every view); each view joins its nearest medoid.
    """
    views = len(distance)
    if regions < 1:
        raise ViewselError(f"--partitions must be at least 1, got {regions}")
    if regions > views:
        raise ViewselError(f"--partitions {regions} is more than the {views} views; ask for at most {views}")
    symmetric = (distance + distance.T) / 2.0
    np.fill_diagonal(symmetric, 0.0)
    pool = np.arange(views) if medoids_from is None else np.asarray(medoids_from)
    medoids = _swapped(symmetric, pool, _built(symmetric, pool, regions))
    labels = np.argmin(symmetric[:, medoids], axis=1)
    labels[medoids] = np.arange(regions)  # a medoid is in its own region, even beside a twin (distance 0)
    return labels.astype(np.int64)


def _built(distance: np.ndarray, pool: np.ndarray, regions: int) -> list[int]:
    """PAM's build: the most central candidate, then each time the one that most lowers the total distance."""
    medoids = [int(pool[np.argmin(distance[:, pool].sum(axis=0))])]
    while len(medoids) < regions:
        nearest = distance[:, medoids].min(axis=1)
        gain = np.maximum(nearest[:, None] - distance[:, pool], 0.0).sum(axis=0)
        gain[np.isin(pool, medoids)] = -1.0
        medoids.append(int(pool[np.argmax(gain)]))
    return medoids


def _swapped(distance: np.ndarray, pool: np.ndarray, medoids: list[int]) -> list[int]:
    """PAM's swap: while some medoid and candidate exchanged lower the total distance, make the best exchange."""
    for _ in range(_MAX_SWAPS):
        cost = distance[:, medoids].min(axis=1).sum()
        best, swap = cost - 1e-12 * max(1.0, cost), None
        for slot in range(len(medoids)):
            others = np.delete(medoids, slot)
            nearest = distance[:, others].min(axis=1) if len(others) else np.full(len(distance), np.inf)
            costs = np.minimum(nearest[:, None], distance[:, pool]).sum(axis=0)
            costs[np.isin(pool, medoids)] = np.inf
            h = int(np.argmin(costs))
            if costs[h] < best:
                best, swap = costs[h], (slot, int(pool[h]))
        if swap is None:
            break
        medoids[swap[0]] = swap[1]
    return medoids


def check_representative(mode: str) -> None:
    if mode not in REPRESENTATIVES:
        raise ViewselError(f"--representative must be one of {', '.join(REPRESENTATIVES)}, got {mode!r}")


def candidate_order(members: np.ndarray, entropy: np.ndarray, likelihood: np.ndarray, mode: str) -> np.ndarray:
    """A region's views, best candidate first, for the chosen kind of representative."""
    check_representative(mode)
    e, lik = entropy[members], likelihood[members]
    if mode == "likely":
        keys = (members, -e, -lik)
    elif mode == "unlikely":
        keys = (members, -e, lik)
    else:
        keys = (members, -e)
    return members[np.lexsort(keys)]  # last key is primary; view index breaks ties


@dataclass(frozen=True)
class Spacing:
    """What keeps representatives apart: a JS distance in bits and an angle in degrees."""

    js: np.ndarray
    angles: np.ndarray
    separation: float
    min_angle: float

    def apart(self, candidates: np.ndarray, chosen) -> np.ndarray:
        """Which ``candidates`` are far enough from every view in ``chosen``."""
        chosen = list(chosen)
        if not chosen:
            return np.ones(len(candidates), dtype=bool)
        far_js = (self.js[np.ix_(candidates, chosen)] >= self.separation).all(axis=1)
        return far_js & (self.angles[np.ix_(candidates, chosen)] >= self.min_angle).all(axis=1)


def partition_views(
    js: np.ndarray,
    directions: np.ndarray,
    entropy: np.ndarray,
    likelihood: np.ndarray,
    regions: int,
    mode: str = "coverage",
    separation: float = 0.0,
    angular_weight: float = 0.0,
    seen: Coverage | None = None,
    min_angle: float = MIN_CAMERA_ANGLE,
) -> Partition:
    """Cluster, pick each region's representative among its good views, keep them apart, number regions by rank.

    ``seen``: what each view sees of the noteworthy voxels, for the ``coverage`` kind (without it, that kind
    picks as ``entropy`` does). Regions are ranked by their representative's score (its entropy; its
    likelihood for ``likely``, the lack of it for ``unlikely``).
    """
    check_representative(mode)  # before the work
    good = good_views(entropy, regions)
    raw = cluster_views(view_distance(js, directions, angular_weight), regions, good)
    is_good = np.isin(np.arange(len(entropy)), good)
    orders = []
    for r in range(regions):
        members = np.flatnonzero(raw == r)
        picked = members[is_good[members]]
        orders.append(candidate_order(picked if len(picked) else members, entropy, likelihood, mode))
    spacing = Spacing(js, _angles(directions), separation, min_angle)
    score = {"likely": likelihood, "unlikely": -likelihood}.get(mode, entropy)
    by_best = sorted(range(regions), key=lambda r: (-score[orders[r][0]], -entropy[orders[r][0]], orders[r][0]))
    if mode == "coverage" and seen is not None:
        chosen = _covering(orders, by_best, spacing, seen)
    else:
        chosen = _greedy(orders, by_best, spacing)
    rank = sorted(range(regions), key=lambda r: (-score[chosen[r]], -entropy[chosen[r]], chosen[r]))
    labels = np.empty_like(raw)
    for new_label, r in enumerate(rank):
        labels[raw == r] = new_label
    return Partition(labels, np.array([chosen[r] for r in rank], dtype=np.int64))


def _greedy(orders: list[np.ndarray], by_best: list[int], spacing: Spacing) -> dict[int, int]:
    """Going down the regions best first, each takes its first candidate apart from those chosen, else its best."""
    chosen: dict[int, int] = {}
    for r in by_best:
        apart = spacing.apart(orders[r], chosen.values())
        chosen[r] = int(orders[r][np.argmax(apart)] if apart.any() else orders[r][0])
    return chosen


def _covering(orders: list[np.ndarray], by_best: list[int], spacing: Spacing, seen: Coverage) -> dict[int, int]:
    """Each region's candidate that, beside the others' picks, sees most; repeated until no pick changes.

    The best region keeps its best view (the best of all), so the first camera is the best view. The first
    pass goes down the other regions best first, beside the picks made so far; a region with no candidate
    apart from the others keeps its best candidate.
    """
    chosen: dict[int, int] = {by_best[0]: int(orders[by_best[0]][0])}
    for round_ in range(_COVERAGE_ROUNDS):
        changed = False
        for r in by_best[1:]:
            others = [v for s, v in chosen.items() if s != r]
            apart = spacing.apart(orders[r], others)
            pool = orders[r][apart] if apart.any() else orders[r][:1]
            pick = int(pool[np.argmax(seen.with_each(others, pool))])  # ties: the better candidate
            changed |= chosen.get(r) != pick
            chosen[r] = pick
        if not changed and round_ > 0:
            break
    return chosen


def partition_covering(
    js: np.ndarray,
    directions: np.ndarray,
    entropy: np.ndarray,
    cover: float,
    seen: Coverage,
    separation: float = 0.0,
    angular_weight: float = 0.0,
    most: int = MAX_COVER_REGIONS,
    min_angle: float = MIN_CAMERA_ANGLE,
) -> tuple[Partition, bool]:
    """The paper's minimal set: the fewest good views (up to ``most``) that together see ``cover`` of what all
    views see, each region the views nearest its camera. Returns the partition and whether it reached ``cover``.

    Greedy: each camera is the good view, apart from those chosen, that adds most; it stops at ``cover``, at
    ``most``, or when no good view adds anything. A larger ``cover`` only adds cameras to a smaller one's.
    ``separation`` (JS bits) is 0 by default here: what a camera adds already keeps look-alikes out.
    """
    spacing = Spacing(js, _angles(directions), separation, min_angle)
    good = good_views(entropy, 1)
    target = cover * seen.everything
    cameras: list[int] = []
    share = 0.0
    while len(cameras) < min(most, len(entropy)) and (share < target or not cameras):
        pool = good[spacing.apart(good, cameras)]
        shares = seen.with_each(cameras, pool) if len(pool) else np.zeros(0)
        if not len(pool) or (cameras and shares.max() <= share):
            break
        best = int(np.argmax(shares))
        cameras.append(int(pool[best]))
        share = float(shares[best])
    distance = view_distance(js, directions, angular_weight)
    labels = np.argmin(distance[:, cameras], axis=1)
    labels[cameras] = np.arange(len(cameras))
    rank = sorted(range(len(cameras)), key=lambda r: (-entropy[cameras[r]], cameras[r]))
    numbered = np.empty_like(labels)
    for new_label, r in enumerate(rank):
        numbered[labels == r] = new_label
    return Partition(numbered.astype(np.int64), np.array([cameras[r] for r in rank], np.int64)), share >= target
