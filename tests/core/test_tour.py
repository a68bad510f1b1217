# SPDX-License-Identifier: GPL-3.0-or-later
"""The tour's order and geometry without bpy: the least turning, holds at every view, great circles, no flips."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from blender_viewsel.core import framing, tour
from blender_viewsel.core.errors import ViewselError


def _directions(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    units = rng.normal(size=(count, 3))
    return units / np.linalg.norm(units, axis=1, keepdims=True)


def _brute_force(angles: np.ndarray, loop: bool) -> float:
    count = len(angles)
    closing = [0] if loop and count > 1 else []
    return min(tour.path_length([0, *rest, *closing], angles) for rest in itertools.permutations(range(1, count)))


@pytest.mark.parametrize("loop", [False, True])
@pytest.mark.parametrize("count", [1, 2, 3, 4, 5, 6, 7, 8])
def test_order_turns_least_from_the_best_view(count, loop):
    for seed in range(3):
        directions = _directions(count, seed)
        order = tour.tour_order(directions, loop)
        angles = tour.turn_angles(directions)
        visits = order[:-1] if loop and count > 1 else order
        assert order[0] == 0 and sorted(visits) == list(range(count))  # from the best, each view once
        if loop and count > 1:
            assert order[-1] == 0
        assert tour.path_length(order, angles) == pytest.approx(_brute_force(angles, loop), abs=1e-9)


def test_order_of_the_equator_goes_round_not_back_and_forth():
    angles = np.radians([0, 200, 40, 160, 80, 120])  # around the equator, given out of order
    directions = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
    assert tour.tour_order(directions) == [0, 2, 4, 5, 3, 1]
    assert tour.tour_order(directions, loop=True) in ([0, 2, 4, 5, 3, 1, 0], [0, 1, 3, 5, 4, 2, 0])


def test_many_views_get_a_good_order_without_the_exact_search():
    directions = _directions(tour.EXACT_LIMIT + 8, seed=4)
    angles = tour.turn_angles(directions)
    order = tour.tour_order(directions)
    assert order[0] == 0 and sorted(order) == list(range(len(directions)))
    greedy = tour._nearest_neighbour(angles)
    assert tour.path_length(order, angles) <= tour.path_length(greedy, angles) + 1e-12
    # 2-opt leaves no two crossing edges: no reversal shortens it.
    assert tour._two_opt(list(order), angles, loop=False) == order


@pytest.fixture(scope="module")
def plan():
    return tour.plan_tour(_directions(6, seed=7), hold=5, quarter_turn=20)


def _position(plan, frame) -> np.ndarray:
    return framing.rotation_matrix(plan.pose_at(frame)[0])[:, 2]  # the camera sits on the rig's +Z


def test_the_camera_holds_each_view_standing_as_its_camera_does(plan):
    assert plan.views[0] == 0 and sorted(plan.views) == list(range(6))
    for stop, view in enumerate(plan.views):
        upright = framing.rotation_matrix(framing.look_at(plan.directions[stop]))
        assert plan.directions[stop] == pytest.approx(_directions(6, seed=7)[view])
        assert plan.leave[stop] - plan.arrive[stop] == 5 - 1  # held 5 frames
        for frame in range(plan.arrive[stop], plan.leave[stop] + 1):
            np.testing.assert_allclose(plan.camera_matrix_at(frame), upright, atol=1e-9)
            np.testing.assert_allclose(_position(plan, frame), plan.directions[stop], atol=1e-9)


def test_moves_take_time_in_proportion_to_the_turn(plan):
    for stop in range(len(plan.views) - 1):
        angle = math.acos(np.clip(plan.directions[stop] @ plan.directions[stop + 1], -1, 1))
        assert plan.arrive[stop + 1] - plan.leave[stop] == max(tour.MIN_MOVE, round(20 * angle / (0.5 * math.pi)))
    assert plan.frame_range == (1, plan.leave[-1])
    assert [k[0] for k in plan.keys()] == sorted({*plan.arrive, *plan.leave})


def test_moves_follow_the_great_circle_eased_in_and_out(plan):
    for stop in range(len(plan.views) - 1):
        a, b = plan.directions[stop], plan.directions[stop + 1]
        normal = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
        start, end = plan.leave[stop], plan.arrive[stop + 1]
        frames = np.linspace(start, end, 41)
        positions = np.array([_position(plan, f) for f in frames])
        assert np.abs(positions @ normal).max() < 1e-9  # in the plane of the two views: the great circle
        travelled = np.arccos(np.clip(positions @ a, -1, 1))
        assert np.all(np.diff(travelled) >= -1e-12)  # forward only, from a to b
        assert travelled[-1] == pytest.approx(math.acos(np.clip(a @ b, -1, 1)))
        steps = np.diff(travelled)
        assert steps[0] < steps[len(steps) // 2] and steps[-1] < steps[len(steps) // 2]  # eased at both ends


def test_no_flips_continuous_rotation_and_the_camera_always_faces_the_centre(plan):
    frames = np.linspace(*plan.frame_range, 800)
    rotations = np.array([plan.pose_at(f)[0] for f in frames])
    assert np.all(np.sum(rotations[1:] * rotations[:-1], axis=1) > 0.99)  # no sign flips, no jumps
    keys = np.array([rotation for _, rotation, _ in plan.keys()])
    assert np.all(np.sum(keys[1:] * keys[:-1], axis=1) >= 0)  # keys agree in sign: the short way
    rolls = np.array([plan.pose_at(f)[1] for f in frames])
    assert np.abs(np.diff(rolls)).max() < 0.05  # the roll turns smoothly, never spins round
    for frame in frames[::40]:
        camera = plan.camera_matrix_at(frame)
        np.testing.assert_allclose(camera.T @ camera, np.eye(3), atol=1e-9)
        # Looking down its -Z from where it stands: straight at the centre, at the same distance (1).
        np.testing.assert_allclose(-camera[:, 2], -_position(plan, frame), atol=1e-9)


def test_a_loop_comes_back_to_the_best_view():
    directions = _directions(4, seed=2)
    plan = tour.plan_tour(directions, hold=3, quarter_turn=10, loop=True, start=11)
    assert plan.views[0] == plan.views[-1] == 0 and len(plan.views) == 5
    assert plan.arrive[0] == 11
    np.testing.assert_allclose(plan.camera_matrix_at(plan.arrive[-1]), plan.camera_matrix_at(11), atol=1e-9)


def test_one_view_and_bad_timings():
    plan = tour.plan_tour([(0.0, 0.0, 1.0)], hold=4)
    assert plan.views == (0,) and plan.frame_range == (1, 4)
    np.testing.assert_allclose(plan.camera_matrix_at(2.5), framing.rotation_matrix(framing.look_at((0, 0, 1))))
    with pytest.raises(ViewselError, match="at least 1 frame"):
        tour.plan_tour([(1.0, 0.0, 0.0)], hold=0)
    with pytest.raises(ViewselError, match="at least one view"):
        tour.tour_order(np.zeros((0, 3)))


def test_render_target_folder_or_video(tmp_path):
    assert tour.is_frames_folder("out/frames/") and tour.is_frames_folder(str(tmp_path))
    assert not tour.is_frames_folder(str(tmp_path / "tour.mp4"))
