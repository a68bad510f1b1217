# SPDX-License-Identifier: GPL-3.0-or-later
"""Starting Points: the most unstable views, listed (and optionally as cameras) to start exploring from."""

import bpy

from .common import reports_errors


class VIEWSEL_OT_starting_points(bpy.types.Operator):
    """List the most unstable views, where a small move of the camera changes the picture most (and put a camera at
    each in "Starting Points", replacing earlier ones)"""

    bl_idname = "viewsel.starting_points"
    bl_label = "Starting Points"
    bl_options = {"REGISTER", "UNDO"}

    @reports_errors
    def execute(self, context):
        from ..scene import explore

        props = context.scene.viewsel_explore
        points = explore.make_starting_points(context.scene, props.starting_count, props.starting_cameras)
        made = f"; cameras in '{explore.STARTS}'" if props.starting_cameras else ""
        self.report(
            {"INFO"},
            f"Listed {len(points)} starting points, most unstable view {points[0].view} "
            f"({points[0].instability:.3f} bits){made}",
        )
        return {"FINISHED"}


classes = (VIEWSEL_OT_starting_points,)
