# SPDX-License-Identifier: GPL-3.0-or-later
"""Regions of the view sphere and the representative view of each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ViewselError

REPRESENTATIVES = ("entropy", "likely", "unlikely")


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
    angle = np.arccos(np.clip(directions @ directions.T, -1.0, 1.0)) / np.pi
    return (1.0 - angular_weight) * content + angular_weight * angle


def cluster_views(distance: np.ndarray, regions: int) -> np.ndarray:
    """Average-linkage clustering into exactly ``regions`` groups (labels 0..regions-1, unordered)."""
    from scipy.cluster.hierarchy import cut_tree, linkage
    from scipy.spatial.distance import squareform

    views = len(distance)
    if regions < 1:
        raise ViewselError(f"--partitions must be at least 1, got {regions}")
    if regions > views:
        raise ViewselError(f"--partitions {regions} is more than the {views} views; ask for at most {views}")
    if regions == views:
        return np.arange(views)
    if regions == 1:
        return np.zeros(views, dtype=np.int64)
    symmetric = (distance + distance.T) / 2.0
    np.fill_diagonal(symmetric, 0.0)
    tree = linkage(squareform(symmetric, checks=False), method="average")
    return cut_tree(tree, n_clusters=regions).ravel().astype(np.int64)


def candidate_order(members: np.ndarray, entropy: np.ndarray, likelihood: np.ndarray, mode: str) -> np.ndarray:
    """A region's views, best candidate first, for the chosen kind of representative."""
    if mode not in REPRESENTATIVES:
        raise ViewselError(f"--representative must be one of {', '.join(REPRESENTATIVES)}, got {mode!r}")
    e, lik = entropy[members], likelihood[members]
    if mode == "entropy":
        keys = (members, -e)
    elif mode == "likely":
        keys = (members, -e, -lik)
    else:
        keys = (members, -e, lik)
    return members[np.lexsort(keys)]  # last key is primary; view index breaks ties


def partition_views(
    js: np.ndarray,
    directions: np.ndarray,
    entropy: np.ndarray,
    likelihood: np.ndarray,
    regions: int,
    mode: str = "entropy",
    separation: float = 0.0,
    angular_weight: float = 0.0,
) -> Partition:
    """Cluster, pick each region's representative, and keep representatives apart.

    Regions are ranked by their best candidate's score. Going down that rank,
    a region whose best candidate is within ``separation`` bits of an already
    chosen representative takes its next candidate (greedy); if none is far
    enough it keeps its best.
    """
    raw = cluster_views(view_distance(js, directions, angular_weight), regions)
    orders = [candidate_order(np.flatnonzero(raw == r), entropy, likelihood, mode) for r in range(regions)]
    score = {"entropy": entropy, "likely": likelihood, "unlikely": -likelihood}[mode]
    rank = sorted(range(regions), key=lambda r: (-score[orders[r][0]], -entropy[orders[r][0]], orders[r][0]))
    labels = np.empty_like(raw)
    chosen: list[int] = []
    for new_label, r in enumerate(rank):
        labels[raw == r] = new_label
        pick = next((v for v in orders[r] if all(js[v, c] >= separation for c in chosen)), orders[r][0])
        chosen.append(int(pick))
    return Partition(labels, np.array(chosen, dtype=np.int64))
