# SPDX-License-Identifier: GPL-3.0-or-later
"""Score View: the entropy of what the viewport (or the active camera) shows, against the sampled views."""

import bpy

from .common import reports_errors


class VIEWSEL_OT_score_view(bpy.types.Operator):
    """Score the view being looked at (the viewport, or the camera it looks through) and place it among the
    sampled views"""

    bl_idname = "viewsel.score_view"
    bl_label = "Score View"
    bl_options = {"REGISTER", "UNDO"}

    @reports_errors
    def execute(self, context):
        from ..scene import explore

        scored = explore.score_view(context.scene, explore.looking(context), context.view_layer)
        explore.show_score(context.scene, scored)
        self.report({"WARNING"} if scored.stale else {"INFO"}, scored.text)
        return {"FINISHED"}


classes = (VIEWSEL_OT_score_view,)
