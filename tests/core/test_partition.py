# SPDX-License-Identifier: GPL-3.0-or-later
"""View regions: exactly K of them, numbered by rank, with the representative each mode asks for.

The regions are k-medoids whose medoids are good views (entropy at or above the median), so each kind of
representative picks among a region's good views. Synthetic JS matrices here put the views on arbitrary
directions, so the tests of JS separation set ``min_angle=0``.
"""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core.coverage import Coverage
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.partition import cluster_views, good_views, partition_covering, partition_views, view_distance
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
    entropy = np.array([1.0, 5.0, 2.0, 6.0, 3.0, 7.0, 4.0, 8.0])  # good views: 1 and 3, 5 and 7
    likelihood = np.array([0.2, 0.9, 0.5, 0.1, 0.3, 0.4, 0.8, 0.6])
    likely = partition_views(js, DIRECTIONS[:8], entropy, likelihood, 2, mode="likely", min_angle=0)
    # Ranked by likelihood: view 1 (0.9) before view 7 (0.6); view 6 (0.8) is more likely but a poor view.
    assert likely.representatives.tolist() == [1, 7]
    unlikely = partition_views(js, DIRECTIONS[:8], entropy, likelihood, 2, mode="unlikely", min_angle=0)
    assert unlikely.representatives.tolist() == [3, 5]  # the least likely good view (0.1) ranks first
    good = good_views(entropy, 2)
    for part, pick in ((likely, np.argmax), (unlikely, np.argmin)):
        for r, v in enumerate(part.representatives):
            members = np.intersect1d(np.flatnonzero(part.labels == r), good)
            assert v == members[pick(likelihood[members])]


def test_a_group_of_poor_views_gets_no_camera_of_its_own():
    # Views 0-3 look alike and are all poor: their region's medoid must be a good view, so they join one.
    js = grouped_js([[0, 1, 2, 3], [4, 5], [6, 7]], within=0.01, between=0.5)
    entropy = np.array([1.0, 1.0, 1.0, 1.0, 6.0, 5.0, 8.0, 7.0])
    part = partition_views(js, DIRECTIONS[:8], entropy, np.zeros(8), 3, mode="entropy", min_angle=0)
    assert all(entropy[v] >= np.median(entropy) for v in part.representatives)
    assert sorted(part.representatives.tolist()) == [4, 6, 7] or sorted(part.representatives.tolist()) == [4, 5, 6]


def test_likely_ties_are_broken_by_entropy():
    js = grouped_js([[0, 1, 2], [3, 4, 5]])
    entropy = np.array([1.0, 3.0, 2.0, 2.5, 2.5, 0.5])  # good: 1, 2 and 3, 4
    likelihood = np.array([0.5, 0.5, 0.5, 0.2, 0.2, 0.2])
    part = partition_views(js, DIRECTIONS[:6], entropy, likelihood, 2, mode="likely", min_angle=0)
    assert part.representatives.tolist() == [1, 3]  # region 2: entropy tie too, lower index wins


def test_unknown_representative_mode():
    js = grouped_js([[0, 1], [2, 3]])
    with pytest.raises(ViewselError, match="representative"):
        partition_views(js, DIRECTIONS[:4], np.zeros(4), np.zeros(4), 2, mode="best")


def test_greedy_separation_moves_the_lower_ranked_region_to_its_next_best():
    groups = [[0, 1, 2], [3, 4, 5]]
    js = grouped_js(groups)
    js[0, 3] = js[3, 0] = 0.05  # the two regions' best views look alike
    entropy = np.array([5.0, 4.0, 3.0, 4.5, 4.2, 1.0])  # good: 0, 3, 4
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, "entropy", separation=0.1, min_angle=0)
    assert part.representatives.tolist() == [0, 4]
    # Without separation the region keeps its best.
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, "entropy", separation=0.0, min_angle=0)
    assert part.representatives.tolist() == [0, 3]


def test_greedy_separation_keeps_the_best_when_nothing_is_far_enough():
    groups = [[0, 1, 2], [3, 4, 5]]
    js = grouped_js(groups, within=0.01, between=0.5)
    entropy = np.array([5.0, 4.0, 3.0, 4.5, 4.2, 1.0])
    part = partition_views(js, DIRECTIONS[:6], entropy, np.zeros(6), 2, "entropy", separation=1.0, min_angle=0)
    assert part.representatives.tolist() == [0, 3]


def test_representatives_keep_the_camera_angle_apart_where_they_can():
    js = random_js(32, seed=4)
    entropy = np.random.default_rng(4).random(32)
    part = partition_views(js, DIRECTIONS, entropy, np.zeros(32), 5, "entropy")
    cosines = DIRECTIONS[part.representatives] @ DIRECTIONS[part.representatives].T
    np.fill_diagonal(cosines, -1.0)
    assert np.degrees(np.arccos(cosines.max())) >= 30.0


def test_angular_weight_blends_in_angle():
    js = random_js(32, seed=9)
    content = view_distance(js, DIRECTIONS, 0.0)
    np.testing.assert_allclose(content, np.sqrt(js / 2))
    angle = view_distance(js, DIRECTIONS, 1.0)
    np.testing.assert_allclose(angle, np.arccos(np.clip(DIRECTIONS @ DIRECTIONS.T, -1, 1)) / np.pi, atol=1e-7)
    with pytest.raises(ViewselError, match="angular"):
        view_distance(js, DIRECTIONS, 1.5)
    # With all weight on angle, regions are caps: each is connected on the view sphere's triangulation.
    sphere = tessellate("octahedron", 1)
    part = partition_views(js, DIRECTIONS, np.zeros(32), np.zeros(32), 4, angular_weight=1.0)
    neighbours = sphere.neighbours()
    for region in range(4):
        members = set(np.flatnonzero(part.labels == region).tolist())
        reached, frontier = set(), [min(members)]
        while frontier:
            view = frontier.pop()
            if view not in reached:
                reached.add(view)
                frontier += [int(n) for n in neighbours[view] if int(n) in members]
        assert reached == members, region


def _covering_case(views=32, voxels=400, seed=3):
    """A JS matrix and what each view sees: voxels seen by the few views near their own direction."""
    rng = np.random.default_rng(seed)
    where = rng.normal(size=(voxels, 3))
    where /= np.linalg.norm(where, axis=1, keepdims=True)
    visibility = np.clip(DIRECTIONS[:views] @ where.T, 0.0, 1.0).astype(np.float32) ** 4
    seen = Coverage.from_visibility(visibility, rng.random(voxels) + 0.5, voxels)
    return random_js(views, seed), rng.random(views) + 10.0, seen


def test_coverage_representatives_see_more_than_entropy_ones():
    js, entropy, seen = _covering_case()
    covering = partition_views(js, DIRECTIONS, entropy, np.zeros(32), 4, "coverage", seen=seen)
    best = partition_views(js, DIRECTIONS, entropy, np.zeros(32), 4, "entropy", seen=seen)
    assert covering.representatives[0] == int(np.argmax(entropy))  # the best view is always the first camera
    assert seen.share(covering.representatives) >= seen.share(best.representatives)
    # Each pick is the good view of its region that adds most beside the others.
    good = good_views(entropy, 4)
    for r, v in enumerate(covering.representatives[1:], 1):
        others = [int(u) for u in covering.representatives if u != v]
        members = np.intersect1d(np.flatnonzero(covering.labels == r), good)
        assert seen.with_each(others, np.array([v]))[0] >= seen.with_each(others, members).max() - 1e-12


def test_cover_takes_the_fewest_cameras_and_more_for_a_larger_share():
    js, entropy, seen = _covering_case()
    sets = []
    for cover in (0.3, 0.5, 0.7, 0.9):
        part, reached = partition_covering(js, DIRECTIONS, entropy, cover, seen, min_angle=0)
        cameras = part.representatives.tolist()
        assert reached == (seen.relative(cameras) >= cover)
        # Every view is in one region, numbered by rank (entropy), each camera in its own.
        assert sorted(set(part.labels.tolist())) == list(range(len(cameras)))
        assert [part.labels[v] for v in cameras] == list(range(len(cameras)))
        assert entropy[cameras].tolist() == sorted(entropy[cameras].tolist(), reverse=True)
        if reached and len(cameras) > 1:  # one camera fewer would not do
            fewer, _ = partition_covering(js, DIRECTIONS, entropy, cover, seen, most=len(cameras) - 1, min_angle=0)
            assert seen.relative(fewer.representatives) < cover
        sets.append(set(cameras))
    for smaller, larger in zip(sets, sets[1:], strict=False):
        assert smaller <= larger  # monotone in the share: a larger one only adds cameras
    assert len(sets[-1]) > len(sets[0])
