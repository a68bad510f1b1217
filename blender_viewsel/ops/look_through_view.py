# SPDX-License-Identifier: GPL-3.0-or-later
"""Look through a scored view in the 3D viewport."""

import bpy
from bpy.props import IntProperty

from .common import reports_errors


class VIEWSEL_OT_look_through_view(bpy.types.Operator):
    """Turn the 3D viewport to look through this view"""

    bl_idname = "viewsel.look_through_view"
    bl_label = "Look Through View"
    bl_options = {"REGISTER"}

    index: IntProperty(name="View", default=-1, description="View index (-1: the list's active view)")

    @reports_errors
    def execute(self, context):
        from ..core.errors import ViewselError
        from ..scene import stored, viewport

        props = context.scene.viewsel
        index = self.index if self.index >= 0 else props.active_index
        result, _ = stored.result_and_volume(context.scene)  # a clear error when the result or its volume is gone
        if not 0 <= index < len(result.views):
            raise ViewselError(f"no view {index} to look through: the result has views 0..{len(result.views) - 1}")
        if not viewport.look_through(context, index):
            self.report({"WARNING"}, "no 3D viewport to turn (or Look Through on Click is off)")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (VIEWSEL_OT_look_through_view,)
