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

import bpy
from bpy.props import FloatProperty, IntProperty, PointerProperty, StringProperty

from ..core.errors import ViewselError
from ..scene.evaluation import Job
from .common import JobOperatorMixin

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


# ----------------------------------------------------------------------------- the job


class SeriesJob(Job):
    """``timevarying.evaluate_series`` for a volume sequence object: the active one, or the panel's Series path.

    The Series path is used when it is set and is not where the active sequence object came from;
    bringing it in (``scene.volume.import_series``) makes the object at once, after the settings are
    checked. Closing the job unstored (Esc, an error) removes that object, its data and the .vdb
    files written for it, and puts the selection back. The result is stored as the other jobs' are,
    by ``store()``. ``source`` says which series was scored.
    """

    def __init__(self, context, log=print):
        from ..core import timevarying
        from ..core.settings import SeriesOptions, Settings
        from ..core.view_sphere import parse_sphere
        from ..gpu import select_backend
        from ..scene import material, volume
        from ..scene.evaluation import settings_from_props

        props = context.scene.viewsel_series
        main = getattr(context.scene, "viewsel", None)
        if main is not None:
            settings, sphere, backend_name = settings_from_props(main), parse_sphere(main.sphere), main.backend
        else:
            settings, sphere, backend_name = Settings(), parse_sphere("octahedron:2"), "auto"
        settings.check(sphere.count)  # before anything is made: bad settings leave the file as it was
        options = SeriesOptions(
            k=props.k, segments=props.segments or None, path_penalty=props.path_penalty, max_turn=props.max_turn
        )
        obj = context.active_object
        path = bpy.path.abspath(props.source) if props.source else ""
        undo = None
        if path and not (volume.is_sequence(obj) and _same_source(path, obj.get(volume.PROP_SOURCE))):
            undo = _ImportUndo(context)
            obj, steps = volume.import_series(context, path, props.grid or None, written=undo.files)
            undo.obj = obj
            source = f"the Series path {props.source!r}"
        elif volume.is_sequence(obj):
            steps = volume.sequence_steps(obj)
            source = f"the active volume sequence {obj.name!r}"
        else:
            raise ViewselError("select a volume sequence object, or set the Series path in the Time Series panel")
        try:
            warnings: list[str] = []
            backend, reason = select_backend(backend_name, log=warnings.append)
            tf = material.transfer_function(obj)
            generator = timevarying.evaluate_series(steps, tf, sphere, backend, settings, options)
        except BaseException:
            if undo is not None:
                undo()
            raise
        super().__init__(generator, store_series_result, obj, warnings, reason)
        self.cleanup = undo
        self.source = source


def _same_source(path: str, stored) -> bool:
    """Whether the Series path names the file or folder a sequence object was brought in from."""
    if not stored:
        return False

    def norm(p: str) -> str:
        return os.path.normcase(os.path.realpath(os.path.expanduser(str(p).rstrip("/\\") or str(p))))

    return norm(path) == norm(stored)


class _ImportUndo:
    """Removes an object brought in for a job (its data, material and written .vdb files) and restores the selection."""

    def __init__(self, context):
        view_layer = context.view_layer
        self.view_layer = view_layer
        self.active = view_layer.objects.active.name if view_layer.objects.active is not None else None
        self.selected = [o.name for o in view_layer.objects.selected]
        self.files: list = []
        self.obj = None

    def __call__(self) -> None:
        obj, self.obj = self.obj, None
        if obj is not None:
            try:
                data = obj.data
                materials = [m for m in data.materials if m is not None]
                bpy.data.objects.remove(obj)
                if data.users == 0:
                    bpy.data.volumes.remove(data)
                for m in materials:
                    if m.users == 0:
                        bpy.data.materials.remove(m)
            except ReferenceError:  # the user deleted it already
                pass
        for path in self.files:
            try:
                os.remove(path)
            except OSError:
                pass
        self.files = []
        objects = self.view_layer.objects
        for name in self.selected:
            other = objects.get(name)
            if other is not None:
                other.select_set(True)
        objects.active = objects.get(self.active) if self.active else None


def store_series_result(scene, obj, result) -> None:
    """Keep the result's JSON on the scene and show its plot (written as PNG in Blender's temp folder)."""
    from ..core.drawing import write_entropy_plot

    props = scene.viewsel_series
    props.result_json = result.to_json()
    props.result_object = obj
    path = os.path.join(bpy.app.tempdir or bpy.utils.user_resource("DATAFILES"), "viewsel_series_plot.png")
    write_entropy_plot(result, path)
    image = bpy.data.images.get(PLOT_IMAGE)
    if image is None:
        image = bpy.data.images.load(path)
        image.name = PLOT_IMAGE
    else:
        image.filepath = path
        image.reload()
    image.pack()  # the temp folder goes away with the session; the plot stays with the file
    props.plot_image = image


def stored_series_result(scene):
    """The scene's last series Result, or a clear error."""
    import json

    from ..core.result import Result

    text = scene.viewsel_series.result_json
    if not text:
        raise ViewselError("no series scored yet: run Evaluate Series first")
    return Result.from_dict(json.loads(text))


# ----------------------------------------------------------------------------- the operator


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


classes = (VIEWSEL_PG_series, VIEWSEL_OT_evaluate_series)
