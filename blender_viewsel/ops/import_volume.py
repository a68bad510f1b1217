# SPDX-License-Identifier: GPL-3.0-or-later
"""ViewSel > Import Volume."""

import threading

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ..core.errors import USER_ERRORS, user_error
from ..core.formats import FILE_FILTER
from ..core.settings import ReadingOptions, Settings
from ..scene.properties import options_named_as_shown, panel_options, with_options
from .common import kept_on_error, reports_errors


class Cancelled(Exception):
    """Esc during a read: raised on the reading thread at its next box."""


@with_options(*panel_options(ReadingOptions), Settings.described_option("max_resolution"))
class VIEWSEL_OT_import_volume(bpy.types.Operator, ImportHelper):
    """Import a volume (.vdb kept as is; .npy .nrrd .nii .raw .tif, an OME-Zarr or a folder of TIFF slices written
    to a .vdb, at Max Resolution as a block-mean copy made as it is read) with a transfer-function material"""

    bl_idname = "viewsel.import_volume"
    bl_label = "Import Volume"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=FILE_FILTER, options={"HIDDEN"})

    _thread = None
    _timer = None

    def invoke(self, context, event):
        if not self.properties.is_property_set("max_resolution"):  # the copy the scene scores, by default
            self.max_resolution = context.scene.viewsel.max_resolution
        return ImportHelper.invoke(self, context, event)

    def _options(self):
        return ReadingOptions.from_options(self, properties=True), self.max_resolution or None

    @reports_errors
    def execute(self, context):
        from .. import api

        reading, limit = self._options()
        plan = api.import_plan(self.filepath, reading=reading, max_resolution=limit)
        if plan is not None:  # said before anything is read or written
            self.report({"INFO"}, f"Reading {plan}")
        if plan is not None and context.window is not None and not bpy.app.background:
            return self._start_modal(context, reading, limit)
        obj = api.import_volume(self.filepath, reading=reading, max_resolution=limit)
        return self._imported(context, obj)

    def _imported(self, context, obj):
        from ..scene import material

        props = context.scene.viewsel
        material.apply_preset(obj, props.preset, props.preset_parameter)
        self.report({"INFO"}, f"Imported {obj.name} ({obj.data.filepath})")
        return {"FINISHED"}

    # ------------------------------------------------------------------ the UI path: read on a thread, Esc stops it

    def _start_modal(self, context, reading, limit):
        from dataclasses import asdict

        from ..core.formats import read_volume
        from ..scene.volume import import_folder, import_source

        source = import_source(self.filepath)
        self._source, self._checked = source, import_folder(source)
        self._stop, self._done, self._outcome = threading.Event(), [0, 1], None
        keywords = {k: v for k, v in asdict(reading).items() if k != "step"}

        def progress(done: int, total: int) -> None:
            self._done[:] = [done, total]
            if self._stop.is_set():
                raise Cancelled

        def read() -> None:
            try:
                self._outcome = read_volume(source, max_resolution=limit, progress=progress, **keywords)
            except BaseException as error:  # noqa: BLE001 -- handed to the main thread, which reports it
                self._outcome = error

        self._thread = threading.Thread(target=read, name="viewsel-import", daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self.cancel(context)
            self.report({"INFO"}, "Import cancelled: nothing was written")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        done, total = self._done
        if self._thread.is_alive():
            context.window_manager.progress_update(int(100 * done / max(total, 1)))
            if context.workspace is not None:
                context.workspace.status_text_set(f"ViewSel: reading chunk {done}/{total}  (Esc to cancel)")
            return {"RUNNING_MODAL"}
        self._end(context)
        outcome = self._outcome
        try:
            if isinstance(outcome, BaseException):
                raise outcome
            return self._link(context, outcome)
        except USER_ERRORS as error:
            self.report({"ERROR"}, str(user_error(error)))
            return {"CANCELLED"}

    def _link(self, context, volume):
        from ..scene.volume import link_imported

        with kept_on_error(context), options_named_as_shown():
            obj = link_imported(context, self._source, volume, self.grid or None, self._checked)
            return self._imported(context, obj)

    def cancel(self, context):
        """Esc, or Blender ending the operator: the thread stops at its next box; nothing was written yet."""
        if self._stop is not None:
            self._stop.set()
        self._end(context)

    _stop = None

    def _end(self, context):
        if self._timer is None:
            return
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


classes = (VIEWSEL_OT_import_volume,)
