# SPDX-License-Identifier: GPL-3.0-or-later
"""Conditional entropy over time, the best fixed view, segments, the DP camera path, JSON and plot."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from blender_viewsel import cli
from blender_viewsel.core import drawing, path_search
from blender_viewsel.core import timevarying as tv
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.pipeline import evaluate, run
from blender_viewsel.core.result import conditional_entropies, path_views
from blender_viewsel.core.settings import SeriesOptions, Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu import NumpyBackend

DATA = Path(__file__).resolve().parents[2] / "data"
N = 16
SPHERE = parse_sphere("octahedron:1")  # 32 views, neighbours about 30-40 degrees apart
SETTINGS = Settings(partitions=3)
RAMP = parse_transfer_function("ramp")


def _blob(n: int = N, centre=(0.5, 0.5, 0.5), radius: float = 0.15) -> np.ndarray:
    g = (np.arange(n) + 0.5) / n
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    return np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2) / (2 * radius**2)).astype(
        np.float32
    )


def _slab_series(axes: list[int]) -> list[VolumeData]:
    """A blob behind an opaque slab on the low side of axis ``axes[i]`` at step i: the best view moves."""
    steps = []
    for i, axis in enumerate(axes):
        data = _blob()
        index = [slice(None)] * 3
        index[axis] = slice(0, 3)
        data[tuple(index)] = 2.0
        steps.append(VolumeData(data, source=f"slab{i}.npy", name=f"slab{i}"))
    return steps


def _evaluate(steps, **options):
    return run(tv.evaluate_series(steps, RAMP, SPHERE, NumpyBackend(), SETTINGS, SeriesOptions(**options)))


@pytest.fixture(scope="module")
def moving():
    """Slab on x for three steps, then on y for three: per-step best views far apart."""
    steps = _slab_series([0, 0, 0, 1, 1, 1])
    free = _evaluate(steps, path_penalty=0.0, max_turn=180.0)
    return steps, free, conditional_entropies(free)


def test_total_is_the_sum_of_conditional_entropies(moving):
    _, result, entropy = moving
    assert entropy.shape == (6, SPHERE.count)
    totals = np.array([v.total_entropy for v in result.views])
    np.testing.assert_allclose(totals, entropy.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose([v.entropy for v in result.views], totals)
    assert result.best == result.series.best_fixed.view == int(np.argmax(totals))


@pytest.mark.parametrize("k", [0.1, 0.5, 0.9])
def test_still_series_scores_as_its_static_step(k):
    data = _blob(centre=(0.4, 0.55, 0.5)) + 0.3 * _blob(centre=(0.7, 0.3, 0.6), radius=0.1)
    volume = VolumeData(data, source="still.npy")
    static = run(evaluate(volume, RAMP, SPHERE, NumpyBackend(), SETTINGS))
    expected = np.array([v.entropy for v in static.views])
    result = _evaluate([volume] * 3, k=k)
    entropy = conditional_entropies(result)
    for step in entropy:
        np.testing.assert_allclose(step, expected, rtol=0, atol=2e-5)
    assert [s.kept_voxels for s in result.series.steps] == [result.series.steps[0].kept_voxels] * 3


def test_zero_penalty_follows_the_per_step_best(moving):
    _, result, entropy = moving
    best = entropy.argmax(axis=1)
    angles = path_search.angle_matrix(SPHERE.directions)
    # The premise: the best view jumps between far-apart samples when the slab moves.
    assert math.degrees(angles[best[2], best[3]]) > 45
    assert path_views(result) == best.tolist()


def test_huge_penalty_keeps_one_fixed_view(moving):
    steps, _, _ = moving
    result = _evaluate(steps, path_penalty=1e6, max_turn=180.0)
    assert path_views(result) == [result.series.best_fixed.view] * len(steps)
    assert result.series.path_summary.motion_radians == 0.0


@pytest.mark.parametrize("max_turn", [20.0, 45.0])
def test_no_step_turns_faster_than_max_turn(moving, max_turn):
    _, free, entropy = moving
    views, _ = path_search.best_path(entropy, SPHERE.directions, 0.0, max_turn)
    angles = np.degrees(path_search.angle_matrix(SPHERE.directions))
    assert all(angles[a, b] <= max_turn + 1e-6 for a, b in zip(views[:-1], views[1:], strict=True))
    result = _evaluate(moving[0], path_penalty=0.0, max_turn=max_turn)
    assert max(p.turn_degrees for p in result.series.path) <= max_turn + 1e-6


def test_dp_path_matches_brute_force():
    rng = np.random.default_rng(7)
    directions = rng.normal(size=(6, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    entropy = rng.random((5, 6)) * 3
    for penalty, max_turn in ((0.0, 180.0), (0.8, 70.0), (2.5, 120.0), (0.3, 1.0)):
        views, score = path_search.best_path(entropy, directions, penalty, max_turn)
        angles = np.degrees(path_search.angle_matrix(directions))
        best = -np.inf
        for path in itertools.product(range(6), repeat=5):
            if all(angles[a, b] <= max_turn for a, b in zip(path[:-1], path[1:], strict=True) if a != b):
                best = max(best, path_search.path_score(entropy, directions, path, penalty))
        assert score == pytest.approx(best, abs=1e-9)
        assert path_search.path_score(entropy, directions, views, penalty) == pytest.approx(best, abs=1e-9)


def test_segments(moving):
    _, result, entropy = moving
    auto = result.series.segments
    # Two segments, cut where the slab moves (step 3 sees the change and may go either way).
    assert len(auto) == 2 and auto[0].start == 0 and auto[1].end == 5
    assert auto[0].end + 1 == auto[1].start in (3, 4)
    assert auto[0].view != auto[1].view
    for segment in auto:
        block = entropy[segment.start : segment.end + 1]
        assert segment.view == int(np.argmax(block.sum(axis=0)))
        assert segment.entropy == pytest.approx(block.sum(axis=0).max())
    assert [(a, b) for a, b, _ in path_search.find_segments(entropy, 4)] == [(0, 1), (2, 3), (4, 4), (5, 5)]
    # One odd step does not cut a run: it joins its neighbour.
    noisy = np.zeros((5, 3))
    noisy[:, 0] = 1.0
    noisy[2, 1] = 2.0
    assert path_search.find_segments(noisy) == [(0, 4, 0)]
    noisy[:, 2] = 1.0 - 1e-7  # a tie within rounding does not cut either
    assert path_search.find_segments(noisy) == [(0, 4, 0)]
    noisy[3:, 2] = 3.0
    assert path_search.find_segments(noisy) == [(0, 2, 0), (3, 4, 2)]


def test_json_sections(moving):
    _, result, _ = moving
    data = json.loads(result.to_json())
    assert data["schema"] == "blender_viewsel.result/2"
    assert [s["step"] for s in data["steps"]] == list(range(6))
    view = data["views"][0]
    assert len(view["conditional_entropy"]) == 6
    assert view["total_entropy"] == pytest.approx(sum(view["conditional_entropy"]), abs=1e-5)
    assert set(data["best_fixed"]) >= {"view", "direction", "total_entropy"}
    assert all(set(p) >= {"step", "view", "direction"} for p in data["path"])
    assert data["settings"]["k"] == 0.9 and data["settings"]["max_turn"] == 180.0


def test_one_value_range_for_all_steps():
    low, high = _blob(), 3.0 * _blob()
    steps = [VolumeData(low, source="a"), VolumeData(high, source="b")]
    result = _evaluate(steps)
    assert result.settings["tf_range"] == [pytest.approx(float(low.min())), pytest.approx(float(high.max()))]
    fixed = parse_transfer_function("ramp", (0.0, 10.0))
    set_range = run(tv.evaluate_series(steps, fixed, SPHERE, NumpyBackend(), SETTINGS, SeriesOptions()))
    assert set_range.settings["tf_range"] == [0.0, 10.0]


def test_bad_series_and_options():
    steps = _slab_series([0, 1])
    with pytest.raises(ViewselError, match="at least 2 steps"):
        _evaluate(steps[:1])
    with pytest.raises(ViewselError, match="grid shape"):
        _evaluate([steps[0], VolumeData(np.zeros((4, 4, 4), np.float32))])
    for options, message in (({"k": 1.0}, "--k"), ({"segments": 3}, "--segments"), ({"max_turn": 0}, "--max-turn")):
        with pytest.raises(ViewselError, match=message):
            _evaluate(steps, **options)


def test_plot_png(moving, tmp_path):
    _, result, _ = moving
    path = tmp_path / "plot.png"
    drawing.write_entropy_plot(result, path)
    image = np.asarray(Image.open(path))
    assert image.shape == (drawing.PLOT_SIZE[1], drawing.PLOT_SIZE[0], 4)
    colours = {tuple(c) for c in image.reshape(-1, 4)[::7]}
    assert drawing._PATH in colours and drawing._FIXED in colours
    views = drawing.path_views(result)
    switches = [i for i in range(1, len(views)) if views[i] != views[i - 1]]
    assert switches  # the slab moves: the free path switches view
    left, right, top, bottom = drawing._MARGIN
    width, height = drawing.PLOT_SIZE
    for step in switches:  # a dotted line in the path's colour down the plot at each switch
        x = round(left + step * (width - left - right - 1) / (len(views) - 1))
        column = image[top + 20 : height - bottom - 10, x]
        assert np.sum(np.all(column == drawing._PATH, axis=1)) > 0.3 * len(column)


def test_cli_on_a_folder_and_on_netcdf(tmp_path):
    for step in _slab_series([0, 0, 1]):
        np.save(tmp_path / step.source, step.data)
    out, plot = tmp_path / "series.json", tmp_path / "series.png"
    lines = []
    argv = ["evaluate", str(tmp_path), "--sphere", "octahedron:1", "--backend", "numpy", "--partitions", "3"]
    argv += ["--quiet", "--json", str(out), "--plot", str(plot), "--segments", "2", "--max-turn", "60"]
    assert cli.main(argv, log=lambda *a, **k: lines.append(a)) == 0
    data = json.loads(out.read_text())
    assert len(data["segments"]) == 2 and len(data["path"]) == 3
    assert Image.open(plot).mode == "RGBA"
    argv = ["evaluate", str(DATA / "contour.cdf"), "--grid", "T", "--sphere", "octahedron:0", "--backend", "numpy"]
    argv += ["--quiet", "--partitions", "2", "--json", str(out)]
    assert cli.main(argv, log=lambda *a, **k: lines.append(a)) == 0
    assert len(json.loads(out.read_text())["steps"]) == 7


def test_json_round_trip(moving, tmp_path):
    from blender_viewsel.core.result import Result

    _, result, entropy = moving
    path = tmp_path / "series.json"
    result.write(str(path))
    back = Result.read(str(path))
    np.testing.assert_allclose(conditional_entropies(back), entropy, atol=1e-6)
    assert path_views(back) == path_views(result)
