# SPDX-License-Identifier: GPL-3.0-or-later
"""Make a viewpoint camera the scene's camera."""

import bpy
from bpy.props import StringProperty


class VIEWSEL_OT_set_active_camera(bpy.types.Operator):
    """Make this camera the scene's active camera (the look's lights follow it)"""

    bl_idname = "viewsel.set_active_camera"
    bl_label = "Set Active Camera"
    bl_options = {"REGISTER", "UNDO"}

    camera: StringProperty(name="Camera", description="Camera object name (empty: the active object)")

    def execute(self, context):
        obj = bpy.data.objects.get(self.camera) if self.camera else context.active_object
        if obj is None or obj.type != "CAMERA":
            self.report({"ERROR"}, f"no camera {self.camera!r}" if self.camera else "the active object is no camera")
            return {"CANCELLED"}
        from ..scene import looks

        context.scene.camera = obj
        looks.follow(context.scene, obj)
        return {"FINISHED"}


classes = (VIEWSEL_OT_set_active_camera,)
