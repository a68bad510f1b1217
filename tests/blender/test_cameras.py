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


def _box_corners(obj, result):
    from mathutils import Vector

    signs = np.array(np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], indexing="ij")).reshape(3, -1).T
    local = np.asarray(result.center) + signs * np.asarray(result.extent)
    return [obj.matrix_world @ Vector(corner) for corner in local]


def _check_aim_and_framing(obj, result):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from blender_viewsel.core import framing
    from blender_viewsel.scene import cameras

    volume = cameras.placed_volume(obj, result)
    centre = Vector(volume.world_centre)
    scene = bpy.context.scene
    bpy.context.view_layer.update()
    outline = [obj.matrix_world @ Vector(p) for p in result.outline]
    for rank, (cam, index) in enumerate(zip(_cameras(), result.representatives, strict=True), 1):
        # Looking along the view's line of sight (object space -> world), from the view's side.
        forward = cam.matrix_world.to_3x3() @ Vector((0, 0, -1))
        direction = Vector(volume.direction(result.views[index].direction))
        assert math.degrees(forward.angle(-direction)) < 0.5
        assert (cam.matrix_world.translation - centre).dot(direction) > 0
        fov = cameras.field_of_view(cam.data, scene)
        # Blender's own projection puts all the kept voxels' outline inside the picture, filling it on one side
        # but for the margin, in front of the camera.
        seen = np.array([tuple(world_to_camera_view(scene, cam, p)) for p in outline])
        assert np.all((seen[:, :2] > 0) & (seen[:, :2] < 1))
        assert np.all((cam.data.clip_start < seen[:, 2]) & (seen[:, 2] < cam.data.clip_end))
        assert np.max(seen[:, :2].max(axis=0) - seen[:, :2].min(axis=0)) > 0.85
        # Read back from the camera object, it is the view it was made for.
        seen = framing.seen_view(volume, np.array(cam.matrix_world), fov)
        assert seen.direction == pytest.approx(result.views[index].direction, abs=1e-4)
        assert seen.framing > 1.0 and not seen.inside  # nearer than the bounding sphere's framing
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


def test_cameras_frame_a_sheared_volume(scored):
    # A rotated volume under a parent's uneven scale: its box is slanted, and still fits every picture.
    obj, result = scored
    parent = bpy.data.objects.new("Stretch", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.scale = (3.0, 0.5, 1.0)
    obj.parent = parent
    obj.rotation_euler = (0.4, -0.9, 0.7)
    bpy.context.view_layer.update()
    bpy.ops.viewsel.create_cameras()
    _check_aim_and_framing(obj, result)


@pytest.mark.parametrize("fit", ["AUTO", "HORIZONTAL", "VERTICAL"])
@pytest.mark.parametrize("size,pixel_x", [((400, 100), 1.0), ((100, 300), 1.0), ((256, 256), 1.0), ((200, 200), 2.0)])
def test_field_of_view_is_blenders_camera_frame(fit, size, pixel_x):
    from blender_viewsel.scene import cameras

    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.pixel_aspect_x = pixel_x
    data = bpy.data.cameras.new("Probe")
    data.sensor_fit, data.sensor_width, data.sensor_height, data.lens = fit, 36.0, 30.0, 42.0
    frame = data.view_frame(scene=scene)
    narrower = min(max(abs(v.x / v.z) for v in frame), max(abs(v.y / v.z) for v in frame))
    assert cameras.field_of_view(data, scene) == pytest.approx(2 * math.atan(narrower), rel=1e-6)
    if fit == "AUTO":  # None reads what a new camera gets
        fresh = bpy.data.cameras.new("Fresh")
        assert cameras.field_of_view(None, scene) == pytest.approx(cameras.field_of_view(fresh, scene))


def test_look_at_is_mathutils_track_quat():
    from mathutils import Quaternion, Vector

    from blender_viewsel.core import framing
    from blender_viewsel.core.view_sphere import parse_sphere

    random = np.random.default_rng(0).normal(size=(300, 3))
    axes = np.vstack([np.eye(3), -np.eye(3), 2 * np.eye(3)])
    for direction in np.vstack([random, axes, parse_sphere("octahedron:2").directions]):
        expected = (-Vector(direction)).to_track_quat("-Z", "Y")
        got = Quaternion(framing.look_at(direction / np.linalg.norm(direction)))
        assert np.abs(np.array(got.to_matrix()) - np.array(expected.to_matrix())).max() < 1e-5, direction


def test_look_through_frames_each_viewport_with_its_lens(scored):
    from mathutils import Quaternion, Vector

    from blender_viewsel.core import framing
    from blender_viewsel.scene import cameras, viewport

    obj, result = scored
    spaces = [a.spaces.active for a in bpy.context.screen.areas if a.type == "VIEW_3D"]
    assert spaces
    spaces[0].lens = 24.0
    assert viewport.look_through(bpy.context, 2)
    volume = cameras.placed_volume(obj, result)
    for area in [a for a in bpy.context.screen.areas if a.type == "VIEW_3D"]:
        space, window = area.spaces.active, next(r for r in area.regions if r.type == "WINDOW")
        region = space.region_3d
        eye = Vector(region.view_location) + Quaternion(region.view_rotation) @ Vector((0, 0, region.view_distance))
        to_eye = eye - Vector(volume.world_centre)
        assert math.degrees(to_eye.angle(Vector(volume.direction(result.views[2].direction)))) < 0.01
        fov = framing.viewport_field_of_view(space.lens, window.width / window.height)
        assert to_eye.length * math.sin(fov / 2) == pytest.approx(framing.MARGIN * volume.radius, rel=1e-5)
    assert not viewport.look_through(bpy.context, len(result.views))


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
    # The map sits between the volume and the cameras.
    from mathutils import Vector

    from blender_viewsel.scene import cameras

    bpy.ops.viewsel.create_cameras()
    sphere = next(o for o in bpy.data.objects if o.get(sphere_map.PROP_MAP) == "region")
    volume = cameras.placed_volume(obj, result)
    reach = {round((v.co - Vector(volume.world_centre)).length, 4) for v in sphere.data.vertices}
    nearest_camera = min((c.location - Vector(volume.world_centre)).length for c in _cameras())
    assert len(reach) == 1 and volume.radius < reach.pop() < nearest_camera
    png = tmp_path / "map.png"
    assert "FINISHED" in bpy.ops.viewsel.save_view_sphere_png(filepath=str(png))
    image = bpy.data.images.load(str(png))
    assert image.size[0] > image.size[1] > image.size[0] // 2  # the 2:1 map, and its colour bar below
