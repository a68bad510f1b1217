# SPDX-License-Identifier: GPL-3.0-or-later
"""What several operators share: ViewselError as one error report (a failed run leaving the file as it was:
``scene.rollback``), and a modal operator that steps a job.

Nothing here is registered: the operators in the other modules use these.
"""

import functools
import time
import traceback

import bpy

from ..core.errors import USER_ERRORS, user_error
from ..scene.properties import options_named_as_shown
from ..scene.rollback import kept_on_error

_STEP_SECONDS = 0.08  # work per timer tick: the UI stays responsive and Esc is seen quickly


def reports_errors(execute):
    """Decorate an operator's ``execute``: a ViewselError becomes one error report and ``{"CANCELLED"}``.

    Inside, an option's error names it as the panel shows it ("Regions", not "--partitions"), and a
    failed run leaves the file as it was (``kept_on_error``).
    """

    @functools.wraps(execute)
    def wrapper(self, context):  # NOTE: exactly (self, context): Blender checks the argument count
        try:
            with kept_on_error(context), options_named_as_shown():
                return execute(self, context)
        except USER_ERRORS as error:
            self.report({"ERROR"}, str(user_error(error)))
            return {"CANCELLED"}

    return wrapper


class JobOperatorMixin:
    """Run a steppable job (``scene.evaluation.Job``): in ``execute`` at once, or modal from ``invoke``.

    Modal, each timer tick steps the job for a short while and shows its progress in the status bar
    and the cursor; Esc (or Blender cancelling the operator) closes the job, so nothing is stored.
    Mix in before ``bpy.types.Operator`` and define:

    - ``make_job(context)``: the job (raises ViewselError for bad input);
    - ``job_finished(context, result)``: the summary report once the result is stored (and its notes
      reported); returns ``{"FINISHED"}``;
    - ``cancelled_report``: (report type, message) for Esc.
    """

    cancelled_report = ({"INFO"}, "Cancelled")
    _job = None
    _timer = None
    _scene_name = ""

    def make_job(self, context):
        raise NotImplementedError

    def job_finished(self, context, result):
        return {"FINISHED"}

    def _start(self, context) -> bool:
        try:
            with options_named_as_shown():
                self._job = self.make_job(context)
        except USER_ERRORS as error:
            self.report({"ERROR"}, str(user_error(error)))
            return False
        self._scene_name = context.scene.name
        for warning in self._job.warnings:
            self.report({"WARNING"}, warning)
        return True

    def _finish(self, context):
        # Into the scene the run began in, should the user have switched scenes meanwhile.
        self._job.store(bpy.data.scenes.get(self._scene_name) or context.scene)
        result = self._job.result
        for note in result.notes:
            self.report({"INFO"}, note)
        return self.job_finished(context, result)

    def execute(self, context):
        # The background path (scripts, tests): timers do not run there, so the work runs here.
        try:
            with kept_on_error(context):
                if not self._start(context):
                    return {"CANCELLED"}
                try:
                    self._job.run()
                    return self._finish(context)
                except BaseException:
                    self._close_job()  # undo what the job made; a bug's traceback still shows
                    raise
        except USER_ERRORS as error:
            self.report({"ERROR"}, str(user_error(error)))
            return {"CANCELLED"}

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

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self.cancel(context)
            self.report(*self.cancelled_report)
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        deadline = time.perf_counter() + _STEP_SECONDS
        try:
            self._job.check_object()  # deleted or undone since the last tick: stop now, not at the end
            while not self._job.step():  # at least one step a tick
                if time.perf_counter() >= deadline:
                    self._status(context)
                    return {"RUNNING_MODAL"}
            self._end(context)
            return self._finish(context)
        except USER_ERRORS as error:
            self._fail(context, str(user_error(error)))
            return {"CANCELLED"}
        except Exception as error:  # a bug, not bad input: still free the timer and the progress bar
            traceback.print_exc()  # the whole story for the console; the report has one line
            message = " ".join(str(error).split()) or "no message"
            self._fail(context, f"Unexpected error: {type(error).__name__}: {message}")
            return {"CANCELLED"}

    def cancel(self, context):
        """Esc, or Blender ending the modal operator (a file load, the window closing): stop, store nothing."""
        self._close_job()
        self._end(context)

    def _fail(self, context, message: str) -> None:
        self._end(context)
        self._close_job()
        self.report({"ERROR"}, message)

    def _close_job(self) -> None:
        """Close the job unless it stored its result (closing undoes what the job made for itself)."""
        job = self._job
        if job is not None and not getattr(job, "stored", False):
            try:
                job.close()
            except Exception as error:  # noqa: BLE001 - closing must not hide the error being reported
                print(f"ViewSel: closing the job failed: {error}")

    def _status(self, context):
        job = self._job
        if context.workspace is not None:
            context.workspace.status_text_set(f"ViewSel: {job.message}  {100 * job.fraction:.0f}%  (Esc to cancel)")
        context.window_manager.progress_update(int(100 * job.fraction))

    def _end(self, context):
        wm = context.window_manager
        if self._timer is None:
            return  # ended already (or never started: the background path)
        wm.event_timer_remove(self._timer)
        self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
