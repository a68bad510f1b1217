# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Camera Path: key the last series result's path as a camera moving around the view sphere."""

import bpy

from .common import reports_errors


class VIEWSEL_OT_create_camera_path(bpy.types.Operator):
    """Key a camera that follows the series' best path, smoothly around the volume, and make it the scene camera"""

    bl_idname = "viewsel.create_camera_path"
    bl_label = "Create Camera Path"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "viewsel_series", None)
        return props is not None and bool(props.result_json)

    @reports_errors
    def execute(self, context):
        from .. import api
        from ..scene import series

        result = series.stored_series_result(context.scene)
        obj = series.series_result_object(context.scene)
        frames_per_step = context.scene.viewsel_series.frames_per_step
        camera = api.key_path(result, obj, scene=context.scene, frames_per_step=frames_per_step)
        frames = list(camera.parent["viewsel_frames"])
        self.report({"INFO"}, f"Keyed {camera.name!r} on {len(frames)} steps, frames {frames[0]}..{frames[-1]}")
        return {"FINISHED"}


classes = (VIEWSEL_OT_create_camera_path,)
