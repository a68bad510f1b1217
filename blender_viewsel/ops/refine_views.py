# SPDX-License-Identifier: GPL-3.0-or-later
"""Refine: search past the samples for better views, modal with progress (Esc cancels)."""

import bpy

from .common import JobOperatorMixin


class VIEWSEL_OT_refine_views(JobOperatorMixin, bpy.types.Operator):
    """Search around each representative (or the current view) for a view with a higher entropy than the samples,
    within its region, and move its camera (or the viewport) there"""

    bl_idname = "viewsel.refine_views"
    bl_label = "Refine"
    bl_options = {"REGISTER", "UNDO"}

    cancelled_report = ({"INFO"}, "Refinement cancelled; nothing changed")

    def make_job(self, context):
        from ..scene.explore import RefineJob

        return RefineJob(context, context.scene.viewsel_explore.refine_target)

    def job_finished(self, context, refinement):
        from ..scene import stored

        result = stored.stored_result(context.scene)
        best_sample = result.views[result.best].entropy
        top = max(refinement.refined, key=lambda r: r.entropy)
        gains = ", ".join(f"{r.gain:+.4f}" for r in refinement.refined)
        moved = f"; moved {refinement.moved} cameras" if refinement.target != "VIEW" else "; turned the viewport"
        self.report(
            {"INFO"},
            f"Refined {len(refinement.refined)} views (gains {gains} bits): best {top.entropy:.4f} bits, "
            f"{top.entropy - best_sample:+.4f} against the best sample{moved}",
        )
        return {"FINISHED"}


classes = (VIEWSEL_OT_refine_views,)
