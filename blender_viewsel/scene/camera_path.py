# SPDX-License-Identifier: GPL-3.0-or-later
"""Key a series Result's camera path in Blender: a rig that can only move the camera around the view sphere.

The rig (``make_rig``) is shared with the tour of the representative views (``scene/tour.py``).

The rig is an Empty at the volume's centre whose quaternion rotation is keyed
once per step, and a camera parented to it at the framing distance on the
Empty's +Z axis, looking down its own -Z at the centre. Whatever the
interpolation does between keys, the camera stays on the sphere and faces the
centre: it cannot pass through the volume. Each key is the smallest turn from
the previous one (no roll flips) and takes the sign that makes consecutive
quaternions agree (dot >= 0), so interpolation goes the short way.

Steps map to frames: for a volume sequence object, the frame that shows the
step's file (from the sequence's frame start and offset); otherwise
``scene.frame_start + step * frames_per_step``.
"""

from __future__ import annotations

import bpy
from mathutils import Matrix

from ..core import framing
from ..core.errors import ViewselError
from . import cameras
from .volume import sequence_numbers

RIG_TAG = "viewsel_path_of"  # custom property naming the volume (or "") a rig object belongs to


def step_frames(steps: list[dict], volume_object=None, scene=None, frames_per_step: int = 1) -> list[int]:
    """The scene frame of each step (see the module docstring)."""
    scene = scene or bpy.context.scene
    volume = getattr(volume_object, "data", None)
    if isinstance(volume, bpy.types.Volume) and volume.is_sequence:
        # The steps' files, numbered as scene.volume.import_series numbers them (0..n-1 stays 0..n-1).
        numbers = sequence_numbers([s.get("frame") for s in steps])
        # Blender shows file number n at scene frame n - 1 - frame_offset + frame_start.
        frames = [n - 1 - volume.frame_offset + volume.frame_start for n in numbers]
        shown = range(volume.frame_start, volume.frame_start + volume.frame_duration)
        if not (frames[0] in shown and frames[-1] in shown):
            showing = f"frames {shown.start}..{shown.stop - 1}" if shown else "no frame"
            raise ViewselError(
                f"the path's {len(steps)} steps fall on frames {frames[0]}..{frames[-1]}, but the volume sequence "
                f"{volume_object.name!r} shows {showing}: evaluate this sequence's files"
            )
        return frames
    if frames_per_step < 1:
        raise ViewselError(f"frames per step must be at least 1, got {frames_per_step}")
    return [scene.frame_start + int(s["step"]) * frames_per_step for s in steps]


def remove_rig(tag: str, volume_object=None) -> None:
    """Delete the rig (Empty, camera and its data) tagged ``tag`` for this volume (None: for no volume)."""
    owner = volume_object.name if volume_object is not None else ""
    for obj in [o for o in bpy.data.objects if o.get(tag) == owner]:
        data = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        if isinstance(data, bpy.types.Camera) and data.users == 0:
            bpy.data.cameras.remove(data)


def remove_camera_path(volume_object=None) -> None:
    """Delete the path rig made earlier for this volume."""
    remove_rig(RIG_TAG, volume_object)


def make_rig(name: str, volume: framing.PlacedVolume, scene, tag: str, volume_object=None):
    """(Empty, camera): the orbit rig of the module docstring, replacing the one tagged ``tag`` for this volume.

    The Empty stands at the volume's centre; its camera at the framing distance on the Empty's +Z,
    looking down its -Z at the centre (``framing.camera_shot``'s distance and clips). Both are linked to
    the volume's collection (the scene's for no volume) and tagged with the volume's name.
    """
    remove_rig(tag, volume_object)
    camera_data = bpy.data.cameras.new(f"{name} Camera")
    distance = framing.fit_distance(volume.radius, cameras.field_of_view(camera_data, scene))
    camera_data.clip_start, camera_data.clip_end = framing.clip_planes(distance, volume.radius)
    empty = bpy.data.objects.new(name, None)
    empty.empty_display_type = "SPHERE"
    empty.empty_display_size = volume.radius
    empty.location = volume.world_centre
    empty.rotation_mode = "QUATERNION"
    camera = bpy.data.objects.new(f"{name} Camera", camera_data)
    camera.parent = empty
    camera.matrix_parent_inverse = Matrix.Identity(4)
    camera.location = (0.0, 0.0, distance)  # looking down its -Z at the centre
    camera.rotation_euler = (0.0, 0.0, 0.0)
    collection = volume_object.users_collection[0] if volume_object is not None else scene.collection
    for obj in (empty, camera):
        collection.objects.link(obj)
        obj[tag] = volume_object.name if volume_object is not None else ""
    return empty, camera


def key_rotations(empty, frames, rotations) -> list:
    """Key the Empty's quaternion at each frame; returns its W, X, Y, Z F-curves."""
    for frame, quaternion in zip(frames, rotations, strict=True):
        empty.rotation_quaternion = quaternion
        empty.keyframe_insert("rotation_quaternion", frame=frame)
    return rotation_fcurves(empty)


def create_camera_path(
    result,
    volume_object=None,
    scene=None,
    frames_per_step: int = 1,
    name: str = "Viewsel Path",
    make_active: bool = True,
):
    """Make (or remake) the path rig for a series ``result``; return (empty, camera).

    ``volume_object`` is the object showing the scored volume (its transform places the path; a volume
    sequence gives the frames); None places the volume's object space at the world origin. The scene's
    frame range is set to the path's frames.
    """
    scene = scene or bpy.context.scene
    if result.series is None:
        raise ViewselError("not a time-series result: it has no camera path")
    path = result.series.path
    if not path:
        raise ViewselError("the result's camera path is empty")
    frame_of = {s.step: s.frame for s in result.series.steps}
    steps = [{"step": p.step, "frame": frame_of.get(p.step)} for p in path]
    frames = step_frames(steps, volume_object, scene, frames_per_step)
    volume = cameras.placed_volume(volume_object, result)

    empty, camera = make_rig(name, volume, scene, RIG_TAG, volume_object)
    empty["viewsel_frames"] = frames
    empty["viewsel_views"] = [p.view for p in path]
    rotations = framing.orbit_rotations(volume.direction([p.direction for p in path]))
    for curve in key_rotations(empty, frames, rotations):
        for key in curve.keyframe_points:
            # Auto-clamped Bezier: smooth through the keys, no overshoot past a held view.
            key.interpolation = "BEZIER"
            key.handle_left_type = key.handle_right_type = "AUTO_CLAMPED"
        curve.update()
    scene.frame_start, scene.frame_end = frames[0], max(frames[-1], frames[0] + 1)
    if make_active:
        scene.camera = camera
    return empty, camera


def rotation_fcurves(obj) -> list:
    """The W, X, Y, Z F-curves of an object's keyed rotation_quaternion."""
    return fcurves(obj, "rotation_quaternion")


def fcurves(obj, data_path: str) -> list:
    """An object's F-curves of ``data_path``, by array index (Blender 4.5 to 5.x slotted actions)."""
    from bpy_extras import anim_utils

    animation = obj.animation_data
    if animation is None or animation.action is None:
        return []
    channelbag = anim_utils.action_get_channelbag_for_slot(animation.action, animation.action_slot)
    if channelbag is None:
        return []
    curves = [c for c in channelbag.fcurves if c.data_path == data_path]
    return sorted(curves, key=lambda c: c.array_index)
