# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluate Views: score every view of the active volume, modal with progress (Esc cancels)."""

import bpy

from .common import JobOperatorMixin


class VIEWSEL_OT_evaluate_views(JobOperatorMixin, bpy.types.Operator):
    """Score the views of the active volume with its transfer function and the panel's settings"""

    bl_idname = "viewsel.evaluate_views"
    bl_label = "Evaluate Views"
    bl_options = {"REGISTER", "UNDO"}

    cancelled_report = ({"INFO"}, "Evaluation cancelled; nothing changed")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def make_job(self, context):
        from ..scene.evaluation import EvaluationJob

        return EvaluationJob(context)

    def job_finished(self, context, result):
        best = result.views[result.best]
        self.report(
            {"INFO"},
            f"Scored {len(result.views)} views on {result.backend}: best entropy {best.entropy:.4f} bits, "
            f"{len(result.representatives)} regions",
        )
        return {"FINISHED"}


classes = (VIEWSEL_OT_evaluate_views,)
