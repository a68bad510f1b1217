# SPDX-License-Identifier: GPL-3.0-or-later
"""Exploring from the panel: score the view being looked at, live; refine the representatives; starting points.

The scene side of ``core.scoring`` and ``core.refine``. A score reads the 3D viewport (its view matrix,
perspective or orthographic, and lens) or, when it looks through the camera or there is no viewport, the
scene's camera. The volume prepared for scoring is kept between scores (``scorer_for``): scoring again
costs one sweep, and it is prepared again only when the volume, its transfer function or the panel's
settings change. A score of a volume whose stored result was evaluated otherwise says it is stale.

NOTE: no ``from __future__ import annotations``: bpy reads the property annotations at class creation.
"""

import time
import traceback
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    StringProperty,
)

from ..core import framing, refine, scoring
from ..core.errors import USER_ERRORS, ViewselError, user_error
from ..core.result import ViewRecord
from ..core.settings import ExploreOptions
from . import cameras, evaluation, stored, transfer, volume
from .evaluation import Job
from .properties import OnEveryScene, panel_options, with_options

STARTS = "Starting Points"  # the collection of the starting points' cameras
PROP_START = "viewsel_start"  # on such a camera: its view
PROP_STARTS_SCENE = "viewsel_starts_scene"  # on that collection: the scene it belongs to
PROP_GAIN = "viewsel_refined_gain"  # on a refined representative's camera: bits over its sample
LIVE_TICK = 0.25  # seconds between looks at the view in Live mode
LIVE_SETTLE = 0.4  # seconds the view stays still before Live scores it
LIVE_POLL = 0.02  # seconds between looks at a Live score in flight


def _on_active_start(self, context):
    # Clicking a starting point looks through it.
    from . import viewport

    if 0 <= self.active_start < len(self.starting_points):
        viewport.look_through(context, self.starting_points[self.active_start].view)


class ViewselStartingPoint(bpy.types.PropertyGroup):
    """One of the most unstable views, as the panel lists it."""

    __slots__ = ()
    view: IntProperty(name="View", description="Index of the view on the view sphere")
    instability: FloatProperty(name="Instability", description="Largest JS distance to a neighbour", precision=4)
    direction: FloatVectorProperty(name="Direction", size=3, description="Object-space direction toward the camera")


@with_options(*panel_options(ExploreOptions))
class ViewselExplore(OnEveryScene, bpy.types.PropertyGroup):
    """The Explore panel's state (``Scene.viewsel_explore``): its options, the last score, the starting points."""

    __slots__ = ()
    scene_attribute = "viewsel_explore"
    score_text: StringProperty(name="Score", description="The last score of the view being looked at")
    score_stale: BoolProperty(name="Stale", description="The stored result was evaluated with other settings")
    refine_target: EnumProperty(
        name="Refine",
        items=(
            ("REPRESENTATIVES", "Representatives", "Each region's representative, moving its camera"),
            ("VIEW", "Current View", "The view being looked at, turning the viewport"),
        ),
        default="REPRESENTATIVES",
    )
    starting_points: CollectionProperty(type=ViewselStartingPoint)
    active_start: IntProperty(name="Active Starting Point", default=-1, update=_on_active_start)

    @classmethod
    def register(cls):
        super().register()
        if not bpy.app.timers.is_registered(live_tick):
            bpy.app.timers.register(live_tick, first_interval=LIVE_TICK, persistent=True)
        if prepare_after_load not in bpy.app.handlers.load_post:
            bpy.app.handlers.load_post.append(prepare_after_load)

    @classmethod
    def unregister(cls):
        if prepare_after_load in bpy.app.handlers.load_post:
            bpy.app.handlers.load_post.remove(prepare_after_load)
        if bpy.app.timers.is_registered(live_tick):
            bpy.app.timers.unregister(live_tick)
        LIVE.forget()
        release_scorer()
        super().unregister()


# ----------------------------------------------------------------------------- the volume, prepared once

_HELD: dict = {}  # "key" -> what the scorer depends on, "scorer" -> a Future of the ViewScorer, "cpu" -> on numpy
_WORKER: list = []  # the one thread Explore's CPU work runs on, made on first use


def worker() -> ThreadPoolExecutor:
    """The thread that prepares the volume for scoring and runs Live's scores on the CPU backend (whose kernels
    let go of Python's lock: Blender's main thread goes on drawing)."""
    if not _WORKER:
        _WORKER.append(ThreadPoolExecutor(1, thread_name_prefix="viewsel explore"))
    return _WORKER[0]


def release_scorer() -> None:
    scorer = _HELD.pop("scorer", None)
    _HELD.clear()
    if scorer is not None:
        scorer.add_done_callback(_close_scorer)  # now, or once the worker has finished preparing it


def _close_scorer(future: Future) -> None:
    if not future.cancelled() and future.exception() is None:
        future.result().close()


def scored_object(scene, view_layer=None):
    """The volume to score: the stored result's while it is in the scene, else the active volume object."""
    obj = scene.viewsel.result_object
    if obj is not None and scene.objects.get(obj.name) is not None:
        return obj
    active = (view_layer or bpy.context.view_layer).objects.active
    if active is None or active.type != "VOLUME":
        raise ViewselError("select a volume object first (ViewSel > Import Volume makes one)")
    return active


def stored_result_of(scene, obj):
    """The stored result when it scored ``obj``, else None."""
    props = scene.viewsel
    return stored.stored_result(scene) if props.result_json and props.result_object == obj else None


def scorer_for(scene, obj, explore: ExploreOptions = ExploreOptions()) -> scoring.ViewScorer:
    """A scorer of ``obj`` with the panel's settings, prepared again only when what it depends on changed."""
    prepared = prepared_scorer(scene, obj, explore)
    try:
        return prepared.result()
    except BaseException:
        if _HELD.get("scorer") is prepared:  # tried again next time (the file may have been put back)
            release_scorer()
        raise


def prepared_scorer(scene, obj, explore: ExploreOptions = ExploreOptions(), ahead: bool = False) -> Future | None:
    """``scorer_for`` as a Future: the volume is read here (its grid in the object's scoring frame asks Blender), and
    prepared on the worker thread on the numpy backend, here and now on a GPU backend (its context is this
    thread's). ``ahead``: only on the worker (None, and nothing done, where it would be here)."""
    from ..core.formats import read_importance
    from ..core.progress import run
    from ..gpu import NumpyBackend, select_backend

    props = scene.viewsel
    tf = transfer.scene_transfer_function(obj, scene)
    settings, _, backend_name = evaluation.run_inputs(props)
    path = volume.vdb_path(obj)
    key = (obj.name, path, _stamp(path), tf.points, tf.value_range, settings, props.importance_path,
           props.importance_mode, backend_name, explore)  # fmt: skip
    if _HELD.get("key") == key:
        return _HELD["scorer"]
    release_scorer()
    backend, _ = select_backend(backend_name, perspective=True, log=lambda message: None)
    cpu = isinstance(backend, NumpyBackend)
    if ahead and not cpu:
        backend.close()
        return None
    data = volume.read_object_volume(obj)  # here: the object's grid in its scoring frame asks Blender
    importance = read_importance(bpy.path.abspath(props.importance_path), data) if props.importance_path else None

    def prepare() -> scoring.ViewScorer:
        return run(scoring.ViewScorer.prepare(data, tf, settings, backend, importance, explore))

    prepared = worker().submit(prepare) if cpu else _done(prepare)
    _HELD.update(key=key, scorer=prepared, cpu=cpu)
    return prepared


def _done(work) -> Future:
    """A Future of ``work()``, run here and now."""
    future = Future()
    try:
        future.set_result(work())
    except BaseException as error:  # noqa: BLE001 - raised where the result is asked for
        future.set_exception(error)
    return future


_TRIED: dict = {}  # "result" -> the stored result last prepared ahead (or tried)


@bpy.app.handlers.persistent
def prepare_after_load(*args) -> None:
    """A file opened: prepare its volume for scoring ahead (``prepare_ahead``)."""
    _TRIED.clear()
    prepare_ahead(bpy.context.scene)


def prepare_ahead(scene) -> None:
    """Prepare the volume of the scene's stored result (or, with Live on, the one Score View would score) on the
    worker thread, once a result, so that the first score finds it ready: when a file opens, and when Live's timer
    finds a new result (Evaluate Views). Nothing on a GPU backend, or when it cannot be read now (said when the
    user scores)."""
    if scene is None or not (scene.viewsel.result_json or scene.viewsel_explore.live):
        return
    stamp = hash(scene.viewsel.result_json)
    if _TRIED.get("result") == stamp:
        return
    _TRIED["result"] = stamp
    try:
        prepared_scorer(scene, scored_object(scene), ahead=True)
    except USER_ERRORS:
        release_scorer()


def _stamp(path: str):
    import os

    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


# ----------------------------------------------------------------------------- what is being looked at


@dataclass(frozen=True)
class Looking:
    """Where the view comes from: a 3D viewport's space, its region_3d and window region (all None: ``camera``,
    None for the scene's camera)."""

    space: object = None
    region: object = None
    window: object = None
    camera: object = None

    @property
    def through_camera(self) -> bool:
        return self.region is None or self.region.view_perspective == "CAMERA"


def looking(context) -> Looking:
    """The 3D viewport of ``context`` (the sidebar's own); without one (a script, background mode) the scene's
    camera, or the screen's first viewport when there is no camera."""
    from .viewport import screen_views

    space = getattr(context, "space_data", None)
    if space is not None and getattr(space, "type", "") == "VIEW_3D":
        window = next((r for r in context.area.regions if r.type == "WINDOW"), None)
        return Looking(space, space.region_3d, window)
    views = screen_views(context)
    return Looking(*views[0]) if views and context.scene.camera is None else Looking()


def seen_view(scene, obj, where: Looking):
    """(what the scorer takes for the view, a name for it): a ``scoring.Camera``, or a direction (orthographic)."""
    matrix = volume.scoring_matrix(obj)
    if where.through_camera:
        camera = where.camera or scene.camera
        if camera is None or camera.type != "CAMERA":
            why = "there is no 3D viewport here and the scene has no camera" if camera is None else "not a camera"
            raise ViewselError(f"no view to score: {why}" + (f" ({camera.name!r})" if camera is not None else ""))
        pose = np.array(camera.matrix_world)
        if camera.data.type == "ORTHO":
            return _object_direction(matrix, pose), f"camera {camera.name!r} (orthographic)"
        fov = cameras.field_of_view(camera.data, scene)
        return scoring.Camera.from_pose(pose, matrix, fov, cameras.render_aspect(scene)), f"camera {camera.name!r}"
    pose = viewport_pose(where.region)
    if where.region.view_perspective == "ORTHO":
        return _object_direction(matrix, pose), "the viewport (orthographic)"
    width, height = where.window.width, where.window.height
    aspect = width / height if min(width, height) > 0 else 1.0
    fov = framing.viewport_field_of_view(where.space.lens, aspect)
    return scoring.Camera.from_pose(pose, matrix, fov, aspect), "the viewport"


def viewport_pose(region) -> np.ndarray:
    """A viewport's camera to world (4x4), from its view location, rotation and distance.

    NOTE: not ``view_matrix``, which Blender brings up to date only when it draws the viewport: these three
    are current as soon as the view moves (and in background mode, where nothing draws).
    """
    rotation = framing.rotation_matrix(tuple(region.view_rotation))
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(region.view_location, dtype=np.float64) + rotation[:, 2] * region.view_distance
    return pose


def _object_direction(object_matrix, pose) -> np.ndarray:
    """The object-space direction toward an orthographic view's camera: its +Z (it looks down -Z)."""
    return framing.PlacedVolume.of(np.zeros(3), np.ones(3), object_matrix).object_direction(pose[:3, 2])


@dataclass(frozen=True)
class Scored:
    """A score as the panel shows it: ``text``, whether it is ``stale``, and its parts."""

    text: str
    stale: bool
    score: scoring.ViewScore
    comparison: scoring.Comparison | None


def score_view(scene, where: Looking, view_layer=None, distance: bool = True) -> Scored:
    """Score what is being looked at; against the stored result when it scored this volume (``distance``: with
    the JS to the nearest sample, one sweep more)."""
    work, _ = score_job(scene, where, view_layer, distance)
    return work()


def score_job(scene, where: Looking, view_layer=None, distance: bool = True):
    """``score_view`` in two: what it needs from Blender, read here (the main thread), and (the work, a function of
    no arguments returning the ``Scored``; whether the work may run off the main thread)."""
    obj = scored_object(scene, view_layer)
    result = stored_result_of(scene, obj)
    prepared = prepared_scorer(scene, obj)
    # A camera a script placed a moment ago has its matrix_world once the view layer is updated (cheap when current).
    (view_layer or bpy.context.view_layer).update()
    view, what = seen_view(scene, obj, where)

    def work() -> Scored:
        try:
            scorer = prepared.result()
        except BaseException:
            if _HELD.get("scorer") is prepared:
                _HELD.clear()  # NOTE: not release_scorer(): this may run off the main thread; nothing to close
            raise
        return scored_view(scorer, view, what, result, distance)

    return work, _HELD.get("cpu", False)


def scored_view(scorer, view, what: str, result, distance: bool) -> Scored:
    """The ``Scored`` of ``view`` (``what``: its name) on ``scorer``, against ``result`` (None: no comparison)."""
    score = scorer.score(view)
    if result is None:
        return Scored(f"{scoring.describe(score)} ({what}; Evaluate Views to compare)", False, score, None)
    comparison = scorer.place(view, score, result, distance)
    text = scoring.describe(score, comparison)
    differences = scorer.setting_differences(result)
    if differences:
        text += f" - stale: {', '.join(d.split(' (')[0] for d in differences)} changed since Evaluate Views"
    return Scored(text, bool(differences), score, comparison)


def show_score(scene, scored: Scored) -> None:
    props = scene.viewsel_explore
    props.score_text = scored.text
    props.score_stale = scored.stale


# ----------------------------------------------------------------------------- Live


class LiveScore:
    """Live mode: each tick compares the view with the last tick's, and scores it once it has stayed still.

    On the CPU backend the score runs on the worker thread and its result is shown from a timer (``timers``:
    ``bpy.app.timers``, or a stand-in); a view that moves meanwhile cancels it (a score that has begun runs to its
    end, a fraction of a second, and is dropped). On a GPU backend it runs in the tick.
    """

    def __init__(self, timers=None):
        self.timers = timers
        self.flight: Future | None = None  # the score in flight
        self.flight_scene = None  # its scene's name
        self._poll = self.poll  # NOTE: one bound method, so that the timers know it again
        self.forget()

    def forget(self) -> None:
        self.seen = None  # the view's signature at the last tick
        self.moved = 0.0  # when it last changed
        self.done = None  # the signature last scored
        self.cancel()

    def cancel(self) -> None:
        """Drop the score in flight, if any."""
        if self.flight is not None:
            self.flight.cancel()
        self.flight = None

    def tick(self, scene, where: Looking, now: float, view_layer=None) -> bool:
        """One look at the view (cheap when nothing changed); True when it scored it, or began to."""
        signature = _signature(scene, where)
        if signature != self.seen:
            self.seen, self.moved = signature, now
            self.cancel()  # a score of a view no longer looked at
            return False
        if signature == self.done or now - self.moved < LIVE_SETTLE or self.flight is not None:
            return False
        self.done = signature
        try:
            work, cpu = score_job(scene, where, view_layer, distance=False)
        except USER_ERRORS as error:
            show_error(scene, error)
            return True
        if not cpu:
            _show_outcome(scene, _done(work))
            return True
        self.flight, self.flight_scene = worker().submit(work), scene.name
        timers = self.timers or bpy.app.timers
        if not timers.is_registered(self._poll):
            timers.register(self._poll, first_interval=LIVE_POLL)
        return True

    def poll(self) -> float | None:
        """The timer of a score in flight: shows it once done (None: the timer ends), else looks again soon."""
        flight = self.flight
        if flight is None:
            return None
        if not flight.done():
            return LIVE_POLL
        self.flight = None
        scene = bpy.data.scenes.get(self.flight_scene)
        try:
            if scene is not None:
                _show_outcome(scene, flight)
                redraw_viewports()
        except Exception:  # noqa: BLE001 - as in ``live_tick``
            traceback.print_exc()
        return None


def _show_outcome(scene, outcome: Future) -> None:
    """Show a finished score, or the user error it ended in."""
    try:
        show_score(scene, outcome.result())
    except USER_ERRORS as error:
        show_error(scene, error)


def show_error(scene, error) -> None:
    scene.viewsel_explore.score_text = str(user_error(error))
    scene.viewsel_explore.score_stale = False


def redraw_viewports() -> None:
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


LIVE = LiveScore()


def _signature(scene, where: Looking) -> tuple:
    """What the view depends on, as plain numbers: equal signatures, the same view."""
    if where.through_camera:
        camera = scene.camera
        return ("camera", None if camera is None else tuple(v for row in camera.matrix_world for v in row))
    region = where.region
    return (tuple(region.view_location), tuple(region.view_rotation), region.view_distance, region.view_perspective,
            where.space.lens, where.window.width, where.window.height)  # fmt: skip


def live_tick():
    """The timer of Live mode (registered with the add-on): looks at each window's first 3D viewport whose scene
    has Live on. A timer that raises is dropped by Blender, so errors are printed and it goes on."""
    try:
        for window in bpy.context.window_manager.windows:
            scene = window.scene
            props = getattr(scene, "viewsel_explore", None)
            if props is None:
                continue
            prepare_ahead(scene)
            if not props.live:
                continue
            where = _window_view(window)
            if where is not None and LIVE.tick(scene, where, time.monotonic(), window.view_layer):
                redraw_viewports()
            break  # one live view at a time
    except Exception:  # noqa: BLE001 - see the docstring
        traceback.print_exc()
    return LIVE_TICK


def _window_view(window) -> Looking | None:
    for area in window.screen.areas:
        if area.type == "VIEW_3D":
            region = next((r for r in area.regions if r.type == "WINDOW"), None)
            if region is not None:
                return Looking(area.spaces.active, area.spaces.active.region_3d, region)
    return None


# ----------------------------------------------------------------------------- Refine


@dataclass
class Refinement:
    """What a refinement found (``refined``: ``RefinedView`` each), and where it goes."""

    refined: list
    target: str
    moved: int = 0  # cameras moved there
    notes: list = field(default_factory=list)


class RefineJob(Job):
    """The compass search of ``core.refine`` around each representative, or around the current view.

    Stored (``store``), it adds ``refined`` to the stored result and moves each representative's camera
    there (``REPRESENTATIVES``), or turns the viewport to the refined view (``VIEW``); nothing before.
    """

    def __init__(self, context, target: str = "REPRESENTATIVES", where: Looking | None = None):
        scene = context.scene
        result, obj = stored.result_and_volume(scene)
        if result.series is not None:
            raise ViewselError("Refine searches the views of one volume; the stored result is a time series")
        scorer = scorer_for(scene, obj, scoring.explore_of(result))
        differences = scorer.setting_differences(result)
        if differences:
            raise ViewselError(f"the stored result was evaluated with other settings ({'; '.join(differences)}): "
                               "run Evaluate Views again first")  # fmt: skip
        self.where = where if where is not None else looking(context)
        if target == "VIEW":
            view, _ = seen_view(scene, obj, self.where)
            direction, _ = scorer.where(view)
            searches = _refine_here(scorer, result, np.asarray(direction))
        else:
            searches = refine.refine_representatives(scorer, result)
        self.target = target
        super().__init__(_wrapped(searches, target), self._store_refinement, obj, [])

    def _store_refinement(self, scene, obj, refinement: Refinement) -> None:
        result = stored.stored_result(scene)
        if refinement.target == "VIEW":
            _turn_viewport(self.where, cameras.placed_volume(obj, result), refinement.refined[0].direction)
            return
        result.refined = refinement.refined
        scene.viewsel.result_json = result.to_json()
        refinement.moved = move_refined_cameras(scene, obj, result)


def _wrapped(searches, target: str):
    refined = yield from searches
    return Refinement(refined, target)


def _refine_here(scorer, result, direction: np.ndarray):
    """One search from ``direction``, kept in the region of its nearest sample (a generator; returns [RefinedView])."""
    nearest, _ = scoring.nearest_view(result, direction)
    region = result.views[nearest].partition
    (entropy,) = scorer.entropies([direction])
    start = ViewRecord(list(map(float, direction)), float(entropy), 0.0, None, region)
    search = refine.refine_view(scorer.entropies, direction, entropy, refine.first_step(result, nearest),
                                refine.region_keeper(result, region))  # fmt: skip
    found, best, path, evaluations = yield from search
    return [refine.refined_view(nearest, start, found, best, path, evaluations)]


def move_refined_cameras(scene, obj, result) -> int:
    """Put each representative's camera (Create Cameras') at its refined view; how many moved."""
    placed = cameras.placed_volume(obj, result)
    refined = {r.view: r for r in result.refined or ()}
    moved = 0
    for camera in cameras.viewpoint_cameras(scene):
        found = refined.get(camera.get(cameras.PROP_VIEW))
        if found is None:
            continue
        shot = framing.camera_shot(placed, found.direction, cameras.field_of_view(camera.data, scene))
        cameras.place_camera(camera, shot)
        camera[cameras.PROP_ENTROPY] = found.entropy
        camera[PROP_GAIN] = found.gain
        camera.name = camera.data.name = cameras.camera_name(camera[cameras.PROP_RANK], found.entropy)
        moved += 1
    return moved


def _turn_viewport(where: Looking, placed, direction) -> None:
    region = where.region
    if region is None:
        raise ViewselError("no 3D viewport to turn to the refined view")
    if region.view_perspective == "CAMERA":
        region.view_perspective = "PERSP"
    width, height = where.window.width, where.window.height
    aspect = width / height if min(width, height) > 0 else 1.0
    view = framing.viewport_view(placed, direction, where.space.lens, aspect, region.view_perspective == "ORTHO")
    region.view_location, region.view_rotation, region.view_distance = view.location, view.rotation, view.distance


# ----------------------------------------------------------------------------- starting points


def make_starting_points(scene, count: int, with_cameras: bool) -> list:
    """List the ``count`` most unstable views of the stored result (and keep them in it); with cameras in the
    scene's "Starting Points" collection, replacing those made before."""
    result, obj = stored.result_and_volume(scene)
    points = refine.starting_points(result, count)
    if not points:
        raise ViewselError("the stored result's views have no neighbours, so no instability: no starting points")
    props = scene.viewsel_explore
    props.starting_points.clear()
    for point in points:
        item = props.starting_points.add()
        item.view, item.instability, item.direction = point.view, point.instability, point.direction
    props["active_start"] = -1  # set without looking through
    result.starting_points = points
    scene.viewsel.result_json = result.to_json()
    remove_start_cameras(scene)
    if with_cameras:
        _start_cameras(scene, obj, result, points)
    return points


def _starts_collection(scene, create: bool):
    for collection in scene.collection.children_recursive:
        if collection.get(PROP_STARTS_SCENE) == scene.name:
            return collection
    if not create:
        return None
    collection = bpy.data.collections.new(STARTS)
    scene.collection.children.link(collection)
    collection[PROP_STARTS_SCENE] = scene.name
    return collection


def start_cameras(scene) -> list:
    """The starting points' cameras of this scene, in their order."""
    collection = _starts_collection(scene, create=False)
    if collection is None:
        return []
    return sorted((o for o in collection.objects if PROP_START in o.keys()), key=lambda o: o.name)


def remove_start_cameras(scene) -> None:
    """Remove the cameras an earlier Starting Points made in this scene (only those)."""
    cameras.remove_camera_objects(start_cameras(scene))


def _start_cameras(scene, obj, result, points) -> None:
    collection = _starts_collection(scene, create=True)
    placed = cameras.placed_volume(obj, result)
    for number, point in enumerate(points, 1):
        name = f"Start {number:02d} view {point.view}"
        data = bpy.data.cameras.new(name)
        camera = bpy.data.objects.new(name, data)
        collection.objects.link(camera)
        cameras.place_camera(camera, framing.camera_shot(placed, point.direction, cameras.field_of_view(data, scene)))
        camera[PROP_START] = point.view


classes = (ViewselStartingPoint, ViewselExplore)
