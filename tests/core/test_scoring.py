# SPDX-License-Identifier: GPL-3.0-or-later
"""The single-view scorer (core.scoring) and the ``score`` command."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from blender_viewsel.cli import main
from blender_viewsel.core import framing, preparation, scoring
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.pipeline import evaluate, run
from blender_viewsel.core.preparation import volume_radius
from blender_viewsel.core.result import Result
from blender_viewsel.core.settings import DEFAULT_CAMERA_DISTANCE, ExploreOptions, Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.visibility import Eye
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu.numpy_backend import NumpyBackend

RAMP = parse_transfer_function("ramp")
PERSPECTIVE = ExploreOptions(projection="perspective")


def lopsided(n: int = 20) -> np.ndarray:
    """A soft ball with a dense lump off to one side: views differ."""
    x, y, z = np.meshgrid(*[np.arange(n, dtype=np.float64)] * 3, indexing="ij")
    c = (n - 1) / 2
    data = np.exp(-((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2) / (n * n / 16))
    data += 1.5 * ((x - 0.7 * n) ** 2 + (y - 0.3 * n) ** 2 + (z - 0.6 * n) ** 2 < (n / 6) ** 2)
    return data.astype(np.float32)


@pytest.fixture(scope="module")
def volume():
    # Not at the origin, and anisotropic: object space is the volume's own.
    return VolumeData(lopsided(), spacing=(1.0, 1.2, 0.9), origin=(5.0, -3.0, 2.0), source="lopsided.npy")


def scorer_of(volume, explore=ExploreOptions(), **settings) -> scoring.ViewScorer:
    return run(scoring.ViewScorer.prepare(volume, RAMP, Settings(**settings), NumpyBackend(), explore=explore))


def result_of(volume, explore=ExploreOptions(), **settings) -> Result:
    sphere = parse_sphere("octahedron:1")
    return run(evaluate(volume, RAMP, sphere, NumpyBackend(), Settings(partitions=3, **settings), explore=explore))


@pytest.fixture(scope="module")
def result(volume):
    return result_of(volume)


def test_a_direction_scores_as_the_evaluation_scored_it(volume, result):
    with scorer_of(volume) as scorer:
        for j in (0, 5, 17):
            assert scorer.score(result.views[j].direction).entropy == pytest.approx(result.views[j].entropy, abs=1e-6)
        batch = scorer.entropies([result.views[j].direction for j in range(8)])
    np.testing.assert_allclose(batch, [v.entropy for v in result.views[:8]], atol=1e-6)


def test_a_perspective_direction_scores_as_the_perspective_evaluation(volume):
    perspective = result_of(volume, PERSPECTIVE)
    with scorer_of(volume, PERSPECTIVE) as scorer:
        score = scorer.score(perspective.views[9].direction)
    assert score.entropy == pytest.approx(perspective.views[9].entropy, abs=1e-6)
    assert score.distance == pytest.approx(DEFAULT_CAMERA_DISTANCE)


def test_the_camera_create_cameras_makes_sees_the_whole_volume_as_the_perspective_view(volume, result):
    """A camera where camera_shot puts it frames the bounding sphere: nothing is cut away, and it scores like the
    Eye at that distance."""
    placed = framing.PlacedVolume.of(volume.center, volume.extent)
    fov = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 16 / 9)
    direction = result.views[4].direction
    shot = framing.camera_shot(placed, direction, fov)
    camera = scoring.Camera.looking_at(shot.location, volume.center, fov, 16 / 9)
    np.testing.assert_allclose(camera.position, shot.location)
    with scorer_of(volume, PERSPECTIVE) as scorer:
        seen = scorer.score(camera)
        as_eye = scorer.score(direction)
    assert seen.framed == 1.0 and seen.distance == pytest.approx(DEFAULT_CAMERA_DISTANCE)
    assert seen.entropy == pytest.approx(as_eye.entropy, abs=1e-9)
    np.testing.assert_allclose(seen.direction, direction, atol=1e-9)


def test_voxels_outside_a_narrow_frame_count_as_unseen(volume):
    with scorer_of(volume) as scorer:
        position = volume.center + np.array([0.0, 0.0, 3.0 * scorer.radius])
        narrow = scoring.Camera.looking_at(position, volume.center, math.radians(10.0), 1.5)
        wide = scoring.Camera.looking_at(position, volume.center, math.radians(60.0), 1.5)
        mask = scorer.frame_mask(narrow)
        assert scorer.frame_mask(wide) is None
        # The mask, voxel by voxel, against projecting each voxel's centre.
        points = np.stack(np.indices(volume.shape), axis=-1) * volume.spacing + volume.origin
        local = points @ narrow.to_camera[:3, :3].T + narrow.to_camera[:3, 3]
        tx, ty = narrow.tangents
        inside = (local[..., 2] < 0) & (np.abs(local[..., 0]) <= -local[..., 2] * tx)
        inside &= np.abs(local[..., 1]) <= -local[..., 2] * ty
        assert np.mean(mask != inside) < 1e-3  # float32 rounding at the frame's edge only
        cut, whole = scorer.score(narrow), scorer.score(wide)
        u = scorer.probabilities_of(Eye.at(position, volume.center), mask)
    assert 0 < cut.framed < 1 and whole.framed == 1.0
    assert cut.entropy < whole.entropy
    assert cut.entropy == pytest.approx(_entropy(u), abs=1e-5)  # the compiled kernels sum the frame in float32


def _entropy(u):
    q = u[u > 0] / u.sum()
    return float(-(q * np.log2(q)).sum())


def test_repeated_scores_skip_the_preparation(volume, result, monkeypatch):
    calls = []
    prepare_fields = preparation.prepare_fields
    monkeypatch.setattr(preparation, "prepare_fields", lambda *a, **k: calls.append(1) or prepare_fields(*a, **k))
    with scorer_of(volume, PERSPECTIVE) as scorer:
        for view in result.views[:6]:
            scorer.score(view.direction)
    assert len(calls) == 1


def test_a_score_is_placed_among_the_sampled_views(volume, result):
    with scorer_of(volume) as scorer:
        direction = np.asarray(result.views[3].direction) + [0.05, 0.0, 0.0]
        score = scorer.score(direction)
        js = scorer.distance(direction, result.views[3].direction)
        assert scorer.distance(direction, direction) == pytest.approx(0.0, abs=1e-12)
    comparison = scoring.compare(score, result, js)
    entropies = np.array([v.entropy for v in result.views])
    assert comparison.better_than == pytest.approx(np.mean(entropies < score.entropy))
    assert comparison.rank == 1 + np.sum(entropies > score.entropy)
    assert comparison.nearest == 3 and 0 < comparison.angle < 5
    assert comparison.region == result.views[3].partition and 0 < js < 0.1
    text = scoring.describe(score, comparison)
    pattern = r"\d+\.\d\d bits: better than \d+% of the 32 sampled views, nearest sample #3 \(\d\.\d deg away, JS"
    assert re.match(pattern, text), text


def test_a_camera_is_ranked_as_the_samples_were_seen(volume, result):
    """A camera on a sample's line of sight ranks where that sample does: its own lens and distance change its
    entropy, and the ranking would otherwise put every camera below orthographic samples (or above)."""
    best = result.views[result.best]
    with scorer_of(volume) as scorer:
        centre = scorer.original.center
        camera = scoring.Camera.looking_at(centre + 3 * scorer.radius * np.asarray(best.direction), centre)
        score = scorer.score(camera)
        comparison = scorer.place(camera, score, result)
    assert abs(score.entropy - best.entropy) > 1e-3, "perspective differs from orthographic here"
    assert comparison.ranked == pytest.approx(best.entropy, abs=1e-5)
    assert comparison.rank == 1 and comparison.nearest == result.best
    assert f"({best.entropy:.2f} seen as the samples were, orthographic)" in scoring.describe(score, comparison)


def test_settings_that_change_the_scores_are_named(volume, result):
    with scorer_of(volume) as scorer:
        assert scorer.setting_differences(result) == []
    with scorer_of(volume, bins=64, opacity_threshold=0.01) as scorer:
        differences = scorer.setting_differences(result)
    assert [d.split(" (")[0] for d in differences] == ["bins", "opacity threshold"]
    assert differences[0] == "bins (64 here, 256 in the result)"
    other_tf = run(scoring.ViewScorer.prepare(volume, parse_transfer_function("tent:0.3"), Settings(), NumpyBackend()))
    with other_tf:
        assert other_tf.setting_differences(result)[0].startswith("transfer function (tent:0.3 here, ramp in the")


@pytest.mark.parametrize("view", [np.array([0.3, -0.5, 0.81]), Eye((0.3, -0.5, 0.81), 40.0)])
def test_one_atom_for_the_whole_volume_sums_as_the_reference(view):
    """The scorer opens the backend with one atom: its mass is sigma, its sums those of the reference reduction."""
    from blender_viewsel.core.backend import VolumeFields, summarize

    rng = np.random.default_rng(2)
    opacity = (rng.random((9, 13, 11)) ** 3).astype(np.float32)
    inverse = (rng.random(opacity.shape) * (rng.random(opacity.shape) < 0.5)).astype(np.float32)
    inverse[:, :, :4] *= rng.random((9, 13, 4)) < 0.1  # slices across z (the sweep axis) kept sparsely
    backend = NumpyBackend()
    backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, max(opacity.shape)))
    got, want = backend.summary(view), summarize(backend.visibility(view), inverse, max(opacity.shape))
    assert got.atom_mass.shape == (1,) and got.atom_mass[0] == pytest.approx(got.sigma, rel=1e-6)
    assert got.sigma == pytest.approx(want.sigma, rel=1e-6) and got.entropy == pytest.approx(want.entropy, abs=1e-6)


def test_a_volume_that_shows_nothing_is_refused_before_any_sweep():
    empty = VolumeData(np.zeros((8, 8, 8), dtype=np.float32) + np.arange(8, dtype=np.float32), source="flat.npy")
    with pytest.raises(ViewselError, match="leaves no voxel"):
        run(scoring.ViewScorer.prepare(empty, parse_transfer_function("0:0,1:0"), Settings(), NumpyBackend()))


def test_a_camera_that_coincides_with_its_target_is_refused():
    with pytest.raises(ViewselError, match="cannot look at"):
        scoring.Camera.looking_at((1, 2, 3), (1, 2, 3))


def test_the_scorer_sees_the_volume_where_the_result_says_it_is(volume):
    """Object space is the Result's center/extent frame: the Eye of a camera is measured from the volume's centre."""
    with scorer_of(volume, PERSPECTIVE) as scorer:
        position = volume.center + np.array([0.0, 4.0 * scorer.radius, 0.0])
        score = scorer.score(scoring.Camera.looking_at(position, volume.center, math.radians(70), 1.0))
    np.testing.assert_allclose(score.direction, (0.0, 1.0, 0.0), atol=1e-12)
    assert score.distance == pytest.approx(4.0)
    assert volume_radius(volume) == pytest.approx(0.5 * np.linalg.norm(volume.extent))


# ----------------------------------------------------------------------------- the score command

TOOTH = ["data/tooth.nrrd", "--tf", "0.4:0,0.6:0.6,1:0.9", "--max-resolution", "32"]


@pytest.fixture(scope="module")
def tooth_result(tmp_path_factory):
    path = tmp_path_factory.mktemp("score") / "result.json"
    argv = ["evaluate", *TOOTH, "--sphere", "octahedron:1", "--quiet", "--no-timings", "--json", str(path)]
    assert main(argv, log=lambda *a, **k: None) == 0
    return path


def command(argv) -> tuple[int, str, str]:
    out, err = [], []

    def log(message="", file=None):
        (err if file is not None else out).append(str(message))

    return main(argv, log=log), "\n".join(out), "\n".join(err)


def test_score_prints_the_entropy_and_writes_json(tmp_path, monkeypatch):
    monkeypatch.chdir(root())
    path = tmp_path / "score.json"
    code, out, _ = command(["score", *TOOTH, "--camera", "300,40,80", "--json", str(path)])
    assert code == 0
    entropy = float(re.search(r"entropy: (\d+\.\d+) bits", out).group(1))
    data = json.loads(path.read_text())
    assert data["schema"] == scoring.SCORE_SCHEMA and data["entropy"] == pytest.approx(entropy, abs=1e-4)
    assert data["against"] is None and data["camera"] == "300,40,80"


def test_score_against_a_result_places_the_view(tooth_result, monkeypatch):
    monkeypatch.chdir(root())
    result = Result.read(str(tooth_result))
    best = np.asarray(result.views[result.best].direction)
    direction = ",".join(f"{c:.6f}" for c in best)
    code, out, _ = command(["score", *TOOTH, "--direction", direction, "--against", str(tooth_result)])
    assert code == 0
    # The JSON's direction, rounded to 6 decimals, scores within rounding of the sample itself: first or second.
    assert re.search(r"better than 9[47]% of the 32 sampled views", out)
    assert f"nearest sample #{result.best} (0.0 deg away, JS 0.000 bits)" in out
    assert re.search(r"rank [12] of 33", out)


def test_score_refuses_a_result_evaluated_otherwise(tooth_result, monkeypatch):
    monkeypatch.chdir(root())
    argv = ["score", *TOOTH[:2], "ramp", *TOOTH[3:], "--bins", "64", "--camera", "300,40,80",
            "--against", str(tooth_result)]  # fmt: skip
    code, _, err = command(argv)
    assert code == 2
    assert "evaluated with other settings: transfer function (ramp here, 0.4:0,0.6:0.6,1:0.9 in the result)" in err
    assert "bins (64 here, 256 in the result)" in err
    code, _, err = command(["score", *TOOTH[:3], "--camera", "-300,40,80", "--against", str(tooth_result)])
    assert code == 2 and "max resolution (none here, 32 in the result)" in err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--camera", "51,46,80"], "inside the volume's box"),
        (["--camera", "1,2"], "--camera must be three numbers X,Y,Z"),
        (["--direction", "1,0,0", "--lens", "35"], "--lens describes a --camera"),
        (["--camera", "300,0,0", "--fov", "200"], "--fov must be in (0, 180) degrees"),
        (["--camera", "300,0,0", "--aspect", "wide"], "--aspect must be WIDTH:HEIGHT"),
        (["--camera", "300,0,0", "--against", "missing.json"], "missing.json"),
    ],
)
def test_bad_score_input_is_one_line(extra, message, monkeypatch):
    monkeypatch.chdir(root())
    code, _, err = command(["score", *TOOTH, *extra])
    assert code == 2 and message in err and "Traceback" not in err


def test_score_help_says_coordinates_are_object_space(capsys):
    with pytest.raises(SystemExit):
        main(["score", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "volume's object space" in text and "--camera X,Y,Z" in text and "--against RESULT.json" in text


def root():
    from pathlib import Path

    return Path(__file__).resolve().parents[2]
