# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluate Series: score every view at every step of a time series, modal with progress (Esc cancels).

The series is the active volume sequence object, or the panel's Series path (a folder, the first file
of a numbered sequence, a 4D file or a NetCDF file), which is first brought in as a volume sequence
object (a VDB sequence as it is; other formats written as numbered .vdb files). The settings live on
``Scene.viewsel_series`` (``VIEWSEL_PG_series``, which adds that pointer when it is registered); the
views, transfer function and backend come from the main panel's ``Scene.viewsel`` when it is there.

NOTE: no ``from __future__ import annotations``: bpy reads the property annotations at class creation.
"""

import os
import time
from pathlib import Path

import bpy
from bpy.props import FloatProperty, IntProperty, PointerProperty, StringProperty

from ..core.errors import ViewselError

_STEP_SECONDS = 0.08  # work per timer tick: the UI stays responsive and Esc is seen quickly
PLOT_IMAGE = "Viewsel Entropy Plot"


class VIEWSEL_PG_series(bpy.types.PropertyGroup):
    """Time-series settings and the last series result of a scene (``Scene.viewsel_series``)."""

    __slots__ = ()
    source: StringProperty(
        name="Series",
        subtype="FILE_PATH",
        description="Folder, first file of a numbered sequence, 4D file or NetCDF file "
        "(empty: the active volume sequence object)",
    )
    grid: StringProperty(name="Grid", description="VDB grid or NetCDF variable (empty: the default)")
    k: FloatProperty(
        name="Change Weight k", default=0.9, min=0.01, max=0.99, precision=2,
        description="Weight of a voxel's change of opacity against its opacity in the noteworthiness",
    )  # fmt: skip
    segments: IntProperty(
        name="Segments",
        default=0,
        min=0,
        description="A best view per this many equal runs (0: where the best changes)",
    )
    path_penalty: FloatProperty(
        name="Motion Penalty", default=0.5, min=0.0, precision=3, description="Bits per radian of camera motion"
    )
    max_turn: FloatProperty(
        name="Max Turn", default=30.0, min=1.0, max=180.0, description="Most degrees the camera may turn per step"
    )
    frames_per_step: IntProperty(
        name="Frames per Step", default=1, min=1, description="Frames between path keys (not a volume sequence)"
    )
    result_json: StringProperty(name="Series Result", description="The last series result (JSON)", options={"HIDDEN"})
    result_object: PointerProperty(type=bpy.types.Object, name="Volume", description="The series that was scored")
    plot_image: PointerProperty(type=bpy.types.Image, name="Plot", description="Conditional entropy over time")

    @classmethod
    def register(cls):
        bpy.types.Scene.viewsel_series = PointerProperty(type=cls)

    @classmethod
    def unregister(cls):
        del bpy.types.Scene.viewsel_series


# ----------------------------------------------------------------------------- bringing a series in


def _is_sequence(obj) -> bool:
    return obj is not None and obj.type == "VOLUME" and obj.data.is_sequence


def _series_value_range(steps) -> tuple[float, float]:
    lo, hi = min(float(s.data.min()) for s in steps), max(float(s.data.max()) for s in steps)
    return lo, hi if hi > lo else lo + 1.0


def _free_stem(folder: Path, stem: str) -> str:
    candidate, n = stem, 1
    while any(folder.glob(f"{candidate}_[0-9][0-9][0-9][0-9].vdb")):
        n += 1
        candidate = f"{stem}.{n:03d}"
    return candidate


def import_series(context, source: str, grid: str | None):
    """Read a series and link it as a volume sequence object with the transfer-function material.

    Returns (object, steps). The object shows step i at frame ``scene.frame_start + i``.
    """
    from ..core import readers, series
    from ..scene import material
    from ..scene import volume as scene_volume

    steps = series.read_series(source, grid=grid)
    first = Path(steps[0].source)
    if readers.volume_extension(first) == ".vdb" and all(s.source.lower().endswith(".vdb") for s in steps):
        files = [Path(s.source) for s in steps]
        grid_name = grid or readers.chosen_grid(first, grid)
    else:
        folder, stored = scene_volume.volume_folder()
        folder.mkdir(parents=True, exist_ok=True)
        stem = _free_stem(folder, steps[0].name.rstrip("0123456789_-.") or "series")
        files = [readers.write_vdb(s, folder / f"{stem}_{i + 1:04d}.vdb") for i, s in enumerate(steps)]
        grid_name = "density"
    data = bpy.data.volumes.new(first.stem)
    data.filepath = str(files[0])
    data.is_sequence = True
    data.frame_duration = len(files)
    data.frame_start = context.scene.frame_start
    # Blender shows file number n at frame n - 1 - offset + start: the first file at frame_start.
    data.frame_offset = (series.frame_number(files[0]) or 1) - 1
    obj = bpy.data.objects.new(data.name, data)
    value_range = _series_value_range(steps)
    obj[scene_volume.PROP_RANGE] = value_range
    obj[scene_volume.PROP_GRID] = grid_name
    obj[scene_volume.PROP_SOURCE] = str(source)
    context.collection.objects.link(obj)
    material.assign(obj, grid_name, value_range, min(steps[0].spacing))
    for other in context.view_layer.objects.selected:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj, steps


def sequence_steps(obj):
    """The steps of a volume sequence object, in frame order (as many as the sequence shows)."""
    from ..core import series
    from ..scene import volume as scene_volume

    files = series.sequence_files(scene_volume.vdb_path(obj))
    # Blender shows file number 1 + frame_offset at frame_start, then frame_duration files (0: all).
    volume = obj.data
    lo = 1 + volume.frame_offset
    hi = volume.frame_offset + volume.frame_duration if volume.frame_duration else float("inf")
    shown = [f for f in files if lo <= (series.frame_number(f) or 0) <= hi]
    if not shown:
        raise ViewselError(f"volume {obj.name!r} shows files {lo} on, but its sequence has no such file", files[0])
    return series.read_series([str(f) for f in shown], grid=obj.get(scene_volume.PROP_GRID) or None)


# ----------------------------------------------------------------------------- the job


class SeriesJob:
    """The series generator for one volume sequence object, stepped by the operator."""

    def __init__(self, context, log=print):
        from ..core import timevarying
        from ..core.pipeline import Settings
        from ..core.view_sphere import parse_sphere
        from ..gpu import select_backend
        from ..scene import material

        props = context.scene.viewsel_series
        obj = context.active_object
        if props.source and not _is_sequence(obj):
            obj, steps = import_series(context, bpy.path.abspath(props.source), props.grid or None)
        elif _is_sequence(obj):
            steps = sequence_steps(obj)
        else:
            raise ViewselError("select a volume sequence object, or set the Series path in the Time Series panel")
        self.obj = obj
        main = getattr(context.scene, "viewsel", None)
        if main is not None:
            from ..scene.evaluation import settings_from_props

            settings, sphere, backend_name = settings_from_props(main), parse_sphere(main.sphere), main.backend
        else:
            settings, sphere, backend_name = Settings(), parse_sphere("octahedron:2"), "auto"
        options = timevarying.SeriesOptions(
            k=props.k, segments=props.segments or None, path_penalty=props.path_penalty, max_turn=props.max_turn
        )
        self.warnings: list[str] = []
        backend, self.reason = select_backend(backend_name, log=self.warnings.append)
        tf = material.transfer_function(obj)
        self._generator = timevarying.evaluate_series(steps, tf, sphere, backend, settings, options)
        self.fraction, self.message, self.result = 0.0, "starting", None

    def step(self) -> bool:
        try:
            progress = next(self._generator)
        except StopIteration as stop:
            self.result = stop.value
            self.fraction, self.message = 1.0, "done"
            return True
        self.fraction, self.message = progress.fraction, progress.message
        return False

    def run(self):
        while not self.step():
            pass
        return self.result

    def close(self) -> None:
        self._generator.close()

    def store(self, scene) -> None:
        store_series_result(scene, self.obj, self.result)


def store_series_result(scene, obj, result) -> None:
    """Keep the result's JSON on the scene and show its plot (written as PNG in Blender's temp folder)."""
    from ..core import timevarying

    props = scene.viewsel_series
    props.result_json = result.to_json()
    props.result_object = obj
    path = os.path.join(bpy.app.tempdir or bpy.utils.user_resource("DATAFILES"), "viewsel_series_plot.png")
    timevarying.write_entropy_plot(result, path)
    image = bpy.data.images.get(PLOT_IMAGE)
    if image is None:
        image = bpy.data.images.load(path)
        image.name = PLOT_IMAGE
    else:
        image.filepath = path
        image.reload()
    image.pack()  # the temp folder goes away with the session; the plot stays with the file
    props.plot_image = image


def stored_series_result(scene) -> dict:
    """The scene's last series result as its JSON dict, or a clear error."""
    import json

    text = scene.viewsel_series.result_json
    if not text:
        raise ViewselError("no series scored yet: run Evaluate Series first")
    return json.loads(text)


# ----------------------------------------------------------------------------- the operator


class VIEWSEL_OT_evaluate_series(bpy.types.Operator):
    """Score every view at every step of a time series: best fixed view, segments and a camera path"""

    bl_idname = "viewsel.evaluate_series"
    bl_label = "Evaluate Series"
    bl_options = {"REGISTER", "UNDO"}

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "viewsel_series")

    def _start(self, context):
        try:
            self._job = SeriesJob(context)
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
        fixed = result.extra["best_fixed"]
        self.report(
            {"INFO"},
            f"Scored {len(result.views)} views x {len(result.extra['steps'])} steps on {result.backend}: best fixed "
            f"view {fixed['view']} ({fixed['total_entropy']:.3f} bits), {len(result.extra['segments'])} segments",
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
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.close()
            self._end(context)
            self.report({"WARNING"}, "Evaluate Series cancelled")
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
        context.window_manager.progress_update(int(100 * self._job.fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"ViewSel: {self._job.message}  {100 * self._job.fraction:.0f}%  (Esc to cancel)"
            )
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)


classes = (VIEWSEL_PG_series, VIEWSEL_OT_evaluate_series)
