# SPDX-License-Identifier: GPL-3.0-or-later
"""Coverage (what the cameras see together) and the regions it shapes, on volumes with a known answer and on the
bundled ones: balanced regions, good views, spread over the sphere, and more seen than by most random sets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from blender_viewsel import api
from blender_viewsel.cli import main
from blender_viewsel.core import pipeline, preparation
from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.core.coverage import Coverage
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.result import Result
from blender_viewsel.core.settings import Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu.numpy_backend import NumpyBackend

FACES = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
OPAQUE = "0.2:0,0.3:1,1:1"  # the block (0.5) and the blobs (1) opaque, the wells (0) empty


def wells(faces, n=48, depth=14, radius=3.0, half_angle=38.0):
    """An opaque block with a blob at the bottom of a conical well under each face of ``faces``: each blob is
    seen only from directions within ``half_angle`` of its face. Returns the volume and the blobs' importance."""
    centre = np.full(3, n / 2)
    points = np.indices((n, n, n)).reshape(3, -1).T + 0.5
    data = np.full(n**3, 0.5, np.float32)
    importance = np.zeros(n**3, np.float32)
    for face in np.asarray(faces, dtype=float):
        offset = points - (centre + face * (n / 2 - depth))
        along, distance = offset @ face, np.linalg.norm(offset, axis=1)
        data[(along > 0) & (along >= distance * np.cos(np.radians(half_angle)))] = 0.0
        data[distance <= radius] = 1.0
        importance[distance <= radius] = 1.0
    return VolumeData(data.reshape(n, n, n), source="wells.npy"), VolumeData(importance.reshape(n, n, n))


@pytest.mark.parametrize("faces", [FACES[::2], FACES], ids=["three", "six"])
def test_one_camera_faces_each_blob(faces):
    volume, importance = wells(faces, half_angle=35.0 if len(faces) == 3 else 38.0)
    settings = Settings(partitions=len(faces), importance_mode="replace")
    result = api.evaluate(volume, OPAQUE, importance=importance, settings=settings, backend="numpy")
    directions = np.array([result.views[v].direction for v in result.representatives])
    facing = np.argmax(directions @ np.asarray(faces, dtype=float).T, axis=1)
    assert sorted(facing.tolist()) == list(range(len(faces)))
    assert (np.max(directions @ np.asarray(faces, dtype=float).T, axis=1) > np.cos(np.radians(35))).all()
    assert result.coverage.relative > 0.95


def measured(volume: VolumeData, tf: str, settings: Settings = Settings(), sphere="octahedron:2"):
    """The Result of a run, what each of its views sees (``Coverage``), its field provider and its backend."""
    sphere, backend = parse_sphere(sphere), NumpyBackend(threads=2)
    provider = preparation.SingleVolume(volume, parse_transfer_function(tf), settings, backend)
    result, found, _ = pipeline.measured_run(provider, sphere, backend)
    return result, found.seen, provider, backend


def smooth_field(n=24, seed=0):
    field = gaussian_filter(np.random.default_rng(seed).random((n, n, n)), 2.0).astype(np.float32)
    return VolumeData(field, source="field.npy")


def brute_force(volume, provider, backend, views, directions) -> float:
    """sum_j W_j max_r v_j(r) / sum_j W_j over every kept voxel, from whole visibility volumes."""
    opacity, inverse = next(provider.fields())
    kept = inverse > 0
    weight = 1.0 / inverse[kept].astype(np.float64)
    with backend:
        backend.open(VolumeFields(opacity, provider.scored[0].spacing))
        seen = np.max([backend.visibility(directions[v])[kept] for v in views], axis=0)
    return float(weight @ seen / weight.sum())


def test_coverage_matches_a_brute_force_computation():
    volume = smooth_field()
    result, _, provider, backend = measured(volume, "0.4:0,0.7:0.5,1:0.8", Settings(partitions=4), "octahedron:1")
    assert result.settings["js_method"] == "exact" and result.coverage.voxels == result.coverage.kept
    directions = np.array([v.direction for v in result.views])
    cameras = brute_force(volume, provider, backend, result.representatives, directions)
    everything = brute_force(volume, provider, backend, range(len(directions)), directions)
    assert result.coverage.cameras == pytest.approx(cameras, abs=1e-5)
    assert result.coverage.all_views == pytest.approx(everything, abs=1e-5)
    assert sum(result.coverage.added) == pytest.approx(result.coverage.cameras, abs=1e-9)
    assert all(a >= -1e-12 for a in result.coverage.added)
    first = brute_force(volume, provider, backend, result.representatives[:1], directions)
    assert result.coverage.added[0] == pytest.approx(first, abs=1e-5)


def test_coverage_on_sampled_voxels_estimates_the_whole():
    volume = smooth_field(64)
    settings = Settings(partitions=4, atom_budget=20000)
    result, _, provider, backend = measured(volume, "0.4:0,0.7:0.5,1:0.8", settings, "octahedron:1")
    assert result.settings["js_method"] != "exact" and 0 < result.coverage.voxels < result.coverage.kept
    directions = np.array([v.direction for v in result.views])
    cameras = brute_force(volume, provider, backend, result.representatives, directions)
    assert result.coverage.cameras == pytest.approx(cameras, abs=0.02)


def test_cover_picks_more_cameras_for_a_larger_share_and_says_how_many(tmp_path):
    volume = smooth_field(32, seed=2)
    counts = []
    for cover in (0.5, 0.8, 0.95):
        result = api.evaluate(volume, "0.4:0,0.7:0.5,1:0.8", settings=Settings(cover=cover), backend="numpy")
        counts.append(len(result.representatives))
        assert result.settings["partitions"] == counts[-1] and result.settings["cover"] == cover
        reached = result.coverage.relative >= cover
        assert reached or any("--cover" in note for note in result.notes)
    assert counts == sorted(counts) and counts[-1] > counts[0]
    np.save(tmp_path / "field.npy", volume.data)
    out = tmp_path / "auto.json"
    argv = ["evaluate", str(tmp_path / "field.npy"), "--tf", "0.4:0,0.7:0.5,1:0.8", "--partitions", "auto",
            "--quiet", "--json", str(out)]  # fmt: skip
    assert main(argv, log=lambda *a, **k: None) == 0
    data = json.loads(out.read_text())
    assert data["settings"]["cover"] == 0.9 and data["settings"]["partitions"] == len(data["representatives"])
    assert Result.read(str(out)).coverage.relative == pytest.approx(data["coverage"]["cameras"] /
                                                                    data["coverage"]["all_views"])  # fmt: skip


@pytest.mark.parametrize(
    "settings, message",
    [
        (Settings(cover=0.9, partitions=3), "leave the number of regions automatic"),
        (Settings(cover=0.9, representative="likely"), "takes --representative coverage"),
        (Settings(cover=1.5), "--cover must be"),
    ],
)
def test_cover_refuses_what_cannot_go_with_it(settings, message):
    with pytest.raises(ViewselError, match=message):
        api.evaluate(smooth_field(12), "ramp", settings=settings, backend="numpy")


def test_cover_is_refused_for_a_time_series_before_the_work():
    steps = [smooth_field(12, seed) for seed in range(2)]
    with pytest.raises(ViewselError, match="--cover needs a single volume"):
        api.evaluate_series(steps, "ramp", settings=Settings(cover=0.9), backend="numpy")


def test_the_table_says_what_the_cameras_see(capsys, tmp_path):
    np.save(tmp_path / "field.npy", smooth_field(16).data)
    assert main(["evaluate", str(tmp_path / "field.npy"), "--sphere", "octahedron:1", "--partitions", "3",
                 "--quiet"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "adds" in out and "3 cameras see " in out and "of what all 32 views see" in out


def figures(result: Result, seen: Coverage, rng) -> dict:
    """The issue's four figures: region sizes, cameras at or above the median view, the smallest angle between
    cameras, and the share of random sets of as many views that see less."""
    entropy = np.array([v.entropy for v in result.views])
    directions = np.array([v.direction for v in result.views])
    cameras = result.representatives
    cosines = directions[cameras] @ directions[cameras].T
    np.fill_diagonal(cosines, -1.0)
    share = seen.share(cameras)
    random_sets = [seen.share(rng.choice(len(entropy), len(cameras), replace=False)) for _ in range(300)]
    return {
        "sizes": result.region_sizes(),
        "good": int(np.count_nonzero(entropy[cameras] >= np.median(entropy))),
        "angle": float(np.degrees(np.arccos(np.clip(cosines.max(), -1, 1)))),
        "beats": float(np.mean(np.array(random_sets) < share)),
    }


BUNDLED = {
    "tooth, the demo's": ("data/tooth.nrrd", "0.45:0,0.55:0.015,0.75:0.03,0.85:0.7,1:0.9", None),
    "tooth, bone": ("data/tooth.nrrd", "0.4:0,0.6:0.6,1:0.9", None),
    "bonsai": ("data/bonsai.nrrd", "ramp", 128),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BUNDLED))
def test_bundled_volumes_get_balanced_regions_of_good_spread_covering_cameras(case):
    path, tf, size = BUNDLED[case]
    volume = api.read_volume(path)
    result, seen, _, _ = measured(volume, tf, Settings(partitions=5, max_resolution=size))
    found = figures(result, seen, np.random.default_rng(0))
    assert max(found["sizes"]) <= 4 * min(found["sizes"]), found
    assert found["good"] == 5, found
    assert found["angle"] >= 30.0, found
    assert found["beats"] > 0.5, found
