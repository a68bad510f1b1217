# SPDX-License-Identifier: GPL-3.0-or-later
"""The public API's scene half, step by step as a script calls it, and the operators going through it."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import sphere_volume

STILLS = dict(resolution=32, samples=1, aspect="1:1", denoise="off")


def test_a_script_scores_a_volume_object_and_makes_everything_of_it(tmp_path, ball_npy, fast_settings):
    from blender_viewsel import api
    from blender_viewsel.scene import stored

    obj = api.import_volume(ball_npy)
    assert obj.type == "VOLUME" and bpy.context.active_object == obj
    told = []
    result = api.evaluate_object(obj, progress=lambda fraction, message: told.append(fraction))
    assert told and len(result.views) == 32 and len(result.representatives) == 3
    assert stored.stored_result(bpy.context.scene).representatives == result.representatives
    cameras = api.make_cameras()
    assert [c["viewsel_rank"] for c in cameras] == [1, 2, 3]
    sphere = api.make_map(png=tmp_path / "map.png")
    assert sphere.type == "MESH" and (tmp_path / "map.png").stat().st_size > 0
    stills = api.render_stills(tmp_path / "stills", stills=api.StillsOptions(**STILLS))
    assert [p.name for p in stills] == ["view_01.png", "view_02.png", "view_03.png"]
    assert (tmp_path / "stills" / "contact_sheet.png").is_file()
    tour = api.make_tour(options=api.TourOptions(tour_hold=2, tour_quarter_turn=4))
    assert bpy.context.scene.camera == tour
    frames = api.render_animation(tour, f"{tmp_path / 'tour'}/", stills=api.StillsOptions(**STILLS))
    first, last = bpy.context.scene.frame_start, bpy.context.scene.frame_end
    assert sorted(p.name for p in frames.iterdir()) == [f"frame_{f:04d}.png" for f in range(first, last + 1)]


def test_a_script_scores_the_camera_it_placed(scored):
    from blender_viewsel import api

    obj, result = scored
    best = api.make_cameras()[0]
    scored_camera = api.score_camera(best)
    assert scored_camera.comparison.rank == 1 and scored_camera.comparison.nearest == result.best
    assert not scored_camera.stale and scored_camera.text.startswith(f"{scored_camera.score.entropy:.2f} bits")
    with pytest.raises(api.ViewselError, match="not a camera"):
        api.score_camera(obj)


def test_a_script_keys_a_series_path(tmp_path):
    from blender_viewsel import api
    from blender_viewsel.scene import camera_path

    steps = []
    for step in range(3):
        steps.append(tmp_path / f"blob_{step + 1:04d}.npy")
        np.save(steps[-1], sphere_volume(14, offset=(2.0 * step - 2.0, 0.0, 0.0)))
    result = api.evaluate_series(steps, views=8, backend="numpy")
    obj = api.import_series(steps)
    assert obj.data.is_sequence and obj.data.frame_duration == 3
    camera = api.key_path(result, obj)
    keys = [len(curve.keyframe_points) for curve in camera_path.rotation_fcurves(camera.parent)]
    assert keys == [3, 3, 3, 3] and bpy.context.scene.camera == camera
    frames = api.render_animation(camera, f"{tmp_path / 'frames'}/", stills=api.StillsOptions(**STILLS))
    assert len(list(frames.glob("frame_*.png"))) == 3


def test_a_failed_scene_call_leaves_the_file_as_it_was(scored, monkeypatch):
    from blender_viewsel import api
    from blender_viewsel.scene import cameras

    def half_way(scene, obj, result):  # makes a camera, then fails as a full disk or a bug would
        bpy.data.objects.new("Half", bpy.data.cameras.new("Half"))
        raise api.ViewselError("cannot make the cameras")

    monkeypatch.setattr(cameras, "create_cameras", half_way)
    names = sorted(o.name for o in bpy.data.objects)
    with pytest.raises(api.ViewselError, match="cannot make the cameras"):
        api.make_cameras()
    assert sorted(o.name for o in bpy.data.objects) == names and "Half" not in bpy.data.cameras


def test_scene_calls_without_a_result_say_so_and_change_nothing():
    from blender_viewsel import api

    before = {kind: len(getattr(bpy.data, kind)) for kind in ("objects", "cameras", "meshes", "collections")}
    for call in (api.make_cameras, api.make_map, api.make_tour):
        with pytest.raises(api.ViewselError, match="no views scored yet"):
            call()
    assert {kind: len(getattr(bpy.data, kind)) for kind in before} == before
    plain = bpy.data.objects.new("Plain", bpy.data.cameras.new("Plain"))
    with pytest.raises(api.ViewselError, match="not the camera of a tour or of a camera path"):
        api.render_animation(plain, "frames/")


@pytest.mark.parametrize(
    ("operator", "function"),
    [
        ("create_cameras", "make_cameras"),
        ("view_sphere_map", "make_map"),
        ("create_tour", "make_tour"),
    ],
)
def test_the_operators_go_through_the_api(scored, monkeypatch, operator, function):
    """One path per job: the panel's buttons call the same functions a script does."""
    from blender_viewsel import api

    calls = []
    real = getattr(api, function)
    monkeypatch.setattr(api, function, lambda *a, **k: calls.append(function) or real(*a, **k))
    assert getattr(bpy.ops.viewsel, operator)() == {"FINISHED"}
    assert calls == [function]


def test_the_built_scene_is_the_one_the_stills_render_at_real_size(tmp_path, ball_npy):
    """The result's own transfer function, the stills' engine and samples kept in the .blend, the volume in metres
    (millimetres assumed for a .npy), the map hidden in the viewport, cameras riding with the volume and framing
    what the transfer function keeps."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from blender_viewsel import api
    from blender_viewsel.scene import material

    tf = "0.3:0,0.5:0.4,1:0.9"
    result = api.evaluate(ball_npy, tf, views="octahedron:1", settings=api.Settings(partitions=3), backend="numpy")
    stills = api.StillsOptions(resolution=48, samples=3, aspect="4:3", denoise="off")
    told = []
    built = api.build_scene(
        result, ball_npy, blend=tmp_path / "ball.blend", stills=stills, interpolation="cubic", log=told.append
    )
    obj, scene = built.volume, bpy.context.scene
    assert obj.active_material.cycles.volume_interpolation == "CUBIC"
    ramp = np.array(material.ramp_points(material.find_nodes(obj)[0]))
    assert np.allclose(ramp, [(0.3, 0.0), (0.5, 0.4), (1.0, 0.9)], atol=1e-6)
    assert tuple(obj.scale) == pytest.approx((1e-3,) * 3) and any("taken as mm" in line for line in told)
    assert max(obj.dimensions) < 0.03  # a 24-voxel ball of 1 mm voxels (Blender's box pads a voxel)
    sphere = next(o for o in scene.objects if o.name.startswith("ViewSel View Sphere"))
    assert sphere.hide_get() and sphere.hide_render and all(m.hide_get() for m in sphere.children)
    outline = [obj.matrix_world @ Vector(p) for p in result.outline]
    for camera in built.cameras:
        seen = np.array([tuple(world_to_camera_view(scene, camera, p)) for p in outline])
        assert np.all((seen[:, :2] > 0) & (seen[:, :2] < 1)) and np.all(seen[:, 2] > camera.data.clip_start)
        assert np.max(seen[:, :2].max(axis=0) - seen[:, :2].min(axis=0)) > 0.85  # tight: the sphere gave ~0.6
        assert camera.parent == obj
    before = [c.matrix_world.translation.copy() for c in built.cameras]
    obj.location.x += 0.5
    bpy.context.view_layer.update()
    assert all((c.matrix_world.translation - b - Vector((0.5, 0, 0))).length < 1e-6
               for c, b in zip(built.cameras, before, strict=True))  # fmt: skip
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "ball.blend"))
    render = bpy.context.scene.render
    assert (render.engine, bpy.context.scene.cycles.samples) == ("CYCLES", 3)
    assert (render.resolution_x, render.resolution_y, bpy.context.scene.cycles.use_denoising) == (48, 36, False)


def test_a_crop_box_limits_what_renders_as_what_was_scored(tmp_path, ball_npy):
    from mathutils import Vector

    from blender_viewsel import api
    from blender_viewsel.scene import volume

    reading = api.ReadingOptions(crop="12,24,0,24,0,24")  # the ball's +x half
    result = api.evaluate(ball_npy, views="octahedron:0", settings=api.Settings(partitions=2), reading=reading,
                          backend="numpy")  # fmt: skip
    assert result.shape == [12, 24, 24]
    built = api.build_scene(result, ball_npy, reading=reading)
    shown, _ = volume.object_space_volume(built.volume)  # the .vdb the volume object renders
    assert shown.shape == (12, 24, 24) and shown.origin == pytest.approx((12.0, 0.0, 0.0))  # voxels 12..23 of x
    assert min(Vector(c).x for c in built.volume.bound_box) >= 11.0
