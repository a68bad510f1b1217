# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Cameras at the representative views."""

import bpy

from ..core.errors import ViewselError


class VIEWSEL_OT_create_cameras(bpy.types.Operator):
    """Make a camera at each region's representative view in the "Viewpoints" collection (replacing earlier ones)"""

    bl_idname = "viewsel.create_cameras"
    bl_label = "Create Cameras"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        from ..scene import cameras, evaluation

        try:
            result = evaluation.stored_result(context.scene)
            obj = evaluation.result_object(context.scene)
        except ViewselError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        made = cameras.create_cameras(context.scene, obj, result)
        self.report({"INFO"}, f"Made {len(made)} cameras in '{cameras.COLLECTION}'")
        return {"FINISHED"}


classes = (VIEWSEL_OT_create_cameras,)
