# SPDX-License-Identifier: GPL-3.0-or-later
"""Cameras at the representative views, in a "Viewpoints" collection of their scene's own."""

from __future__ import annotations

import math

import bpy
from mathutils import Matrix, Vector

COLLECTION = "Viewpoints"
PROP_RANK = "viewsel_rank"
PROP_VIEW = "viewsel_view"
PROP_ENTROPY = "viewsel_entropy"
PROP_SCENE = "viewsel_scene"  # on a "Viewpoints" collection: the scene it belongs to
MARGIN = 1.05  # a little room around the bounding sphere


def world_frame(obj, result):
    """(centre, radius) of the volume's bounding sphere in world space."""
    matrix = obj.matrix_world
    centre = matrix @ Vector(result.center)
    radius = 0.5 * Vector(result.extent).length * max(matrix.to_scale())
    return centre, radius


def world_direction(obj, direction) -> Vector:
    """An object-space view direction in world space (rotation and scale of the object applied)."""
    return (obj.matrix_world.to_3x3() @ Vector(direction)).normalized()


def field_of_view(camera_data, scene) -> float:
    """The narrower of the camera's two fields of view at the scene's render size (radians)."""
    width = scene.render.resolution_x * scene.render.pixel_aspect_x
    height = scene.render.resolution_y * scene.render.pixel_aspect_y
    fit = camera_data.sensor_fit
    if fit == "AUTO":  # the sensor width spans the longer side
        fit, sensor = ("HORIZONTAL" if width >= height else "VERTICAL"), camera_data.sensor_width
    else:
        sensor = camera_data.sensor_width if fit == "HORIZONTAL" else camera_data.sensor_height
    fitted, other = (width, height) if fit == "HORIZONTAL" else (height, width)
    half = math.atan(sensor / (2.0 * camera_data.lens))
    half_other = math.atan(math.tan(half) * other / fitted)
    return 2.0 * min(half, half_other)


def frame_distance(radius: float, fov: float) -> float:
    """Distance at which a sphere of ``radius`` just fits a field of view ``fov``, with a margin."""
    return MARGIN * radius / math.sin(0.5 * fov)


def place_camera(cam_obj, centre: Vector, direction: Vector, distance: float, radius: float) -> None:
    cam_obj.location = centre + direction * distance
    # Look back along the direction; Y up keeps the horizon level where it can.
    rotation = (-direction).to_track_quat("-Z", "Y")
    cam_obj.rotation_mode = "QUATERNION"
    cam_obj.rotation_quaternion = rotation
    cam_obj.data.clip_start = max(1e-3, 0.01 * (distance - radius))
    cam_obj.data.clip_end = distance + 2.0 * radius


def _is_viewpoints_name(name: str) -> bool:
    return name == COLLECTION or (name.startswith(COLLECTION + ".") and name[len(COLLECTION) + 1 :].isdigit())


def scenes_showing(collection) -> list:
    """The scenes whose collection tree holds ``collection``."""
    return [s for s in bpy.data.scenes if collection in s.collection.children_recursive]


def _only_in(collection, scene) -> bool:
    """Whether ``scene`` is the only scene that shows ``collection``."""
    return [s.name for s in scenes_showing(collection)] == [scene.name]


def find_collection(scene):
    """This scene's own "Viewpoints" collection (tagged with the scene's name), or None. Reads only.

    Each scene has its own, so cameras made in one scene never replace another's. A collection
    tagged for another scene (renamed or copied since) or an untagged one from an older file counts
    when no other scene shows it.
    """
    children = scene.collection.children_recursive
    for collection in children:
        if collection.get(PROP_SCENE) == scene.name:
            return collection
    for collection in children:
        if _is_viewpoints_name(collection.name) and _only_in(collection, scene):
            return collection
    return None


def _collection(scene) -> bpy.types.Collection:
    """This scene's "Viewpoints" collection, made and linked to the scene when it has none."""
    collection = find_collection(scene)
    if collection is None:
        collection = bpy.data.collections.new(COLLECTION)
        scene.collection.children.link(collection)
    if collection.get(PROP_SCENE) != scene.name:
        collection[PROP_SCENE] = scene.name
    return collection


def _scene_cameras(scene) -> list[bpy.types.Object]:
    collection = find_collection(scene)
    if collection is None:
        return []
    in_scene = scene.objects
    return [
        o
        for o in collection.objects
        if o.type == "CAMERA" and PROP_RANK in o.keys() and in_scene.get(o.name) is not None
    ]


def remove_cameras(scene) -> None:
    """Remove the cameras an earlier run made in this scene (only those: the user's own objects stay)."""
    for obj in _scene_cameras(scene):
        data = obj.data
        bpy.data.objects.remove(obj)
        if data.users == 0:
            bpy.data.cameras.remove(data)


def camera_name(rank: int, entropy: float) -> str:
    return f"View {rank:02d} H {entropy:.3f}"


def create_cameras(scene, obj, result) -> list[bpy.types.Object]:
    """One camera per representative, best first; replaces the cameras of an earlier run."""
    remove_cameras(scene)
    collection = _collection(scene)
    centre, radius = world_frame(obj, result)
    cameras = []
    for rank, index in enumerate(result.representatives, 1):
        view = result.views[index]
        name = camera_name(rank, view.entropy)
        data = bpy.data.cameras.new(name)
        cam = bpy.data.objects.new(name, data)
        collection.objects.link(cam)
        distance = frame_distance(radius, field_of_view(data, scene))
        place_camera(cam, centre, world_direction(obj, view.direction), distance, radius)
        cam[PROP_RANK] = rank
        cam[PROP_VIEW] = index
        cam[PROP_ENTROPY] = view.entropy
        cameras.append(cam)
    if cameras and (scene.camera is None or PROP_RANK in scene.camera.keys() or scene.camera.name not in scene.objects):
        scene.camera = cameras[0]
    return cameras


def viewpoint_cameras(scene) -> list[bpy.types.Object]:
    """This scene's cameras made by the add-on, in rank order."""
    return sorted(_scene_cameras(scene), key=lambda o: o[PROP_RANK])


def view_matrix(obj, result, index: int, scene) -> tuple[Vector, Matrix, float]:
    """(centre, rotation, distance) of view ``index``, for the viewport."""
    centre, radius = world_frame(obj, result)
    direction = world_direction(obj, result.views[index].direction)
    fov = 2.0 * math.atan(36.0 / (2.0 * 50.0))
    return centre, (-direction).to_track_quat("-Z", "Y"), frame_distance(radius, fov)
