# SPDX-License-Identifier: GPL-3.0-or-later
"""View regions: exactly K of them, numbered by rank, with the representative each mode asks for."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.partition import cluster_views, partition_views, view_distance
from blender_viewsel.core.view_sphere import tessellate


def grouped_js(groups, within=0.01, between=1.0) -> np.ndarray:
    """A JS matrix of views in ``groups`` (lists of view indices): small inside a group, large across."""
    views = sum(len(g) for g in groups)
    js = np.full((views, views), between)
    for g in groups:
        js[np.ix_(g, g)] = within
    np.fill_diagonal(js, 0.0)
    return js


def random_js(views, seed) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = rng.random((views, 4))
    p = points / points.sum(axis=1, keepdims=True)
    from blender_viewsel.core.measures import js_matrix

    return js_matrix(p)


DIRECTIONS = tessellate("octahedron", 1).directions  # 32 views


@pytest.mark.parametrize("regions", [1, 2, 3, 5, 8, 31, 32])
def test_exactly_k_regions(regions):
    js = random_js(32, seed=regions)
    rng = np.random.default_rng(regions)
    entropy = rng.random(32)
    part = partition_views(js, DIRECTIONS, entropy, rng.random(32), regions)
    assert sorted(set(part.labels.tolist())) == list(range(regions))
    assert len(part.representatives) == regions
    assert len(set(part.representatives.tolist())) == regions
    for r, v in enumerate(part.representatives):
        assert part.labels[v] == r


def test_exactly_k_regions_with_ties():
    # Many identical views (JS 0): the tree has ties; still K regions.
    js = grouped_js([list(range(10)), list(range(10, 20))], within=0.0, between=0.5)
    for regions in (2, 3, 7, 20):
        labels = cluster_views(view_distance(js, DIRECTIONS[:20]), regions)
        assert sorted(set(labels.tolist())) == list(range(regions))


def test_too_many_regions():
    js = random_js(8, seed=0)
    with pytest.raises(ViewselError, match="at most 8"):
        partition_views(js, DIRECTIONS[:8], np.zeros(8), np.zeros(8), 9)
    with pytest.raises(ViewselError):
        partition_views(js, DIRECTIONS[:8], np.zeros(8), np.zeros(8), 0)


def test_clusters_follow_the_js_groups():
    groups = [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8, 10, 11]]
    js = grouped_js(groups)
    entropy = np.arange(12, dtype=float)
    part = partition_views(js, DIRECTIONS[:12], entropy, np.zeros(12), 3, separation=0.0)
    for g in groups:
        assert len(set(part.labels[g].tolist())) == 1
    assert len(set(part.labels.tolist())) == 3


def test_entropy_representatives_are_region_maxima_numbered_by_rank():
    groups = [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8, 10, 11]]
    js = grouped_js(groups)
    entropy = np.array([5.0, 1.0, 3.0, 9.0, 2.0, 4.0, 6.0, 8.0, 3.5, 7.0, 0.5, 4.5])
    part = partition_views(js, DIRECTIONS[:12], entropy, np.zeros(12), 3, mode="entropy", separation=0.0)
    # Group maxima: view 3 (9.0), view 7 (8.0), view 11 (4.5), ranked in that order.
    assert part.representatives.tolist() == [3, 7, 11]
    assert part.labels[3] == 0 and part.labels[7] == 1 and part.labels[11] == 2
    for r, v in enumerate(part.representatives):
        members = np.flatnonzero(part.labels == r)
        assert entropy[v] == entropy[members].max()


def test_likely_and_unlikely_representatives():
    groups = [[0, 1, 2, 3], [4, 5, 6, 7]]
    js = grouped_js(groups)
    entropy = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    likelihood = np.array([0.2, 0.9, 0.5, 0.1, 0.3, 0.4, 0.8, 0.6])
    likely = partition_views(js, DIRECTIONS[:8], entropy, likelihood, 2, mode="likely", separation=0.0)
    assert sorted(likely.representatives.tolist()) == [1, 6]
    # Ranked by likelihood: view 1 (0.9) before view 6 (0.8).
    assert likely.representatives.tolist() == [1, 6]
    unlikely = partition_views(js, DIRECTIONS[:8], entropy, likelihood, 2, mode="unlikely", separation=0.0)
    assert unlikely.representatives.tolist() == [3, 4]  # the least likely (0.1) ranks first
    for part, pick in ((likely, np.argmax), (unlikely, np.argmin)):
        for r, v in enumerate(part.representatives):
            members = np.flatnonzero(part.labels == r)
            assert v == members[pick(likelihood[members])]


def test_likely_ties_are_broken_by_entropy():
    js = grouped_js([[0, 1, 2], [3, 4, 5]])
    entropy = np.array([1.0, 3.0, 2.0, 1.0, 1.0, 0.5])
    likelihood = np.array([0.5, 0.5, 0.5, 0.2, 0.2, 0.2])
    part = partition_views(js, DIRECTIONS[:6], entropy, likelihood, 2, mode="likely", separation=0.0)
    assert part.representatives.tolist() == [1, 3]  # region 2: entropy tie too, lower index wins


def test_unknown_representative_mode():
    js = grouped_js([[0, 1], [2, 3]])
    with pytest.raises(ViewselError, match="representative"):
        partition_views(js, DIRECTIONS[:4], np.zeros(4), np.zeros(4), 2, mode="best")


def test_greedy_separation_moves_the_lower_ranked_region_to_its_next_best():
    groups = [[0, 1, 2], [3, 4, 5]]
    js = grouped_js(groups)
    js[0, 3] = js[3, 0] = 0.05  # the two regions' best views look alike
    entropy = np.array([5.0, 4.0, 3.0, 4.5, 3.5, 1.0])
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, separation=0.1)
    assert part.representatives.tolist() == [0, 4]
    # Without separation the region keeps its best.
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, separation=0.0)
    assert part.representatives.tolist() == [0, 3]


def test_greedy_separation_keeps_the_best_when_nothing_is_far_enough():
    groups = [[0, 1, 2], [3, 4, 5]]
    js = grouped_js(groups, within=0.01, between=0.5)
    entropy = np.array([5.0, 4.0, 3.0, 4.5, 3.5, 1.0])
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, separation=1.0)
    assert part.representatives.tolist() == [0, 3]


def test_angular_weight_blends_in_angle():
    js = random_js(32, seed=9)
    content = view_distance(js, DIRECTIONS, 0.0)
    np.testing.assert_allclose(content, np.sqrt(js / 2))
    angle = view_distance(js, DIRECTIONS, 1.0)
    np.testing.assert_allclose(angle, np.arccos(np.clip(DIRECTIONS @ DIRECTIONS.T, -1, 1)) / np.pi, atol=1e-7)
    with pytest.raises(ViewselError, match="angular"):
        view_distance(js, DIRECTIONS, 1.5)
    # With all weight on angle, regions are contiguous caps: each view's nearest sample is in its region
    # for most views.
    part = partition_views(js, DIRECTIONS, np.zeros(32), np.zeros(32), 4, angular_weight=1.0)
    a = np.arccos(np.clip(DIRECTIONS @ DIRECTIONS.T, -1, 1))
    np.fill_diagonal(a, np.inf)
    nearest = a.argmin(axis=1)
    assert np.mean(part.labels == part.labels[nearest]) > 0.8
