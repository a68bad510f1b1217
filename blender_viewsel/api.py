# SPDX-License-Identifier: GPL-3.0-or-later
"""The public Python API of blender_viewsel: what a script calls. Everything else in the package is private.

Scripts run in ``blender --background [scene.blend] --python script.py -- ARGS`` or with the bpy module
(``pip install bpy``) from plain Python. The same calls work on Blender 4.5 LTS to 5.3 (Python 3.11 and 3.13).

Scoring (no bpy needed)::

    from blender_viewsel import api      # an installed extension: bl_ext.user_default.blender_viewsel.api

    result = api.evaluate("tooth.nrrd", tf="0.3:0,0.6:0.8", settings=api.Settings(partitions=4), views=162)
    print(result.best, result.views[result.best].entropy)

The scene (bpy): ``build_scene`` makes a fresh scene of a scored file (volume, look, cameras, map, stills, a
tour or the series path, the .blend); the other scene calls work on the current scene, in steps, as the
panel's buttons do. Every call runs synchronously and returns plain values: a ``Result``, the objects it
made, the files it wrote. Every failure a user can cause raises ``ViewselError`` with a one-line message
naming the file or the option; the scene is then left as it was.

The ``bpy.ops.viewsel.*`` operators call these same functions; in background mode they run synchronously too.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .arguments import check_arguments
from .core.errors import ViewselError
from .core.result import Result
from .core.scoring import Aim, Camera
from .core.settings import (
    ExploreOptions,
    ReadingOptions,
    SeriesOptions,
    Settings,
    StillsOptions,
    TourOptions,
)
from .core.volume import VolumeData
from .runs.cluster import ClusterOptions

__all__ = [
    "ViewselError",
    "Result",
    "Settings",
    "SeriesOptions",
    "ReadingOptions",
    "ExploreOptions",
    "StillsOptions",
    "TourOptions",
    "ClusterOptions",
    "Camera",
    "Aim",
    "Sources",
    "find_sources",
    "read_volume",
    "evaluate",
    "evaluate_series",
    "evaluate_batch",
    "score",
    "build_scene",
    "import_volume",
    "import_series",
    "import_plan",
    "store_result",
    "evaluate_object",
    "make_cameras",
    "make_map",
    "render_stills",
    "make_tour",
    "key_path",
    "render_animation",
    "score_camera",
    "script_arguments",
    "run_script",
]

Log = Callable[[str], None]
Progress = Callable[[float, str], None]


def _quiet(message: str) -> None:
    """The default log: a script says what it wants to say."""


def script_arguments(argv: list[str] | None = None) -> list[str]:
    """A script's own arguments: those after ``--`` under Blender (``blender -b --python s.py -- ARGS``), else
    all after the script's name (``python s.py ARGS``)."""
    import sys

    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]


def run_script(main: Callable[[list[str]], int | None]) -> None:
    """Run ``main(script_arguments())`` and exit with the code it returns (None: 0); a ``ViewselError`` is
    printed as one ``error:`` line on stderr and exits 2. Blender exits with that code too."""
    import sys

    try:
        code = main(script_arguments())
    except ViewselError as error:
        print(f"error: {error}", file=sys.stderr)
        code = 2
    sys.exit(code or 0)


# ----------------------------------------------------------------------------- scoring: files and arrays


@dataclass(frozen=True)
class Sources:
    """The files of a run, found once (``find_sources``): one volume, or where each step of a time series lies.

    ``evaluate`` takes ``paths[0]`` of one volume, ``evaluate_series`` the Sources themselves (not listed again).
    ``note``: what a single numbered file read as a series stands for, said aloud (a folder, a pattern or
    several files are a series by the user's choice: None).
    """

    paths: tuple[str, ...]
    steps: tuple | None = None  # ``core.series.StepFile`` per step; None: one volume
    note: str | None = None

    @property
    def series(self) -> bool:
        return self.steps is not None

    @property
    def files(self) -> list[str]:
        """Every file the run reads: each step's, or the one volume's."""
        return [str(step.path) for step in self.steps] if self.series else list(self.paths)


def find_sources(paths, reading: ReadingOptions = ReadingOptions(), *, series: bool | None = None) -> Sources:
    """What ``paths`` name: several files, a folder, a numbered file among its siblings, a pattern, a 4D file or a
    NetCDF variable are a time series; one other file is one volume (and so is any file with ``reading.step``).

    ``series`` False: the one file given is one volume (a file that holds several steps needs ``reading.step``);
    True: a time series or an error; None: as the files say.
    """
    from .core import series as steps_of
    from .core.formats import count_steps, is_series_file

    listed = tuple(str(p) for p in paths) if isinstance(paths, (list, tuple)) else (str(paths),)
    if series is False:
        if len(listed) > 1:
            raise ViewselError(f"--no-series scores one file, and {len(listed)} were given")
        path = listed[0]
        if reading.step is None and is_series_file(path):
            raise ViewselError(
                "--no-series: the file holds a whole time series; pick one of its steps with --step", path
            )
        steps = count_steps(path) if reading.step is None else 1
        if steps > 1:
            raise ViewselError(f"--no-series: the file holds {steps} steps; pick one with --step", path)
        return Sources(listed)
    one = len(listed) == 1
    if series is None and one and (reading.step is not None or not steps_of.is_series(listed[0], grid=reading.grid)):
        return Sources(listed)
    note = steps_of.sequence_note(listed[0]) if one else None
    return Sources(listed, tuple(steps_of.series_files(list(listed))), note)


def read_volume(path, reading: ReadingOptions = ReadingOptions(), max_resolution: int | None = None) -> VolumeData:
    """One volume from a file or a folder store (OME-Zarr, TIFF slices): the volume itself, or one step
    (``reading.step``) of a 4D file or NetCDF variable. ``max_resolution``: where the format is read in chunks
    (all but .vdb and NetCDF), the copy downsampled to that longest axis as it is read, never the full volume."""
    check_arguments("read_volume", locals())
    from .core import series
    from .core.formats import is_series_file
    from .core.formats import read_one_volume as read_file

    reading.check_values()
    keywords = _read_keywords(reading)
    if reading.step is not None and is_series_file(path):
        steps = series.read_series(path, **keywords)
        if not 0 <= reading.step < len(steps):
            raise ViewselError(f"--step {reading.step} is out of range: the series has steps 0..{len(steps) - 1}", path)
        return steps[reading.step]
    return read_file(path, step=reading.step, max_resolution=max_resolution, **keywords)


def _read_keywords(reading: ReadingOptions) -> dict:
    return dict(grid=reading.grid, shape=reading.shape, dtype=reading.dtype, nan_as_zero=reading.nan_as_zero,
                channel=reading.channel, level=reading.level, crop=reading.crop)  # fmt: skip


def transfer_function(tf="ramp", tf_range=None):
    """A ``TransferFunction`` from a spec (``"V:A,V:A,..."`` over [0, 1] or a preset name), mapped over
    ``tf_range`` (LO, HI) or ``"LO,HI"`` (None: the volume's min and max); one already made is kept."""
    from .core.transfer_function import TransferFunction, parse_transfer_function, parse_value_range

    if isinstance(tf, TransferFunction):
        return tf
    value_range = parse_value_range(tf_range) if isinstance(tf_range, str) else tf_range
    return parse_transfer_function(tf, None if value_range is None else tuple(map(float, value_range)))


def view_sphere(views=None):
    """The views to score: None (the default sphere), a count (the nearest tessellation), a spec such as
    ``"icosahedron:2"``, a (V, 3) array of directions toward the camera, or a ``.npy`` file of one (a ``Path``:
    whatever its name)."""
    import numpy as np

    from .core.view_sphere import DEFAULT_SPHERE, ViewSphere, from_directions, load_directions, parse_sphere
    from .core.view_sphere import sphere_for_view_count as nearest

    if isinstance(views, ViewSphere):
        return views
    if views is None:
        return parse_sphere(DEFAULT_SPHERE)
    if isinstance(views, (int, np.integer)) and not isinstance(views, bool):
        return nearest(int(views))
    if isinstance(views, Path) or (isinstance(views, str) and views.lower().endswith(".npy")):
        return load_directions(str(views))
    if isinstance(views, str):
        return parse_sphere(views)
    return from_directions(np.asarray(views, dtype=np.float64))


def _volume(source, reading: ReadingOptions, max_resolution: int | None = None) -> VolumeData:
    """A file's volume, an array as a volume (unit spacing), or a ``VolumeData`` as it is."""
    import numpy as np

    if isinstance(source, VolumeData):
        return source
    if isinstance(source, np.ndarray):
        from .core.formats.common import finish_volume

        data, empty = finish_volume(source, "the array", reading.nan_as_zero, [])
        return VolumeData(empty=empty, data=data, spacing=(1.0, 1.0, 1.0), name="array", source="array")
    return read_volume(source, reading, max_resolution)


def _importance(importance, volume: VolumeData, reading: ReadingOptions):
    from .core.formats import read_importance

    if importance is None or isinstance(importance, VolumeData):
        return importance
    if not isinstance(importance, (str, os.PathLike)):  # an array on the volume's grid
        weights = _volume(importance, reading)
        if weights.shape != volume.shape or (weights.data < 0).any():
            raise ViewselError(f"importance must be an array of shape {volume.shape} with values >= 0")
        return weights
    return read_importance(importance, volume, **_read_keywords(reading))


def _backend(name: str, log: Log, perspective: bool = False):
    """The backend ``name`` asks for (one that sees in perspective where ``perspective``), its reason logged."""
    from .gpu import select_backend

    backend, reason = select_backend(name, perspective=perspective, log=log)
    log(f"backend: {reason}")
    return backend


def drain(generator, progress: Progress | None = None):
    """Run a pipeline generator to its end, telling ``progress(fraction, message)``; return its result."""
    while True:
        try:
            step = next(generator)
        except StopIteration as stop:
            return stop.value
        if progress is not None:
            progress(step.fraction, step.message)


def evaluate(
    volume,
    tf="ramp",
    *,
    tf_range=None,
    views=None,
    settings: Settings = Settings(),
    explore: ExploreOptions = ExploreOptions(),
    importance=None,
    reading: ReadingOptions = ReadingOptions(),
    backend: str = "auto",
    cluster=None,
    progress: Progress | None = None,
    log: Log = _quiet,
) -> Result:
    """Score every view of one volume; return the ``Result``.

    ``volume``: a file (``reading`` says how to read it, ``reading.step`` picks a step of a 4D file), a
    numpy array ``a[x, y, z]`` or a ``VolumeData``. ``tf``/``tf_range``: see ``transfer_function``; ``views``:
    see ``view_sphere``. ``importance``: None, a file, an array or a ``VolumeData`` on the same grid. ``backend``:
    auto, blender, moderngl or numpy. ``cluster``: a Dask scheduler (``"tcp://host:8786"``, ``"local:N"``)
    or ``ClusterOptions``, whose workers read the file and share the sweeps (a file only).
    ``progress(fraction, message)`` is told as the work goes; ``log(message)`` gets the backend chosen
    and other remarks.
    """
    check_arguments("evaluate", locals())
    explore.check_values()
    tf, sphere = transfer_function(tf, tf_range), view_sphere(views)
    if cluster:
        return _evaluate_on_cluster(volume, tf, sphere, settings, explore, importance, reading, backend, cluster,
                                    progress, log)  # fmt: skip
    from .core.pipeline import evaluate as pipeline_evaluate
    from .core.preparation import size_note

    settings.check(sphere.count)
    if backend in ("auto", "numpy"):  # numba's start on a thread of its own, beside the reading and preparing
        from .gpu.numpy_backend import load_kernels_in_background

        load_kernels_in_background()
    data = _volume(volume, reading, settings.max_resolution)
    weights = _importance(importance, data, reading)
    if (note := size_note(data.shape, settings)) is not None:
        log(f"note: {note}")
    run = pipeline_evaluate(data, tf, sphere, _backend(backend, log, explore.perspective), settings, weights, explore)
    return drain(run, progress)


def _evaluate_on_cluster(volume, tf, sphere, settings, explore, importance, reading, backend, cluster,
                         progress, log) -> Result:  # fmt: skip
    """One volume on the cluster: its workers read it (``read_volume``, as here) and its importance themselves."""
    from .core.formats import read_importance
    from .runs import cluster as on_cluster

    _one_local_volume(explore, "on a cluster")
    if not isinstance(volume, (str, Path)) or not isinstance(importance, (str, Path, type(None))):
        raise ViewselError("on a cluster the workers read the volume (and its importance) themselves: give files")
    read = functools.partial(read_volume, volume, reading, settings.max_resolution)
    weigh = functools.partial(read_importance, importance, **_read_keywords(reading)) if importance else None
    with _connected(cluster, backend, log) as connection:
        result = drain(on_cluster.evaluate_volume(connection, read, tf, sphere, settings, backend, weigh), progress)
    return _with_starting_points(result, explore)


def _one_local_volume(explore: ExploreOptions, where: str) -> None:
    """Perspective projection and refinement score one volume on this machine: refused ``where`` they cannot."""
    from .core.options import OPTION_MARK, OptionError

    if explore.perspective or explore.refine:
        name, what = ("projection", f"{OPTION_MARK} perspective") if explore.perspective else ("refine", OPTION_MARK)
        raise OptionError(ExploreOptions.described_option(name),
                          f"{what} scores one volume on this machine; it is not available {where}")  # fmt: skip


def _with_starting_points(result: Result, explore: ExploreOptions) -> Result:
    """``result`` with the starting points ``explore`` asks for, for the runs that do not add them themselves."""
    from .core.refine import starting_points

    if explore.starting_points and result.starting_points is None:
        result.starting_points = starting_points(result, explore.starting_points)
    return result


def _connected(cluster, backend: str, log: Log):
    """The Dask cluster ``cluster`` names (a scheduler address, or ``ClusterOptions``); None: no cluster."""
    from .runs.cluster import connected

    if not cluster:
        return contextlib.nullcontext()
    options = cluster if isinstance(cluster, ClusterOptions) else ClusterOptions(scheduler=cluster)
    _check_online_access(options.scheduler)
    return connected(options, backend, log)


def _check_online_access(scheduler: str) -> None:
    """Inside Blender (bpy loaded), reach a scheduler on another machine only where Blender's online access is
    on (``bpy.app.online_access``), as the extension rules ask; ``ViewselError`` otherwise, before any
    connection. ``local:N`` and the loopback are this machine; plain Python has no such switch."""
    import sys

    bpy = sys.modules.get("bpy")
    if bpy is None or _on_this_machine(scheduler) or bpy.app.online_access:
        return
    raise ViewselError(
        f"not connecting to the Dask scheduler at {scheduler}: Blender's online access is off. Turn on Allow "
        "Online Access in Preferences > System > Network (a script: bpy.context.preferences.system."
        "use_online_access = True; or start Blender with --online-mode), or run the workers here: local:N"
    )


def _on_this_machine(scheduler: str) -> bool:
    """``local:N``, or an address on the loopback (127.0.0.0/8, ::1, localhost): no network is used."""
    import ipaddress
    from urllib.parse import urlsplit

    if scheduler == "local" or scheduler.startswith(("local:", "inproc://")):
        return True
    try:
        host = urlsplit(scheduler if "://" in scheduler else f"tcp://{scheduler}").hostname or ""
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name, or no address at all: Dask says what is wrong with it once allowed
        return False


def evaluate_series(
    sources,
    tf="ramp",
    *,
    tf_range=None,
    views=None,
    settings: Settings = Settings(),
    series: SeriesOptions = SeriesOptions(),
    explore: ExploreOptions = ExploreOptions(),
    reading: ReadingOptions = ReadingOptions(),
    backend: str = "auto",
    cluster=None,
    progress: Progress | None = None,
    log: Log = _quiet,
) -> Result:
    """Score a time series with the conditional entropy over its steps; the Result's ``series`` holds each
    step's entropy and the camera path (``key_path`` keys it in a scene).

    ``sources``: the step files in order, one folder of them, a numbered file (its numbered siblings come
    along), a 4D file or a NetCDF file, a list of ``VolumeData`` steps (or arrays) on one grid, or the ``Sources`` of
    ``find_sources`` (a numbered file's note is logged first and kept first in the Result's notes).
    ``explore``: its starting points (a series is seen orthographic, from the samples only).
    """
    check_arguments("evaluate_series", locals())
    from .core import series as steps_of
    from .core.formats import ReadOptions
    from .core.timevarying import evaluate_series as timevarying_evaluate
    from .runs import cluster as on_cluster

    tf, sphere = transfer_function(tf, tf_range), view_sphere(views)
    settings.check(sphere.count, series=True)
    series.check_values()
    explore.check_values()
    _one_local_volume(explore, "for a time series")
    found = sources if isinstance(sources, Sources) else None
    if found is not None and found.note:
        log(f"note: {found.note}")
    listed = list(sources) if isinstance(sources, (list, tuple)) else [sources]
    if found is None:
        listed = [s if isinstance(s, (str, os.PathLike, VolumeData)) else _volume(s, reading) for s in listed]  # arrays
    given = found is None and listed and all(isinstance(s, VolumeData) for s in listed)
    files = None if given else list(found.steps) if found is not None else steps_of.series_files(listed)
    if cluster:
        if files is None:
            raise ViewselError("on a cluster the workers read the steps themselves: give files")
        where = on_cluster.step_sources(files, **_read_keywords(reading), max_resolution=settings.max_resolution)
        with _connected(cluster, backend, log) as connection:
            run = on_cluster.evaluate_series(connection, where, tf, sphere, settings, series, backend)
            result = drain(run, progress)
    else:
        keywords = _read_keywords(reading)
        crop = keywords.pop("crop")  # in the full steps' voxels: they are read whole, then cut
        options = ReadOptions(**keywords, max_resolution=None if crop else settings.max_resolution)
        volumes = steps_of.check_steps(listed) if files is None else steps_of.read_steps(files, options, crop)
        result = drain(timevarying_evaluate(volumes, tf, sphere, _backend(backend, log), settings, series), progress)
    if found is not None and found.note:
        result.notes.insert(0, found.note)
    return _with_starting_points(result, explore)


def evaluate_batch(
    folder,
    out,
    tf="ramp",
    *,
    tf_range=None,
    views=None,
    settings: Settings = Settings(),
    reading: ReadingOptions = ReadingOptions(),
    backend: str = "auto",
    cluster=None,
    timings: bool = True,
    progress: Progress | None = None,
    log: Log = _quiet,
) -> list:
    """Score every volume file of ``folder``, each on its own (a failed one is told and skipped): a Result JSON
    per volume and ``summary.tsv`` in the folder ``out``. Returns a ``BatchEntry`` per file: ``source``,
    ``json``, and ``result`` (None when it failed) or ``error`` (its one-line message)."""
    check_arguments("evaluate_batch", locals())
    from dataclasses import asdict

    from .core.paths import check_output
    from .runs import batch

    tf, sphere = transfer_function(tf, tf_range), view_sphere(views)
    settings.check(sphere.count)
    reading.check_values()
    files = batch.batch_files(folder)
    check_output(str(out), "--out", files, folder=True)
    with _connected(cluster, backend, log) as connection:
        reading_keywords = asdict(reading) | {"max_resolution": settings.max_resolution}
        run = batch.evaluate_batch(files, str(out), tf, sphere, settings, reading_keywords, backend, connection,
                                   timings, log)  # fmt: skip
        return drain(run, progress)


def score(
    volume,
    view,
    tf="ramp",
    *,
    tf_range=None,
    against=None,
    settings: Settings = Settings(),
    explore: ExploreOptions = ExploreOptions(),
    importance=None,
    reading: ReadingOptions = ReadingOptions(),
    backend: str = "auto",
    log: Log = _quiet,
):
    """Score one view of a volume: (``ViewScore``, ``Comparison`` with ``against``'s sampled views or None).

    ``view``: a direction toward the camera (X, Y, Z; seen as ``explore.projection`` says), a ``Camera``
    (perspective) or an ``Aim`` (a camera's position, looking at the volume's centre unless told), in the
    volume's object space. ``against``: a Result of this
    volume, or its JSON file, evaluated with the same settings (else a ViewselError says which differ).
    """
    check_arguments("score", locals())
    from .core import scoring
    from .core.progress import run

    explore.check_values()
    against_file = None if against is None or isinstance(against, Result) else str(against)
    if against_file is not None:
        against = Result.read(against_file)
    tf = transfer_function(tf, tf_range)
    data = _volume(volume, reading)
    weights = _importance(importance, data, reading)
    preparing = scoring.ViewScorer.prepare(data, tf, settings, _backend(backend, log, True), weights, explore)
    with run(preparing) as scorer:
        if against is not None and (differences := scorer.setting_differences(against)):
            raise ViewselError(f"evaluated with other settings: {'; '.join(differences)}", against_file)
        if isinstance(view, scoring.Aim):  # aimed at the volume's centre, known only now
            view = view.camera(scorer.original.center)
        scored = scorer.score(view)
        return scored, None if against is None else scorer.place(view, scored, against)


# ----------------------------------------------------------------------------- the scene (bpy)


def build_scene(
    result: Result,
    sources,
    *,
    tf: str | None = None,
    reading: ReadingOptions = ReadingOptions(),
    blend=None,
    render=None,
    sphere_map=None,
    stills: StillsOptions = StillsOptions(),
    look: str | None = None,
    tour: TourOptions | None = None,
    render_tour=None,
    unit: str = "auto",
    interpolation: str = "linear",
    log: Log = _quiet,
):
    """A fresh scene of the file(s) ``result`` scored; returns what it made: a ``Built`` with ``volume`` (the
        object), ``cameras`` (best first), ``path_camera`` and ``tour_camera`` (or None), and the files written:
        ``stills``, ``contact_sheet``, ``map``, ``tour_render``, ``blend`` (None or empty when not asked for).

        The volume with ``look`` (None: the default) and ``tf`` on its ramp (None: the transfer function ``result``
    was scored with), a camera per region framing what the transfer function keeps, the view-sphere map, the
    series path (a series' result), a ``tour`` (None: none), stills of the cameras into the folder ``render``
    with ``contact_sheet.png`` beside that folder, the map as the PNG ``sphere_map``, the tour rendered to
    ``render_tour`` (a video file, or a folder of frames when it ends in ``/``), all saved to ``blend`` with the
    stills' render settings. The scene is in metres: ``unit`` is the length unit of the file's spacing ("auto":
    the file's own, millimetres where it gives none); ``interpolation`` "cubic" smooths thick slices. It
    replaces the current file, as File > New does: save first.
    """
    check_arguments("build_scene", locals())
    from .scene import headless

    listed = (sources,) if isinstance(sources, (str, Path)) else tuple(sources)
    inputs = headless.SceneInputs(
        sources=tuple(str(s) for s in listed), reading=reading, transfer_function=tf,
        blend=_text(blend), render=_text(render), map=_text(sphere_map), stills=stills,
        look=look or headless.DEFAULT_LOOK, tour=tour, render_tour=_text(render_tour), unit=unit,
        interpolation=interpolation,
    )  # fmt: skip
    _register()
    return headless.build_scene(inputs, result, log)


def _text(path) -> str | None:
    """A path as the scene builder takes it; a ``str``'s trailing ``/`` (a folder of frames) is kept."""
    return None if path is None else path if isinstance(path, str) else str(path)


def _register() -> None:
    """The add-on registered for the scene calls (``Scene.viewsel``), once, unless it already is (the extension
    enabled in Blender, or a script that registered it); unregistered again when Python exits.

    NOTE: the bpy 4.5 module crashes at exit when classes of an add-on are still registered then.
    """
    import atexit

    import bpy

    from .addon import register, unregister

    if not hasattr(bpy.types.Scene, "viewsel"):
        register()
        atexit.register(unregister)  # before bpy's own exit: atexit runs the last registered first


def _in_scene(call):
    """A scene call: the add-on registered for it, and on failure the file as it was (what the call made removed,
    the selection put back: ``scene.rollback.kept_on_error``, as the operators do)."""

    @functools.wraps(call)
    def wrapper(*args, **kwargs):
        import bpy

        from .scene.rollback import kept_on_error

        _register()
        with kept_on_error(bpy.context):
            return call(*args, **kwargs)

    return wrapper


def _scene(scene):
    import bpy

    return scene or bpy.context.scene


@_in_scene
def import_volume(path, *, reading: ReadingOptions = ReadingOptions(), max_resolution: int | None = None):
    """Import a volume file or folder store (OME-Zarr, TIFF slices; a file picked inside one stands for it) into
    the current scene as an OpenVDB volume object with the add-on's material (a ramp over the file's value
    range); it becomes the active object. Returns the object. ``max_resolution``: the copy written is downsampled
    to that longest axis as it is read (a block mean; an OME-Zarr's coarsest level at least that large).

    The .vdb is written beside the saved .blend (or in the add-on's folder while the file is unsaved).
    """
    import bpy

    from .scene import volume

    reading.check_values()
    return volume.import_volume(bpy.context, str(path), step=reading.step, max_resolution=max_resolution,
                                **_read_keywords(reading))  # fmt: skip


def import_plan(path, *, reading: ReadingOptions = ReadingOptions(), max_resolution: int | None = None) -> str | None:
    """What ``import_volume`` would read and write, from the headers alone (its size, level, and the copy
    written), or None for a format that is read whole to find out (.vdb, NetCDF)."""
    from .core.formats import read_plan, store_root
    from .core.paths import user_path

    return read_plan(store_root(user_path(path)), step=reading.step, max_resolution=max_resolution,
                     **_read_keywords(reading))  # fmt: skip


@_in_scene
def import_series(sources, *, reading: ReadingOptions = ReadingOptions()):
    """Import a time series (as ``evaluate_series`` takes it) as one volume sequence object; returns it."""
    import bpy

    from .scene import volume

    reading.check_values()
    listed = [str(s) for s in sources] if isinstance(sources, (list, tuple)) else [str(sources)]
    obj, _ = volume.import_series(bpy.context, listed if len(listed) > 1 else listed[0], **_read_keywords(reading))
    return obj


@_in_scene
def evaluate_object(obj=None, *, progress: Progress | None = None) -> Result:
    """Score a volume object (the active one unless given; any whose grids come from .vdb files) with the
    transfer function its material renders (``scene.viewsel.tf_override``, when set, instead) and the current
    scene's settings (``scene.viewsel``, as the panel shows them: set them first to change them); store the
    Result on that scene, where the other scene calls find it, and return it."""
    import bpy

    from .scene.evaluation import EvaluationJob

    job = EvaluationJob(bpy.context, obj)
    job.run(progress)
    job.store(bpy.context.scene)
    return job.result


@_in_scene
def store_result(result: Result, obj, scene=None) -> None:
    """Keep ``result`` (of the file ``obj`` shows, from ``evaluate``) on the scene, as ``evaluate_object`` does."""
    from .scene import stored

    stored.store_result(_scene(scene), obj, result)


def _result_and_volume(scene):
    from .scene import stored

    return stored.result_and_volume(scene)


@_in_scene
def make_cameras(scene=None) -> list:
    """A camera at each region's representative view of the scene's stored Result, best first, in the
    "Viewpoints" collection (replacing the ones made before); returns them."""
    from .scene import cameras

    scene = _scene(scene)
    result, obj = _result_and_volume(scene)
    return cameras.create_cameras(scene, obj, result)


@_in_scene
def make_map(scene=None, png=None, by: str = "entropy"):
    """The view-sphere map of the stored Result around its volume (coloured ``by`` "entropy" or "region"),
    its representatives marked; also written as a PNG to ``png`` when given. Returns the map object."""
    from .scene import sphere_map

    scene = _scene(scene)
    result, obj = _result_and_volume(scene)
    made = sphere_map.create_map(scene, obj, result, by)
    if png is not None:
        sphere_map.write_png(result, png, by)
    return made


@_in_scene
def render_stills(folder, *, scene=None, stills: StillsOptions = StillsOptions(), contact_sheet=None) -> list[Path]:
    """Render every viewpoint camera to a PNG in ``folder``, and a contact sheet labelled by rank, entropy and
    region (``contact_sheet``: its path; None: ``contact_sheet.png`` in ``folder``). Returns the stills."""
    from .scene import stills as rendering

    folder = Path(folder).expanduser().resolve()
    written, _ = rendering.render_stills_with_sheet(_scene(scene), folder, stills, contact_sheet, log=_quiet)
    return [Path(path) for path, _ in written]


@_in_scene
def make_tour(scene=None, options: TourOptions = TourOptions()):
    """Key a tour through the stored Result's representative views (``options``: hold, speed, loop); it becomes
    the scene's camera and sets the frame range. Returns the tour camera."""
    from .scene import tour

    scene = _scene(scene)
    result, obj = _result_and_volume(scene)
    _, camera, _ = tour.create_tour(result, obj, scene, options)
    return camera


@_in_scene
def key_path(result: Result, obj=None, *, scene=None, frames_per_step: int = 1):
    """Key a series Result's camera path for the volume sequence ``obj`` (None: the volume's space at the
    origin); it becomes the scene's camera and sets the frame range. Returns the path camera."""
    from .scene import camera_path

    _, camera = camera_path.create_camera_path(result, obj, _scene(scene), frames_per_step)
    return camera


@_in_scene
def render_animation(camera, target, *, scene=None, stills: StillsOptions = StillsOptions()) -> Path:
    """Render a tour or path camera (``make_tour``, ``key_path``) over its keyed frames: to a video (``target``
    a file: H.264 in MPEG-4) or PNG frames ``frame_0001.png``... (``target`` a folder ending in ``/``)."""
    from .scene import animation

    return animation.render_animation(_scene(scene), target, camera, stills, log=_quiet)


@_in_scene
def score_camera(camera=None, *, scene=None):
    """Score what ``camera`` (None: the scene's camera) sees of the scored volume; with the stored Result of that
    volume, where it stands among the sampled views. Returns a ``Scored``: ``text`` (one line, as the panel
    says it), ``stale`` (the settings changed since the Result), ``score`` and ``comparison`` (or None)."""
    from .scene import explore

    scene = _scene(scene)
    return explore.score_view(scene, explore.Looking(camera=camera))
