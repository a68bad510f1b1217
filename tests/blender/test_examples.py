# SPDX-License-Identifier: GPL-3.0-or-later
"""The scripts in examples/, run as a user runs them (``python examples/X.py ARGS`` with the bpy module), on
small inputs; then what each made is opened and checked."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from conftest import sphere_volume

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--views", "20", "--width", "32", "--samples", "1", "--backend", "numpy"]


def run_example(name: str, *args, cwd: Path) -> subprocess.CompletedProcess:
    """The example in its own process from this checkout, with no PYTHONPATH (a checkout runs them as they are),
    and this run's private Blender user folder."""
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    command = [sys.executable, str(ROOT / "examples" / name), *map(str, args)]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture
def batch_made(tmp_path):
    """examples/batch_to_blends.py over two volumes and one broken file: (its run, the output folder)."""
    folder = tmp_path / "volumes"
    folder.mkdir()
    np.save(folder / "ball.npy", sphere_volume(16))
    np.save(folder / "lump.npy", sphere_volume(16, offset=(3.0, 0.0, 0.0)))
    (folder / "broken.nrrd").write_text("not a nrrd")
    done = run_example("batch_to_blends.py", folder, tmp_path / "out", "--regions", "2", *SMALL, cwd=tmp_path)
    return done, tmp_path / "out"


def test_batch_makes_a_blend_with_cameras_and_stills_per_volume(batch_made):
    done, out = batch_made
    assert done.returncode == 2, done.stderr  # the broken file is told and skipped; the others are made
    assert "skipped: " in done.stdout and "broken.nrrd" in done.stdout
    for name in ("ball", "lump"):
        assert f"{name}: 2 cameras, 2 stills" in done.stdout
        assert sorted(p.name for p in (out / name / "stills").iterdir()) == ["view_01.png", "view_02.png"]
        assert (out / name / "contact_sheet.png").is_file() and (out / "results" / f"{name}.npy.json").is_file()
        bpy.ops.wm.open_mainfile(filepath=str(out / f"{name}.blend"))
        viewpoints = bpy.data.collections["Viewpoints"].objects
        assert sorted(o["viewsel_rank"] for o in viewpoints if o.type == "CAMERA") == [1, 2]
        assert len(bpy.context.scene.viewsel.views) == 20
    assert not (out / "broken.blend").exists()


def test_score_active_camera_ranks_the_best_camera_first(batch_made, tmp_path):
    _, out = batch_made
    done = run_example("score_active_camera.py", out / "ball.blend", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    first, rank = done.stdout.strip().splitlines()[-2:]
    assert first.startswith(f"{first.split()[0]} bits") and "sampled views" in first and "stale" not in first
    assert rank.startswith("rank 1 of 21: ")
    second = run_example("score_active_camera.py", out / "ball.blend", "--camera", "View 02", cwd=tmp_path)
    assert second.returncode == 0 and second.stdout.strip().splitlines()[-1].startswith("rank ")  # by its rank
    missing = run_example("score_active_camera.py", out / "ball.blend", "--camera", "Nope", cwd=tmp_path)
    assert missing.returncode == 2 and "error: no object 'Nope'" in missing.stderr


def test_render_series_keys_the_path_and_renders_a_frame_per_step(tmp_path):
    steps = []
    for step in range(3):
        steps.append(tmp_path / f"blob_{step + 1:03d}.npy")
        np.save(steps[-1], sphere_volume(14, offset=(2.0 * step - 2.0, 0.0, 0.0)))
    done = run_example("render_series.py", steps[0], tmp_path / "out", *SMALL, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "3 steps" in done.stdout
    frames = sorted((tmp_path / "out" / "frames").glob("frame_*.png"))
    assert [f.name for f in frames] == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "out" / "series.blend"))
    from blender_viewsel.scene import camera_path

    camera = bpy.context.scene.camera
    keys = [len(curve.keyframe_points) for curve in camera_path.rotation_fcurves(camera.parent)]
    assert keys == [3, 3, 3, 3] and list(camera.parent["viewsel_frames"]) == [1, 2, 3]


def test_a_bad_argument_is_one_line_and_exit_2(tmp_path):
    done = run_example("render_series.py", tmp_path / "nothing_here", tmp_path / "out", cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.strip().startswith("error: ")
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()
