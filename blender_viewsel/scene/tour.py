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

import os
from pathlib import Path

import bpy

from ..core import drawing, tour
from ..core.errors import ViewselError
from ..core.settings import StillsOptions, TourOptions
from . import camera_path, cameras, looks, stills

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


def tour_camera(scene):
    """The scene's tour camera (of the scored volume, else any), or a clear error."""
    rigs = [o for o in scene.objects if o.type == "CAMERA" and RIG_TAG in o.keys()]
    if not rigs:
        raise ViewselError("the scene has no tour: run Create Tour first")
    owner = getattr(getattr(scene, "viewsel", None), "result_object", None)
    return next((o for o in rigs if owner is not None and o[RIG_TAG] == owner.name), rigs[0])


def render_tour(scene, target, options: StillsOptions | None = None, log=print) -> Path:
    """Render the tour to a video (``target`` a file: H.264 in MPEG-4) or to PNG frames (``target`` a folder).

    Checked before anything renders: a tour, FFmpeg in this Blender for a video, an even picture size
    and an opaque background for a video, a folder that takes files. Every setting is put back, the
    camera's lens too (zoomed, as the stills are, to keep the framing at another aspect).
    """
    options = options or StillsOptions()
    options.check_values()
    camera = tour_camera(scene)
    rig = camera.parent
    first, last = rig["viewsel_arrive"][0], rig["viewsel_leave"][-1]
    target = os.fspath(target)
    video = not tour.is_frames_folder(target)
    if video:
        _check_video(target, options)
        folder = stills.make_folder(os.path.dirname(os.path.abspath(target)) or ".", "video's folder")
        output = folder / os.path.basename(target)
    else:
        output = stills.make_folder(target, "frames folder")
    framed_for = cameras.field_of_view(camera.data, scene)
    with stills.render_setup(scene, options, log) as change, looks.following(scene):
        stills.keep_field_of_view(change, camera, framed_for, scene)
        change(scene, "camera", camera)
        looks.follow(scene, camera)
        change(scene, "frame_start", first)
        change(scene, "frame_end", last)
        if video:
            _video_output(change, scene)
            change(scene.render, "filepath", str(output))
        else:
            change(scene.render, "filepath", str(output / "frame_####"))
        bpy.ops.render.render(animation=True)
    return _finished(output, video, first, last, options, log)


def _check_video(target: str, options: StillsOptions) -> None:
    if not bpy.app.build_options.codec_ffmpeg:
        raise ViewselError("this Blender has no FFmpeg to write a video: give a folder (ending in /) for PNG frames",
                           target)  # fmt: skip
    if options.background != "look":
        raise ViewselError(f"a video has no transparency and no --background {options.background}: render it to a "
                           "folder of PNG frames (ending in /), or use the look's backdrop", target)  # fmt: skip
    width, height = options.size()
    if width % 2 or height % 2:
        raise ViewselError(f"H.264 video needs an even width and height, got {width}x{height}", target)


def _video_output(change, scene) -> None:
    """H.264 in an MPEG-4 file, at a quality that keeps a volume's gradients."""
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):  # NOTE: 5.0 chooses video among the media types first
        change(settings, "media_type", "VIDEO")
    change(settings, "file_format", "FFMPEG")
    ffmpeg = scene.render.ffmpeg
    change(ffmpeg, "format", "MPEG4")
    change(ffmpeg, "codec", "H264")
    change(ffmpeg, "constant_rate_factor", "HIGH")


def _finished(output: Path, video: bool, first: int, last: int, options: StillsOptions, log) -> Path:
    """Check what the render wrote (and lay PNG frames on the chosen colour); say it."""
    if video:
        if not output.is_file():
            raise ViewselError("the render wrote no video", output)
        log(f"wrote {output} (frames {first}-{last})")
        return output
    frames = [output / f"frame_{frame:04d}.png" for frame in range(first, last + 1)]
    missing = [f for f in frames if not f.is_file()]
    if missing:
        raise ViewselError(f"the render wrote no frame {missing[0].name}", output)
    if options.background_colour() is not None:
        for frame in frames:
            drawing.lay_on_colour(frame, options.background_colour())
    log(f"wrote {len(frames)} frames to {output}")
    return output
