# SPDX-License-Identifier: GPL-3.0-or-later
"""Each step of a keyed camera path lands on the frame that shows that step, whatever the files' first number.

Checked on real files, as Blender loads them: at each keyed frame the volume sequence's evaluated grids
come from the file holding that step's data (``VolumeGrids.frame_filepath``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")

from blender_viewsel.core.formats import read_volume, vdb  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402
from blender_viewsel.scene import camera_path, material  # noqa: E402

FAST = ["--sphere", "octahedron:0", "--partitions", "2", "--backend", "numpy", "--quiet"]


def _step_data(count: int) -> list[np.ndarray]:
    """A lump that moves, and a level that rises, so that every step's data differ."""
    return [sphere_volume(12, offset=(i - count / 2, 0.0, 0.0)) * (1.0 + 0.25 * i) for i in range(count)]


def _write_series(folder: Path, numbers, extension: str) -> list[np.ndarray]:
    folder.mkdir()
    data = _step_data(len(numbers))
    for number, values in zip(numbers, data, strict=True):
        path = folder / f"step_{number:04d}{extension}"
        if extension == ".vdb":
            vdb.write_vdb(VolumeData(values), path)
        else:
            np.save(path, values)
    return data


def _shown_file(obj, frame: int) -> str:
    """The file Blender loads for volume ``obj`` at scene frame ``frame`` ("" when it shows none)."""
    bpy.context.scene.frame_set(frame)
    grids = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.grids
    grids.load()
    return grids.frame_filepath


def _keyed_frames(obj) -> list[int]:
    (rig,) = [o for o in bpy.data.objects if o.get(camera_path.RIG_TAG) == obj.name and o.type == "EMPTY"]
    return [int(k.co.x) for k in camera_path.rotation_fcurves(rig)[0].keyframe_points]


def _check_steps_on_their_frames(obj, data: list[np.ndarray]) -> list[int]:
    """Each keyed frame shows the data of its step; returns the frames."""
    frames = _keyed_frames(obj)
    assert len(frames) == len(data)
    for frame, values in zip(frames, data, strict=True):
        shown = _shown_file(obj, frame)
        assert shown, f"frame {frame} shows no file"
        np.testing.assert_allclose(read_volume(bpy.path.abspath(shown)).data, values, rtol=1e-6)
    assert _shown_file(obj, frames[0] - 1) == "" and _shown_file(obj, frames[-1] + 1) == ""
    return frames


@pytest.mark.parametrize("first", [0, 1, 7])
@pytest.mark.parametrize("extension", [".npy", ".vdb"])
def test_headless_series_keys_each_step_on_its_frame(tmp_path, first, extension):
    from blender_viewsel import cli

    data = _write_series(tmp_path / "series", range(first, first + 4), extension)
    out = tmp_path / "out"
    argv = ["evaluate", str(tmp_path / "series"), *FAST, "--json", str(out / "r.json"), "--blend", str(out / "s.blend")]
    assert cli.main(argv, log=lambda *a, **k: None) == 0
    assert [s["frame"] for s in json.loads((out / "r.json").read_text())["steps"]] == list(range(first, first + 4))
    bpy.ops.wm.open_mainfile(filepath=str(out / "s.blend"))
    obj = bpy.context.scene.viewsel.result_object
    assert _check_steps_on_their_frames(obj, data) == [1, 2, 3, 4]
    if extension == ".vdb":  # a VDB sequence is used as it is: nothing written beside the .blend
        assert bpy.path.abspath(obj.data.filepath) == str(tmp_path / "series" / f"step_{first:04d}.vdb")
        assert not (out / "viewsel_volumes").exists()
    else:  # converted files keep the source's numbers
        assert sorted(p.name for p in (out / "viewsel_volumes").iterdir()) == [
            f"step_{n:04d}.vdb" for n in range(first, first + 4)
        ]


@pytest.mark.parametrize("extension", [".npy", ".vdb"])
def test_a_series_numbered_with_gaps_is_keyed_by_position(tmp_path, extension):
    """Numbers 0, 2, 5 cannot name a sequence's files: they are written numbered 1..3 (a VDB series too)."""
    from blender_viewsel import cli

    data = _write_series(tmp_path / "series", (0, 2, 5), extension)
    out = tmp_path / "out"
    argv = ["evaluate", str(tmp_path / "series"), *FAST, "--blend", str(out / "s.blend")]
    assert cli.main(argv, log=lambda *a, **k: None) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out / "s.blend"))
    obj = bpy.context.scene.viewsel.result_object
    assert _check_steps_on_their_frames(obj, data) == [1, 2, 3]
    assert sorted(p.name for p in (out / "viewsel_volumes").iterdir()) == ["step_0001.vdb", "step_0002.vdb",
                                                                           "step_0003.vdb"]  # fmt: skip


def test_operators_key_a_zero_based_series_on_its_frames(tmp_path, fast_settings):
    """The Series path (converted), then the sequence object itself: both key the steps where they show."""
    data = _write_series(tmp_path / "series", range(4), ".npy")
    scene = bpy.context.scene
    scene.frame_start = 11
    props = scene.viewsel_series
    props.source = str(tmp_path / "series")
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    obj = bpy.context.active_object
    assert "FINISHED" in bpy.ops.viewsel.create_camera_path()
    assert _check_steps_on_their_frames(obj, data) == [11, 12, 13, 14]

    props.source = ""  # the active sequence: its .vdb files 0..3
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    assert [s["frame"] for s in json.loads(props.result_json)["steps"]] == [0, 1, 2, 3]
    assert "FINISHED" in bpy.ops.viewsel.create_camera_path()
    assert _check_steps_on_their_frames(obj, data) == [11, 12, 13, 14]


@pytest.mark.parametrize("first", [0, 7])
def test_a_vdb_sequence_imported_by_blender_is_keyed_on_its_frames(tmp_path, fast_settings, first):
    """Blender's own importer numbers a 0-based sequence with frame offset -1; the path follows it."""
    data = _write_series(tmp_path / "series", range(first, first + 3), ".vdb")
    names = sorted(os.listdir(tmp_path / "series"))
    bpy.ops.object.volume_import(filepath=str(tmp_path / "series" / names[0]), directory=str(tmp_path / "series"),
                                 files=[{"name": n} for n in names])  # fmt: skip
    obj = bpy.context.active_object
    assert obj.data.frame_offset == first - 1
    material.assign(obj, "density", (0.0, 2.0), 1.0)  # the add-on's transfer function, to score the sequence
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    assert "FINISHED" in bpy.ops.viewsel.create_camera_path()
    assert _check_steps_on_their_frames(obj, data) == [1, 2, 3]


def test_a_raw_series_is_brought_in_with_its_reading_options(tmp_path):
    """What ``evaluate FOLDER --shape --dtype --blend`` needs of the scene's import (see scene/headless.py)."""
    from blender_viewsel.scene import volume

    folder = tmp_path / "raw"
    folder.mkdir()
    data = [np.round(100 * d).astype(np.uint8) for d in _step_data(3)]
    for i, values in enumerate(data):
        values.transpose(2, 1, 0).tofile(folder / f"r_{i}.raw")  # x fastest on disk
    obj, steps = volume.import_series(bpy.context, str(folder), None, shape="12,12,12", dtype="uint8")
    assert obj.data.frame_duration == 3 and len(steps) == 3
    for frame, values in zip((1, 2, 3), data, strict=True):
        np.testing.assert_array_equal(read_volume(bpy.path.abspath(_shown_file(obj, frame))).data, values)
