# SPDX-License-Identifier: GPL-3.0-or-later
"""Cameras at the representative views, in a "Viewpoints" collection of their scene's own."""

from __future__ import annotations

import bpy
import numpy as np

from ..core import framing

COLLECTION = "Viewpoints"
PROP_RANK = "viewsel_rank"
PROP_VIEW = "viewsel_view"
PROP_ENTROPY = "viewsel_entropy"
PROP_SCENE = "viewsel_scene"  # on a "Viewpoints" collection: the scene it belongs to
PROP_VIEW_RANK = "viewsel_view_rank"  # on a camera of --render-views: its view's entropy rank among all views
RANKED = "Ranked Views"
PROP_RANKED = "viewsel_ranked_of"  # on a "Ranked Views" collection: the scene it belongs to
_LENS = ("lens", "sensor_width", "sensor_height", "sensor_fit")


def placed_volume(obj, result) -> framing.PlacedVolume:
    """The scored volume's box as ``obj`` places it in the world; None puts its object space at the origin.

    A result is in the frame it was scored in (``volume.in_scoring_frame``): placed by that frame."""
    from .volume import scoring_matrix

    matrix = None if obj is None else scoring_matrix(obj, result)
    return framing.PlacedVolume.of(result.center, result.extent, matrix)


def render_aspect(scene) -> float:
    """Width over height of the scene's rendered picture, pixel aspect included."""
    render = scene.render
    return (render.resolution_x * render.pixel_aspect_x) / (render.resolution_y * render.pixel_aspect_y)


def field_of_view(camera_data, scene) -> float:
    """The narrower field of view (radians) of ``camera_data`` (None: a new camera's) at the scene's render size."""
    lens = (
        framing.DEFAULT_LENS
        if camera_data is None
        else {name: getattr(camera_data, name) for name in framing.DEFAULT_LENS}
    )
    return framing.field_of_view(aspect=render_aspect(scene), **lens)


def place_camera(cam_obj, shot: framing.Shot) -> None:
    """Stand the camera where ``shot`` says, in the world, whatever it is parented to."""
    from mathutils import Matrix, Quaternion, Vector

    cam_obj.rotation_mode = "QUATERNION"
    cam_obj.matrix_world = Matrix.LocRotScale(Vector(shot.location), Quaternion(shot.rotation), None)
    cam_obj.data.shift_x, cam_obj.data.shift_y = shot.shift
    cam_obj.data.clip_start, cam_obj.data.clip_end = shot.clip_start, shot.clip_end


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
    remove_camera_objects(_scene_cameras(scene))


def remove_camera_objects(objects) -> None:
    """Remove these camera objects, and their camera data where nothing else uses it."""
    for obj in objects:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data.users == 0:
            bpy.data.cameras.remove(data)


def camera_name(rank: int, entropy: float) -> str:
    return f"View {rank:02d} H {entropy:.3f}"


def follow_volume(cam, obj) -> None:
    """Parent the camera to the volume object (as it stands now), so that moving, turning or scaling the volume
    takes its cameras along and each keeps its view of it."""
    if obj is not None:
        cam.parent = obj
        cam.matrix_parent_inverse = obj.matrix_world.inverted()


def create_cameras(scene, obj, result) -> list[bpy.types.Object]:
    """One camera per representative, best first; replaces the cameras of an earlier run."""
    remove_cameras(scene)
    collection = _collection(scene)
    cameras = []
    for rank, index in enumerate(result.representatives, 1):
        cam = view_camera(scene, obj, result, index, camera_name(rank, result.views[index].entropy))
        collection.objects.link(cam)
        cam[PROP_RANK] = rank
        cameras.append(cam)
    if cameras and (scene.camera is None or PROP_RANK in scene.camera.keys() or scene.camera.name not in scene.objects):
        scene.camera = cameras[0]
    return cameras


def view_camera(scene, obj, result, index: int, name: str) -> bpy.types.Object:
    """A camera (not linked yet) at view ``index`` of ``result``, framing what it kept, riding with ``obj``."""
    view = result.views[index]
    fit = framing.Fit(None if result.outline is None else np.asarray(result.outline), render_aspect(scene))
    data = bpy.data.cameras.new(name)
    cam = bpy.data.objects.new(name, data)
    follow_volume(cam, obj)
    place_camera(cam, framing.camera_shot(placed_volume(obj, result), view.direction, field_of_view(data, scene), fit))
    cam[PROP_VIEW] = index
    cam[PROP_ENTROPY] = view.entropy
    return cam


def create_ranked_cameras(scene, obj, result, spec: str) -> list[bpy.types.Object]:
    """A camera at each view of entropy rank ``spec`` ("1,64,128", ``core.ranks``) in this scene's "Ranked Views"
    collection, replacing those it held; in the order given."""
    from ..core.ranks import views_at_ranks

    picked = views_at_ranks(result, spec)
    collection = next((c for c in scene.collection.children_recursive if c.get(PROP_RANKED) == scene.name), None)
    if collection is None:
        collection = bpy.data.collections.new(RANKED)
        collection[PROP_RANKED] = scene.name
        scene.collection.children.link(collection)
    remove_camera_objects([o for o in collection.objects if PROP_VIEW_RANK in o.keys()])
    made = []
    for rank, index in picked:
        cam = view_camera(scene, obj, result, index, f"Rank {rank:03d} of {len(result.views)}")
        collection.objects.link(cam)
        cam[PROP_VIEW_RANK] = rank
        made.append(cam)
    return made


def viewpoint_cameras(scene) -> list[bpy.types.Object]:
    """This scene's cameras made by the add-on, in rank order."""
    return sorted(_scene_cameras(scene), key=lambda o: o[PROP_RANK])
