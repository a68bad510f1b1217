# SPDX-License-Identifier: GPL-3.0-or-later
"""A time series in the scene: its settings (``Scene.viewsel_series``), the job that scores it, its stored result.

The series is the active volume sequence object, or the panel's Series path (a folder, the first file
of a numbered sequence, a 4D file or a NetCDF file), which is first brought in as a volume sequence
object (a VDB sequence as it is; other formats written as numbered .vdb files). The views, the
settings and the backend come from the main panel's ``Scene.viewsel`` when it is there.

NOTE: no ``from __future__ import annotations``: bpy reads the property annotations at class creation.
"""

import functools
import json
import os

import bpy
from bpy.props import IntProperty, PointerProperty, StringProperty

from ..core.errors import ViewselError
from ..core.result import Result
from ..core.settings import ReadingOptions, SeriesOptions
from .evaluation import Job
from .properties import OnEveryScene, options_named_as_shown, panel_options, with_options

PLOT_IMAGE = "Viewsel Entropy Plot"


@with_options(*panel_options(SeriesOptions), ReadingOptions.described_option("grid"))
class VIEWSEL_PG_series(OnEveryScene, bpy.types.PropertyGroup):
    """Time-series settings and the last series result of a scene (``Scene.viewsel_series``)."""

    __slots__ = ()
    scene_attribute = "viewsel_series"
    source: StringProperty(
        name="Series",
        subtype="FILE_PATH",
        description="Folder, first file of a numbered sequence, 4D file or NetCDF file "
        "(empty: the active volume sequence object)",
    )
    frames_per_step: IntProperty(
        name="Frames per Step", default=1, min=1, description="Frames between path keys (not a volume sequence)"
    )
    result_json: StringProperty(name="Series Result", description="The last series result (JSON)", options={"HIDDEN"})
    result_object: PointerProperty(type=bpy.types.Object, name="Volume", description="The series that was scored")
    plot_image: PointerProperty(type=bpy.types.Image, name="Plot", description="Conditional entropy over time")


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
        from ..gpu import select_backend
        from . import transfer, volume
        from .evaluation import run_inputs

        props = context.scene.viewsel_series
        # Checked before anything is made: bad settings leave the file as it was.
        settings, sphere, backend_name = run_inputs(getattr(context.scene, "viewsel", None))
        options = SeriesOptions.from_options(props, properties=True)
        with options_named_as_shown():
            options.check_values()
        obj, steps, undo, self.source = _series_object(context, props)
        try:
            changed = volume.changed_range_warning(obj, steps) if undo is None else None
            warnings = [changed] if changed else []
            backend, reason = select_backend(backend_name, log=warnings.append)
            tf = transfer.scene_transfer_function(obj, context.scene, steps)
            generator = timevarying.evaluate_series(steps, tf, sphere, backend, settings, options)
            generator = volume.noting_frame(generator, obj)
        except BaseException:
            if undo is not None:
                undo()
            raise
        super().__init__(generator, store_series_result, obj, warnings, reason)
        self.cleanup = undo


def _series_object(context, props):
    """(the sequence object, its steps, what removes it again or None, which series it is)."""
    from . import volume

    obj = context.active_object
    path = bpy.path.abspath(props.source) if props.source else ""
    if path and not (volume.is_sequence(obj) and _same_source(path, obj.get(volume.PROP_SOURCE))):
        undo = _ImportUndo(context)
        try:
            undo.obj, steps = volume.import_series(context, path, props.grid or None, written=undo.files)
        except BaseException:
            undo()  # the files written, should linking the object fail
            raise
        return undo.obj, steps, undo, f"the Series path {props.source!r}"
    if volume.is_sequence(obj):
        return obj, volume.sequence_steps(obj), None, f"the active volume sequence {obj.name!r}"
    raise ViewselError("select a volume sequence object, or set the Series path in the Time Series panel")


def _same_source(path: str, stored) -> bool:
    """Whether the Series path names the file or folder a sequence object was brought in from."""
    if not stored:
        return False

    def norm(p: str) -> str:
        return os.path.normcase(os.path.realpath(os.path.expanduser(str(p).rstrip("/\\") or str(p))))

    return norm(path) == norm(stored)


class _ImportUndo:
    """Removes an object brought in for a job (its data, material and written .vdb files) and restores the selection.

    It holds references, not names, so a rename during the run does not lose track; what is gone already
    (deleted by the user, or undone) is passed over.
    """

    def __init__(self, context):
        from .volume import Selection

        self.selection = Selection(context.view_layer)
        self.files: list = []
        self.made: list = []  # the object, then its data and materials

    @property
    def obj(self):
        return self.made[0] if self.made else None

    @obj.setter
    def obj(self, obj) -> None:
        self.made = [obj, obj.data, *(m for m in obj.data.materials if m is not None)]

    def __call__(self) -> None:
        self.selection.restore()  # first: see rollback.kept_on_error
        made, self.made = self.made, []
        _remove_made(made)
        for path in self.files:
            try:
                os.remove(path)
            except OSError:
                pass
        self.files = []


def _remove_made(made) -> None:
    """Remove an object, then its data and materials where nothing else uses them; each one already gone is skipped."""
    for block in made:
        try:
            if isinstance(block, bpy.types.Object):
                bpy.data.objects.remove(block)
            elif block.users == 0:
                (bpy.data.volumes if isinstance(block, bpy.types.Volume) else bpy.data.materials).remove(block)
        except ReferenceError:  # the user deleted it already, or an undo did
            pass


# ----------------------------------------------------------------------------- the stored result


def store_series_result(scene, obj, result) -> None:
    """Keep the result's JSON on the scene and show its plot (written as PNG in Blender's temp folder)."""
    from ..core.drawing import write_entropy_plot

    props = scene.viewsel_series
    # The plot first: when it cannot be written, the scene keeps its earlier result.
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
    props.result_json = result.to_json()
    props.result_object = obj


def stored_series_result(scene) -> Result:
    """The scene's last series Result (a fresh copy, free to change), or a clear error."""
    text = scene.viewsel_series.result_json
    if not text:
        raise ViewselError("no series scored yet: run Evaluate Series first")
    return _read(text)


def shown_series_result(scene) -> Result | None:
    """The scene's last series Result for drawing (None before a run): read once per stored JSON, not per redraw.

    The same object comes back until the JSON changes: read it, never change it.
    """
    text = scene.viewsel_series.result_json
    return _read_once(text) if text else None


def _read(text: str) -> Result:
    return Result.from_dict(json.loads(text))


_read_once = functools.lru_cache(maxsize=1)(_read)  # keyed by the JSON text: a new result is read anew


def series_result_object(scene):
    """The sequence object the last series Result scored, or a clear error when it has left the scene.

    NOTE: a deleted object leaves the pointer empty, and every stored series result has one: empty means gone.
    """
    obj = scene.viewsel_series.result_object
    if obj is None or scene.objects.get(obj.name) is None:
        raise ViewselError("the scored series is no longer in the scene: run Evaluate Series again")
    return obj


classes = (VIEWSEL_PG_series,)
