# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluate Views: score every view of the active volume, modal with progress (Esc cancels)."""

import time

import bpy

from ..core.errors import ViewselError

_STEP_SECONDS = 0.08  # work per timer tick: the UI stays responsive and Esc is seen quickly


class VIEWSEL_OT_evaluate_views(bpy.types.Operator):
    """Score the views of the active volume with its transfer function and the panel's settings"""

    bl_idname = "viewsel.evaluate_views"
    bl_label = "Evaluate Views"
    bl_options = {"REGISTER", "UNDO"}

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def _start(self, context):
        from ..scene.evaluation import EvaluationJob

        try:
            self._job = EvaluationJob(context)
        except ViewselError as error:
            self.report({"ERROR"}, str(error))
            return False
        for warning in self._job.warnings:
            self.report({"WARNING"}, warning)
        return True

    def _finish(self, context):
        job = self._job
        job.store(context.scene)
        result = job.result
        for note in result.notes:
            self.report({"INFO"}, note)
        best = result.views[result.best]
        self.report(
            {"INFO"},
            f"Scored {len(result.views)} views on {result.backend}: best entropy {best.entropy:.4f} bits, "
            f"{len(result.representatives)} regions",
        )
        return {"FINISHED"}

    def execute(self, context):
        # The background path (scripts, tests): timers do not run there, so the work runs here.
        if not self._start(context):
            return {"CANCELLED"}
        try:
            self._job.run()
        except ViewselError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        return self._finish(context)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        if not self._start(context):
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def _status(self, context):
        job = self._job
        text = f"ViewSel: {job.message}  {100 * job.fraction:.0f}%  (Esc to cancel)"
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        context.window_manager.progress_update(int(100 * job.fraction))

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._job.close()
            self._end(context)
            self.report({"INFO"}, "Evaluation cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        deadline = time.perf_counter() + _STEP_SECONDS
        try:
            while time.perf_counter() < deadline:
                if self._job.step():
                    self._end(context)
                    return self._finish(context)
        except ViewselError as error:
            self._end(context)
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self._status(context)
        return {"RUNNING_MODAL"}


classes = (VIEWSEL_OT_evaluate_views,)
