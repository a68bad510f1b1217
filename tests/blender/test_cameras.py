# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Cameras: count, aim, framing, replacement, active camera; the view-sphere map."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


def _cameras():
    from blender_viewsel.scene import cameras

    return cameras.viewpoint_cameras(bpy.context.scene)


def _check_aim_and_framing(obj, result):
    from mathutils import Vector

    from blender_viewsel.scene import cameras

    centre, radius = cameras.world_frame(obj, result)
    scene = bpy.context.scene
    for rank, (cam, index) in enumerate(zip(_cameras(), result.representatives, strict=True), 1):
        bpy.context.view_layer.update()
        forward = cam.matrix_world.to_3x3() @ Vector((0, 0, -1))
        to_centre = centre - cam.matrix_world.translation
        assert math.degrees(forward.angle(to_centre)) < 0.5
        # Placed along the view's direction (object space -> world).
        direction = cameras.world_direction(obj, result.views[index].direction)
        assert math.degrees((-to_centre).angle(direction)) < 0.5
        # The bounding sphere just fits the narrower field of view (with the margin).
        fov = cameras.field_of_view(cam.data, scene)
        half_angle = math.asin(radius / to_centre.length)
        assert half_angle < fov / 2 and half_angle > 0.85 * fov / 2
        assert cam.data.clip_end > to_centre.length + radius
        assert cam.name.startswith(f"View {rank:02d} H ")
        assert f"{result.views[index].entropy:.3f}" in cam.name


def test_cameras_count_aim_and_framing(scored):
    obj, result = scored
    assert "FINISHED" in bpy.ops.viewsel.create_cameras()
    assert len(_cameras()) == len(result.representatives) == 3
    assert set(bpy.data.collections["Viewpoints"].objects) == set(_cameras())
    _check_aim_and_framing(obj, result)
    assert bpy.context.scene.camera == _cameras()[0]


def test_cameras_follow_a_moved_rotated_scaled_volume(scored):
    obj, result = scored
    obj.location = (3.0, -2.0, 1.0)
    obj.rotation_euler = (0.3, -0.7, 1.1)
    obj.scale = (0.5, 0.5, 0.5)
    bpy.context.view_layer.update()
    bpy.ops.viewsel.create_cameras()
    _check_aim_and_framing(obj, result)


def test_rerun_replaces_cameras(scored):
    bpy.ops.viewsel.create_cameras()
    first = {c.name for c in _cameras()}
    user_cam = bpy.data.objects.new("Mine", bpy.data.cameras.new("Mine"))
    bpy.data.collections["Viewpoints"].objects.link(user_cam)
    bpy.ops.viewsel.create_cameras()
    assert {c.name for c in _cameras()} == first  # same names: the old ones are gone, not renamed .001
    assert len([o for o in bpy.data.objects if o.type == "CAMERA"]) == len(first) + 1  # the user's stays
    assert len(bpy.data.cameras) == len(first) + 1


def test_wide_render_frames_by_the_narrow_side(scored):
    obj, result = scored
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 400, 100
    bpy.ops.viewsel.create_cameras()
    _check_aim_and_framing(obj, result)


def test_set_active_camera(scored):
    bpy.ops.viewsel.create_cameras()
    second = _cameras()[1]
    assert "FINISHED" in bpy.ops.viewsel.set_active_camera(camera=second.name)
    assert bpy.context.scene.camera == second
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.viewsel.set_active_camera(camera="nothing")


def test_create_cameras_needs_a_result():
    with pytest.raises(RuntimeError, match="Evaluate Views first"):
        bpy.ops.viewsel.create_cameras()


def test_view_sphere_map(scored, tmp_path):
    from blender_viewsel.scene import sphere_map

    obj, result = scored
    assert "FINISHED" in bpy.ops.viewsel.view_sphere_map(colour_by="entropy")
    sphere = next(o for o in bpy.data.objects if o.get(sphere_map.PROP_MAP) == "entropy")
    assert len(sphere.data.polygons) == len(result.views)
    assert sphere.hide_render
    colours = np.empty(len(result.views) * 4, dtype=np.float32)
    sphere.data.attributes[sphere_map.COLOUR_ATTRIBUTE].data.foreach_get("color", colours)
    assert len(np.unique(colours.reshape(-1, 4).round(4), axis=0)) > 3  # coloured by entropy, not flat
    markers = [o for o in bpy.data.objects if o.get(sphere_map.PROP_MAP) == "marker"]
    assert len(markers) == len(result.representatives)
    bpy.ops.viewsel.view_sphere_map(colour_by="region")  # replaces
    assert len([o for o in bpy.data.objects if sphere_map.PROP_MAP in o.keys()]) == 1 + len(markers)
    png = tmp_path / "map.png"
    assert "FINISHED" in bpy.ops.viewsel.save_view_sphere_png(filepath=str(png))
    image = bpy.data.images.load(str(png))
    assert image.size[0] == 2 * image.size[1] > 0
