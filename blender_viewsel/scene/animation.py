# SPDX-License-Identifier: GPL-3.0-or-later
"""A keyed camera's frames rendered to a video (H.264 in MPEG-4) or to PNG frames: the tour's and the series path's.

Checked before anything renders: FFmpeg in this Blender for a video, an even picture size and an opaque
background for a video, a folder that takes files. Every setting is put back, the camera's lens too
(zoomed, as the stills are, to keep the framing at another aspect).
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy

from ..core import drawing, tour
from ..core.cancel import deferred
from ..core.errors import ViewselError
from ..core.settings import StillsOptions
from . import cameras, looks, stills


def keyed_frames(camera) -> tuple[int, int]:
    """The first and last frame of a tour's or a camera path's camera (``tour.create_tour``,
    ``camera_path.create_camera_path``), from its rig; a clear error for any other camera."""
    rig = getattr(camera, "parent", None)
    keys = rig.keys() if rig is not None else ()
    if "viewsel_leave" in keys:  # a tour: from its first arrival to its last departure
        return rig["viewsel_arrive"][0], rig["viewsel_leave"][-1]
    if "viewsel_frames" in keys:  # a camera path: a key per step
        return rig["viewsel_frames"][0], rig["viewsel_frames"][-1]
    raise ViewselError(f"{getattr(camera, 'name', camera)!r} is not the camera of a tour or of a camera path")


def render_animation(scene, target, camera, options: StillsOptions | None = None, log=print) -> Path:
    """Render a tour's or camera path's ``camera`` over its keyed frames to a video (``target`` a file) or PNG
    frames frame_NNNN.png (``target`` a folder, ending in /)."""
    options = options or StillsOptions()
    options.check_values()
    first, last = keyed_frames(camera)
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
        with deferred():  # Ctrl-C: the animation is finished, then the run cancels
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
