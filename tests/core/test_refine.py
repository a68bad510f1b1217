# SPDX-License-Identifier: GPL-3.0-or-later
"""Refinement past the samples (core.refine), the starting points, and evaluate --refine / --starting-points."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_scoring import command, lopsided, root

from blender_viewsel.core import refine
from blender_viewsel.core.pipeline import evaluate, run
from blender_viewsel.core.result import Result
from blender_viewsel.core.scoring import ViewScorer, angle_between
from blender_viewsel.core.settings import ExploreOptions, Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu.numpy_backend import NumpyBackend

RAMP = parse_transfer_function("ramp")


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def drained(generator):
    return run(generator)


def test_the_compass_steps_the_same_angle_four_ways():
    here = unit([0.2, -0.5, 0.7])
    points = refine.compass(here, 4.0)
    assert points.shape == (4, 3)
    np.testing.assert_allclose(np.linalg.norm(points, axis=1), 1.0)
    np.testing.assert_allclose([angle_between(here, p) for p in points], 4.0, rtol=1e-9)
    # Two axes across ``here``, each both ways: opposite pairs, at right angles to each other.
    np.testing.assert_allclose(np.dot(points[0] - points[1], points[2] - points[3]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(points[0] + points[1], here), 0.0, atol=1e-12)


def test_the_search_climbs_to_a_smooth_peak_within_its_last_step():
    peak = unit([0.3, 0.4, 0.85])
    calls = []

    def entropies(directions):
        calls.append(len(directions))
        return 10.0 * (directions @ peak)

    start = unit([0.0, 0.2, 1.0])
    direction, entropy, path, evaluations = drained(refine.refine_view(entropies, start, 10.0 * start @ peak, 10.0))
    assert angle_between(direction, peak) < 2 * refine.MIN_STEP
    assert entropy == pytest.approx(10.0 * direction @ peak)
    assert [p.entropy for p in path] == sorted(p.entropy for p in path) and len(path) > 2
    np.testing.assert_allclose(path[0].direction, start)
    assert path[0].step_degrees == 0.0
    assert min(p.step_degrees for p in path[1:]) >= refine.MIN_STEP
    assert evaluations == sum(calls) <= refine.MAX_EVALUATIONS


def test_the_search_stays_where_it_is_allowed():
    peak = unit([1.0, 0.0, 0.0])
    start = unit([0.0, 0.0, 1.0])
    inside = lambda d: angle_between(d, start) < 20.0  # noqa: E731 - a small rule for the test
    search = refine.refine_view(lambda ds: ds @ peak, start, float(start @ peak), 8.0, inside)
    direction, entropy, path, _ = drained(search)
    assert all(inside(np.asarray(p.direction)) for p in path)
    assert 12.0 < angle_between(direction, start) < 20.0  # as far toward the peak as the region lets it


def test_a_start_on_a_peak_stays_put():
    peak = unit([0.0, 1.0, 0.0])
    direction, entropy, path, evaluations = drained(refine.refine_view(lambda ds: ds @ peak, peak, 1.0, 5.0))
    assert len(path) == 1 and entropy == 1.0 and np.allclose(direction, peak)
    assert evaluations == 4 * 4  # four halvings from 5 degrees to under 0.5, four candidates each


@pytest.fixture(scope="module")
def refined_result():
    volume = VolumeData(lopsided(18), source="lopsided.npy")
    sphere = parse_sphere("octahedron:1")
    explore = ExploreOptions(refine=True, starting_points=4)
    result = run(evaluate(volume, RAMP, sphere, NumpyBackend(), Settings(partitions=3), explore=explore))
    return volume, result


def test_every_representative_is_refined_within_its_region(refined_result):
    volume, result = refined_result
    assert [r.view for r in result.refined] == result.representatives
    keeper = {r.region: refine.region_keeper(result, r.region) for r in result.refined}
    with run(ViewScorer.prepare(volume, RAMP, Settings(partitions=3), NumpyBackend())) as scorer:
        for r in result.refined:
            assert r.gain >= 0 and r.gain == pytest.approx(r.entropy - r.start_entropy)
            assert r.start == result.views[r.view].direction and r.region == result.views[r.view].partition
            assert keeper[r.region](np.asarray(r.direction))
            assert r.path[0].direction == r.start and r.path[-1].direction == r.direction
            assert scorer.score(r.direction).entropy == pytest.approx(r.entropy, abs=1e-9)
            assert r.angle_degrees == pytest.approx(angle_between(r.start, r.direction))
    assert any(r.gain > 0 for r in result.refined)
    assert "explore" in result.timings


def test_starting_points_are_the_most_unstable_views(refined_result):
    _, result = refined_result
    instability = np.array([v.instability for v in result.views])
    expected = sorted(range(len(instability)), key=lambda i: (-instability[i], i))[:4]
    assert [p.view for p in result.starting_points] == expected
    assert [p.instability for p in result.starting_points] == sorted(instability, reverse=True)[:4]


def test_refined_and_starting_points_survive_json(refined_result):
    _, result = refined_result
    back = Result.from_dict(json.loads(result.to_json()))
    assert [r.view for r in back.refined] == [r.view for r in result.refined]
    assert back.refined[0].path[-1].entropy == pytest.approx(result.refined[0].path[-1].entropy, abs=1e-6)
    assert [p.view for p in back.starting_points] == [p.view for p in result.starting_points]


def test_results_without_them_have_no_such_keys():
    volume = VolumeData(lopsided(12), source="lopsided.npy")
    result = run(evaluate(volume, RAMP, parse_sphere("octahedron:1"), NumpyBackend(), Settings(partitions=2)))
    data = json.loads(result.to_json())
    assert "refined" not in data and "starting_points" not in data
    back = Result.from_dict(data)
    assert back.refined is None and back.starting_points is None


def test_starting_points_skip_views_without_neighbours():
    volume = VolumeData(lopsided(12), source="lopsided.npy")
    result = run(evaluate(volume, RAMP, parse_sphere("octahedron:1"), NumpyBackend(), Settings(partitions=2)))
    result.views[0].instability = None
    points = refine.starting_points(result, 100)
    assert len(points) == len(result.views) - 1 and 0 not in [p.view for p in points]


def test_the_first_step_reaches_halfway_to_the_nearest_sample(refined_result):
    _, result = refined_result
    directions = np.array([v.direction for v in result.views])
    nearest = min(angle_between(directions[0], d) for d in directions[1:])
    assert refine.first_step(result, 0) == pytest.approx(0.5 * nearest)
    assert 5.0 < refine.first_step(result, 0) < 30.0
    assert math.isfinite(refine.first_step(result, 0))


# ----------------------------------------------------------------------------- the command line


def test_evaluate_refine_and_starting_points_on_the_command_line(tmp_path, monkeypatch):
    monkeypatch.chdir(root())
    path = tmp_path / "r.json"
    argv = ["evaluate", "data/tooth.nrrd", "--tf", "0.4:0,0.6:0.6,1:0.9", "--max-resolution", "24", "--sphere",
            "octahedron:1", "--partitions", "3", "--refine", "--starting-points", "2", "--quiet",
            "--json", str(path)]  # fmt: skip
    code, out, _ = command(argv)
    assert code == 0
    data = json.loads(path.read_text())
    assert len(data["refined"]) == 3 and len(data["starting_points"]) == 2
    assert "refined best:" in out and "starting points (most unstable first):" in out
    for entry in data["refined"]:
        assert f"{entry['entropy']:.4f}" in out


def test_refine_and_perspective_are_refused_for_a_series(tmp_path):
    for i in range(2):
        np.save(tmp_path / f"s{i}.npy", lopsided(8) * (i + 1))
    files = [str(tmp_path / f"s{i}.npy") for i in range(2)]
    code, _, err = command(["evaluate", *files, "--refine", "--quiet"])
    assert code == 2 and "--refine scores one volume on this machine" in err
    code, _, err = command(["evaluate", *files, "--projection", "perspective", "--quiet"])
    assert code == 2 and "--projection perspective scores one volume" in err
