# SPDX-License-Identifier: GPL-3.0-or-later
"""The keyed camera path: keys on the path's steps, frames of a volume sequence, no flips, never inside."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from mathutils import Vector  # noqa: E402

from blender_viewsel.core import drawing, framing, series  # noqa: E402
from blender_viewsel.core import timevarying as tv  # noqa: E402
from blender_viewsel.core.errors import ViewselError  # noqa: E402
from blender_viewsel.core.formats import vdb  # noqa: E402
from blender_viewsel.core.pipeline import run  # noqa: E402
from blender_viewsel.core.result import Result, path_views  # noqa: E402
from blender_viewsel.core.settings import SeriesOptions, Settings  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import parse_sphere  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402
from blender_viewsel.gpu import NumpyBackend  # noqa: E402
from blender_viewsel.scene import camera_path, cameras  # noqa: E402

pytestmark = pytest.mark.blender


def _steps(count: int = 4, n: int = 12) -> list[VolumeData]:
    """A blob behind a slab that moves from the x side to the y side and back: the path has to move."""
    g = (np.arange(n) + 0.5) / n
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    steps = []
    for i in range(count):
        data = np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) / 0.03).astype(np.float32)
        index = [slice(None)] * 3
        index[i % 2] = slice(0, 2)
        data[tuple(index)] = 2.0
        steps.append(VolumeData(data, spacing=(1.0, 1.5, 1.0), source=f"s{i}.npy"))
    return steps


def _result(steps, penalty: float = 0.0, max_turn: float = 180.0):
    options = SeriesOptions(path_penalty=penalty, max_turn=max_turn)
    sphere, tf = parse_sphere("octahedron:1"), parse_transfer_function("ramp")
    return run(tv.evaluate_series(steps, tf, sphere, NumpyBackend(), Settings(partitions=2), options))


def _world_camera(scene, camera, frame: float):
    scene.frame_set(int(frame), subframe=frame % 1.0)
    matrix = camera.matrix_world
    return matrix.translation.copy(), (matrix.to_3x3() @ Vector((0, 0, -1))).normalized()


def _check_rig(scene, result, empty, camera, frames, volume_object=None):
    volume = cameras.placed_volume(volume_object, result)
    centre = Vector(volume.world_centre)
    distance = camera.location.length
    # The same framing as Create Cameras: the bounding sphere fills the narrower field of view but for the margin.
    fov = cameras.field_of_view(camera.data, scene)
    assert distance * math.sin(fov / 2) == pytest.approx(framing.MARGIN * volume.radius)
    assert (camera.data.clip_start, camera.data.clip_end) == pytest.approx(framing.clip_planes(distance, volume.radius))
    curves = camera_path.rotation_fcurves(empty)
    assert len(curves) == 4
    for curve in curves:
        assert [k.co.x for k in curve.keyframe_points] == frames
    keys = np.array([[k.co.y for k in c.keyframe_points] for c in curves]).T
    assert np.all(np.sum(keys[1:] * keys[:-1], axis=1) >= 0)  # consecutive keys the short way: no flips
    for step, frame in zip(result.series.path, frames, strict=True):
        position, forward = _world_camera(scene, camera, frame)
        expected = Vector(volume.direction(step.direction))
        assert (position - centre).normalized().dot(expected) == pytest.approx(1.0, abs=1e-5)
        assert forward.dot(-expected) == pytest.approx(1.0, abs=1e-5)  # looking at the centre
    for frame in np.linspace(frames[0], frames[-1], 4 * len(frames)):  # between keys too: on the sphere
        position, _ = _world_camera(scene, camera, float(frame))
        assert (position - centre).length == pytest.approx(distance, rel=1e-4)


def test_path_keys_on_its_steps_without_a_volume_object():
    result = _result(_steps())
    views = path_views(result)
    assert len(set(views)) > 1, "the synthetic series should make the path move"
    scene = bpy.context.scene
    scene.frame_start = 7
    empty, camera = camera_path.create_camera_path(result, None, scene, frames_per_step=5)
    frames = [7.0, 12.0, 17.0, 22.0]
    assert empty.rotation_mode == "QUATERNION" and camera.parent == empty and scene.camera == camera
    assert (scene.frame_start, scene.frame_end) == (7, 22)
    _check_rig(scene, result, empty, camera, frames)
    # Remaking the path replaces the rig rather than adding a second one.
    camera_path.create_camera_path(Result.from_dict(result.to_dict()), None, scene, frames_per_step=5)
    assert sum(1 for o in bpy.data.objects if o.get(camera_path.RIG_TAG) == "") == 2


def test_path_follows_a_vdb_sequence_and_its_transform(tmp_path):
    try:
        vdb.import_openvdb()
    except ViewselError as error:
        pytest.skip(str(error))
    steps = _steps(3)
    names = []
    for number, step in zip((3, 4, 5), steps, strict=True):
        names.append(f"smoke_{number:04d}.vdb")
        vdb.write_vdb(step, tmp_path / names[-1])
    result = _result(series.read_series(tmp_path / names[0]))
    assert [s.frame for s in result.series.steps] == [3, 4, 5]
    bpy.ops.object.volume_import(
        filepath=str(tmp_path / names[0]), directory=str(tmp_path), files=[{"name": n} for n in names]
    )
    volume = bpy.context.active_object
    assert volume.data.is_sequence and volume.data.frame_offset == 2
    volume.location = (4.0, -2.0, 1.0)
    volume.rotation_euler = (0.3, 0.0, 0.8)
    volume.scale = (2.0, 2.0, 2.0)
    volume.data.frame_start = 10
    bpy.context.view_layer.update()
    scene = bpy.context.scene
    empty, camera = camera_path.create_camera_path(result, volume, scene)
    _check_rig(scene, result, empty, camera, [10.0, 11.0, 12.0], volume)
    assert tuple(empty.location) == pytest.approx(tuple(volume.matrix_world @ Vector(result.center)), abs=1e-5)

    longer = _result(_steps(5))
    for i, step in enumerate(longer.series.steps):
        step.frame = 3 + i
    with pytest.raises(ViewselError, match="volume sequence"):
        camera_path.create_camera_path(longer, volume, scene)


def test_operators_evaluate_a_series_and_key_its_path(tmp_path, fast_settings):
    folder = tmp_path / "series"
    folder.mkdir()
    for i, step in enumerate(_steps(3)):
        np.save(folder / f"t{i}.npy", step.data)
    props = bpy.context.scene.viewsel_series
    props.source = str(folder)
    props.path_penalty = 0.0
    props.max_turn = 180.0
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    volume = bpy.context.active_object
    assert volume.data.is_sequence and volume.data.frame_duration == 3
    assert props.result_object == volume and props.plot_image is not None
    assert tuple(props.plot_image.size) == drawing.PLOT_SIZE
    # Evaluating the sequence object itself reads the files it shows and scores the same.
    first = props.result_json
    props.source = ""
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    assert json_views(first) == json_views(props.result_json)
    assert "FINISHED" in bpy.ops.viewsel.create_camera_path()
    camera = bpy.context.scene.camera
    start = volume.data.frame_start
    frames = [k.co.x for k in camera_path.rotation_fcurves(camera.parent)[0].keyframe_points]
    assert frames == [start, start + 1.0, start + 2.0]
    _draw_series_panel()


class _Layout:
    """Stands in for a UILayout: accepts every call, so the panel's draw code runs without a window."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: self


def _draw_series_panel():
    from types import SimpleNamespace

    from blender_viewsel.ui.series_panel import VIEWSEL_PT_series

    VIEWSEL_PT_series.draw(SimpleNamespace(layout=_Layout()), bpy.context)


def json_views(text: str) -> list:
    import json

    return [p["view"] for p in json.loads(text)["path"]]
