# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Cameras at the representative views."""

import bpy

from .common import reports_errors


class VIEWSEL_OT_create_cameras(bpy.types.Operator):
    """Make a camera at each region's representative view in the "Viewpoints" collection (replacing earlier ones)"""

    bl_idname = "viewsel.create_cameras"
    bl_label = "Create Cameras"
    bl_options = {"REGISTER", "UNDO"}

    @reports_errors
    def execute(self, context):
        from .. import api
        from ..scene import cameras

        made = api.make_cameras(context.scene)
        self.report({"INFO"}, f"Made {len(made)} cameras in '{cameras.COLLECTION}'")
        return {"FINISHED"}


classes = (VIEWSEL_OT_create_cameras,)
