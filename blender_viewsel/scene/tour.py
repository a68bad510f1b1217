# SPDX-License-Identifier: GPL-3.0-or-later
"""The tour of the representative views keyed in Blender (``core.tour``), and rendered to a video or frames.

The rig is the camera path's (``camera_path.make_rig``): an Empty at the volume's centre whose keyed
quaternion carries the camera around the view sphere at ``framing.camera_shot``'s distance. The camera
itself keys only its roll about its line of sight (``rotation_euler`` Z), so that it stands upright
at each view, as that view's camera does. Every key has flat Bezier handles a third of the way to
its neighbours: the camera holds still at a view and eases along the great circle between two,
exactly as ``core.tour.TourPlan.pose_at`` computes it.
"""

from __future__ import annotations

import math
from pathlib import Path

import bpy

from ..core import tour
from ..core.errors import ViewselError
from ..core.settings import StillsOptions, TourOptions
from . import animation, camera_path, cameras, looks

RIG_TAG = "viewsel_tour_of"  # custom property naming the volume (or "") a tour rig object belongs to
NAME = "ViewSel Tour"


def create_tour(result, volume_object=None, scene=None, options: TourOptions | None = None, make_active=True):
    """Make (or remake) the tour rig for ``result``'s representatives; return (empty, camera, plan).

    ``volume_object`` places the volume (None: its object space at the world origin). The tour starts at
    the scene's first frame, and the scene's frame range becomes the tour's.
    """
    scene = scene or bpy.context.scene
    options = options or TourOptions()
    options.check_values()
    if not result.representatives:
        raise ViewselError("the result has no representative views to tour")
    volume = cameras.placed_volume(volume_object, result)
    directions = volume.direction([result.views[i].direction for i in result.representatives])
    plan = tour.plan_tour(directions, options.tour_hold, options.tour_quarter_turn, options.tour_loop,
                          start=scene.frame_start)  # fmt: skip
    empty, camera = camera_path.make_rig(NAME, volume, scene, RIG_TAG, volume_object)
    keys = plan.keys()
    frames = [frame for frame, _, _ in keys]
    ease(camera_path.key_rotations(empty, frames, [rotation for _, rotation, _ in keys]))
    camera.rotation_mode = "XYZ"
    for frame, _, roll in keys:
        camera.rotation_euler = (0.0, 0.0, roll)
        camera.keyframe_insert("rotation_euler", index=2, frame=frame)
    ease(camera_path.fcurves(camera, "rotation_euler"))
    empty["viewsel_views"] = [result.representatives[i] for i in plan.views]
    empty["viewsel_arrive"], empty["viewsel_leave"] = list(plan.arrive), list(plan.leave)
    empty["viewsel_turned"] = math.degrees(tour.path_length(range(len(plan.views)), tour.turn_angles(plan.directions)))
    scene.frame_start, scene.frame_end = plan.frame_range[0], max(plan.frame_range[1], plan.frame_range[0] + 1)
    if make_active:
        scene.camera = camera
        looks.follow(scene, camera)
    return empty, camera, plan


def ease(curves) -> None:
    """Flat Bezier handles a third of the way to each neighbouring key: holds stay still, moves ease in and out."""
    for curve in curves:
        points = curve.keyframe_points
        xs = [p.co.x for p in points]
        for i, point in enumerate(points):
            before = (xs[i] - xs[i - 1]) / 3.0 if i > 0 else 1.0
            after = (xs[i + 1] - xs[i]) / 3.0 if i + 1 < len(xs) else 1.0
            point.interpolation = "BEZIER"
            point.handle_left_type = point.handle_right_type = "FREE"
            point.handle_left = (xs[i] - before, point.co.y)
            point.handle_right = (xs[i] + after, point.co.y)
        curve.update()


def summary(camera) -> str:
    """How a tour camera goes: its views, its turning and its frames."""
    rig = camera.parent
    return (f"{len(set(rig['viewsel_views']))} views, {rig['viewsel_turned']:.0f} degrees of turning, "
            f"frames {rig['viewsel_arrive'][0]}-{rig['viewsel_leave'][-1]}")  # fmt: skip


def tour_camera(scene):
    """The scene's tour camera (of the scored volume, else any), or a clear error."""
    rigs = [o for o in scene.objects if o.type == "CAMERA" and RIG_TAG in o.keys()]
    if not rigs:
        raise ViewselError("the scene has no tour: run Create Tour first")
    owner = getattr(getattr(scene, "viewsel", None), "result_object", None)
    return next((o for o in rigs if owner is not None and o[RIG_TAG] == owner.name), rigs[0])


def render_tour(scene, target, options: StillsOptions | None = None, log=print) -> Path:
    """Render the tour to a video (``target`` a file: H.264 in MPEG-4) or to PNG frames (``target`` a folder)."""
    return animation.render_animation(scene, target, tour_camera(scene), options, log)
