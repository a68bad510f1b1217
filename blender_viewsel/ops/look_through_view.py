# SPDX-License-Identifier: GPL-3.0-or-later
"""Look through a scored view in the 3D viewport."""

import bpy
from bpy.props import IntProperty


class VIEWSEL_OT_look_through_view(bpy.types.Operator):
    """Turn the 3D viewport to look through this view"""

    bl_idname = "viewsel.look_through_view"
    bl_label = "Look Through View"
    bl_options = {"REGISTER"}

    index: IntProperty(name="View", default=-1, description="View index (-1: the list's active view)")

    def execute(self, context):
        from ..scene import viewport

        props = context.scene.viewsel
        index = self.index if self.index >= 0 else props.active_index
        if not viewport.look_through(context, index):
            self.report({"WARNING"}, "no 3D viewport or no scored view to look through")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (VIEWSEL_OT_look_through_view,)
