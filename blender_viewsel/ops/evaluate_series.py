# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluate Series: score every view at every step of a time series, modal with progress (Esc cancels).

What is scored, and how, is ``scene.series.SeriesJob``; the settings are ``Scene.viewsel_series``.
"""

import bpy

from .common import JobOperatorMixin


class VIEWSEL_OT_evaluate_series(JobOperatorMixin, bpy.types.Operator):
    """Score every view at every step of a time series: best fixed view, segments and a camera path"""

    bl_idname = "viewsel.evaluate_series"
    bl_label = "Evaluate Series"
    bl_options = {"REGISTER", "UNDO"}

    cancelled_report = ({"WARNING"}, "Evaluate Series cancelled")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "viewsel_series")

    def make_job(self, context):
        from ..scene.series import SeriesJob

        job = SeriesJob(context)
        self.report({"INFO"}, f"Evaluate Series scores {job.source}")
        return job

    def job_finished(self, context, result):
        series, fixed = result.series, result.series.best_fixed
        self.report(
            {"INFO"},
            f"Scored {len(result.views)} views x {len(series.steps)} steps on {result.backend}: best fixed "
            f"view {fixed.view} ({fixed.total_entropy:.3f} bits), {len(series.segments)} segments "
            f"(from {self._job.source})",
        )
        return {"FINISHED"}


classes = (VIEWSEL_OT_evaluate_series,)
