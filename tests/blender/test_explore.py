# SPDX-License-Identifier: GPL-3.0-or-later
"""The Explore panel through the bpy module: Score View, Live, Refine, Starting Points.

Timers and modal handlers do not run in background mode: Live's timer is stepped by hand, the modal Refine
through the job it steps, and a viewport is the real screen's first 3D view (its region_3d and lens).
"""

from __future__ import annotations

import json
import re
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_viewsel.core import framing, scoring  # noqa: E402
from blender_viewsel.core.progress import run  # noqa: E402


def _viewport():
    from blender_viewsel.scene import explore

    where = explore.looking(bpy.context)
    assert where.region is not None, "the home file has a 3D viewport"
    return where


def _reference_scorer(obj):
    """A scorer made in the core, from the volume's .vdb and its material: what the scene module must agree with."""
    from blender_viewsel.core.settings import Settings
    from blender_viewsel.gpu import NumpyBackend
    from blender_viewsel.scene import material, volume

    data = volume.read_object_volume(obj)
    return run(scoring.ViewScorer.prepare(data, material.transfer_function(obj), Settings(), NumpyBackend()))


def test_score_view_scores_the_active_camera_as_the_core_does(scored):
    obj, result = scored
    bpy.ops.viewsel.create_cameras()
    best = next(c for c in bpy.data.objects if c.get("viewsel_rank") == 1)
    bpy.context.scene.camera = best
    assert bpy.ops.viewsel.score_view() == {"FINISHED"}
    props = bpy.context.scene.viewsel_explore
    assert not props.score_stale
    with _reference_scorer(obj) as reference:
        fov = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 1920 / 1080)
        camera = scoring.Camera.from_pose(np.array(best.matrix_world), np.array(obj.matrix_world), fov, 16 / 9)
        want = reference.score(camera)
        as_sampled = reference.score(result.views[best["viewsel_view"]].direction)  # ranked as the samples were
    assert as_sampled.entropy == pytest.approx(result.views[best["viewsel_view"]].entropy, abs=1e-5)
    seen = f"({as_sampled.entropy:.2f} seen as the samples were, orthographic)"
    assert props.score_text.startswith(f"{want.entropy:.2f} bits {seen}: better than "), props.score_text
    assert f"of the 32 sampled views, nearest sample #{best['viewsel_view']} (0.0 deg away" in props.score_text


def test_score_view_reads_the_viewports_matrix_and_lens(scored):
    from blender_viewsel.scene import explore, viewport

    obj, result = scored
    where = _viewport()
    where.region.view_perspective = "PERSP"
    assert viewport.look_through(bpy.context, 5)
    where.space.lens = 35.0
    scored_view = explore.score_view(bpy.context.scene, where)
    aspect = where.window.width / where.window.height
    fov = framing.viewport_field_of_view(35.0, aspect)
    pose = explore.viewport_pose(where.region)
    with _reference_scorer(obj) as reference:
        want = reference.score(scoring.Camera.from_pose(pose, np.array(obj.matrix_world), fov, aspect))
    assert scored_view.score.entropy == pytest.approx(want.entropy, abs=1e-9)
    assert scored_view.comparison.nearest == 5 and scored_view.comparison.angle < 0.01
    # Orthographic: the view's direction, scored as the samples were.
    where.region.view_perspective = "ORTHO"
    flat = explore.score_view(bpy.context.scene, where)
    assert flat.score.distance is None
    assert flat.score.entropy == pytest.approx(result.views[5].entropy, abs=1e-4)


def test_a_score_after_the_settings_changed_says_it_is_stale(scored):
    from blender_viewsel.scene import explore

    bpy.context.scene.viewsel.bins = 64
    scored_view = explore.score_view(bpy.context.scene, _viewport())
    assert scored_view.stale and "stale: bins changed since Evaluate Views" in scored_view.text


def _count_reads(monkeypatch) -> list:
    """The threads volumes are prepared for scoring on from now on (Explore prepares them on its worker thread;
    the object's grid is read once and held, ``scene.volume``)."""
    from blender_viewsel.core import scoring

    reads, prepare = [], scoring.ViewScorer.prepare.__func__

    def counted(cls, *args, **kwargs):
        reads.append(threading.current_thread())
        return prepare(cls, *args, **kwargs)

    monkeypatch.setattr(scoring.ViewScorer, "prepare", classmethod(counted))
    return reads


def test_repeated_scores_reuse_the_prepared_volume(scored, monkeypatch):
    from blender_viewsel.scene import explore

    reads = _count_reads(monkeypatch)
    explore.release_scorer()
    where = _viewport()
    for lens in (30.0, 40.0, 50.0):
        where.space.lens = lens
        explore.score_view(bpy.context.scene, where, distance=False)
    assert len(reads) == 1
    bpy.context.scene.viewsel.opacity_threshold = 0.01  # another setting: prepared again
    explore.score_view(bpy.context.scene, where, distance=False)
    assert len(reads) == 2


class StandInTimers:
    """``bpy.app.timers`` as Live uses it, run by hand: timers do not run in background mode."""

    def __init__(self):
        self.functions = []

    def register(self, function, first_interval=0.0, persistent=False):
        self.functions.append(function)

    def is_registered(self, function) -> bool:
        return function in self.functions

    def run(self, limit: float = 20.0) -> int:
        """Call each registered function, after the interval it asks for, until it returns None; how many calls."""
        calls, end = 0, time.monotonic() + limit
        while self.functions:
            assert time.monotonic() < end, "a timer never ended"
            for function in list(self.functions):
                calls += 1
                again = function()
                if again is None:
                    self.functions.remove(function)
                else:
                    time.sleep(again)
        return calls


def _threads_of_scores(monkeypatch, gate: threading.Event | None = None) -> list:
    """The threads scores run on from now on (each waiting for ``gate``, when given)."""
    from blender_viewsel.scene import explore

    threads, real = [], explore.scored_view

    def recorded(*args, **kwargs):
        threads.append(threading.current_thread())
        if gate is not None:
            assert gate.wait(20.0)
        return real(*args, **kwargs)

    monkeypatch.setattr(explore, "scored_view", recorded)
    return threads


def test_live_scores_once_the_view_has_stopped_moving_off_the_main_thread(scored, monkeypatch):
    from blender_viewsel.scene import explore

    threads = _threads_of_scores(monkeypatch)
    timers = StandInTimers()
    live, where, scene = explore.LiveScore(timers), _viewport(), bpy.context.scene
    assert not live.tick(scene, where, 0.0)  # first look: the view is new
    assert not live.tick(scene, where, 0.1)  # still, but not for long enough
    assert live.tick(scene, where, 0.1 + explore.LIVE_SETTLE)  # begun on the worker, shown from a timer
    assert timers.run() >= 1 and len(threads) == 1 and threads[0] is not threading.main_thread()
    assert re.match(r"\d+\.\d\d bits .*: better than ", scene.viewsel_explore.score_text)
    first = scene.viewsel_explore.score_text
    assert not live.tick(scene, where, 5.0) and len(threads) == 1  # unchanged: nothing to do
    where.space.lens = 20.0  # the view moves
    assert not live.tick(scene, where, 5.1)
    assert not live.tick(scene, where, 5.2)
    assert live.tick(scene, where, 5.2 + explore.LIVE_SETTLE)
    timers.run()
    assert len(threads) == 2 and scene.viewsel_explore.score_text != first
    assert scene.viewsel_explore.score_text == explore.score_view(scene, where, distance=False).text


def test_a_view_that_moves_cancels_the_live_score_in_flight(scored, monkeypatch):
    from blender_viewsel.scene import explore

    gate = threading.Event()
    threads = _threads_of_scores(monkeypatch, gate)
    timers = StandInTimers()
    live, where, scene = explore.LiveScore(timers), _viewport(), bpy.context.scene
    scene.viewsel_explore.score_text = "before"
    live.tick(scene, where, 0.0)
    assert live.tick(scene, where, explore.LIVE_SETTLE)
    end = time.monotonic() + 20.0
    while not threads and time.monotonic() < end:  # the volume is prepared first, on the same thread
        time.sleep(0.01)
    where.space.lens = 80.0  # moved while the score runs: it is dropped
    assert not live.tick(scene, where, 1.0) and live.flight is None
    gate.set()
    timers.run()
    assert scene.viewsel_explore.score_text == "before" and len(threads) == 1
    assert live.tick(scene, where, 1.1 + explore.LIVE_SETTLE)  # the new view, once still
    timers.run()
    assert scene.viewsel_explore.score_text == explore.score_view(scene, where, distance=False).text != "before"


def test_a_new_result_has_its_volume_prepared_ahead_once(scored, monkeypatch):
    """What Live's timer does when it finds a result (after Evaluate Views): prepare the volume on the worker."""
    from blender_viewsel.scene import explore

    explore.release_scorer()
    explore._TRIED.clear()
    reads = _count_reads(monkeypatch)
    scene = bpy.context.scene
    explore.prepare_ahead(scene)
    held = explore._HELD["scorer"]
    explore.prepare_ahead(scene)  # the same result: nothing more
    assert held.result(timeout=60).kept > 0 and explore._HELD["scorer"] is held
    explore.score_view(scene, _viewport())
    assert len(reads) == 1


def test_opening_a_file_prepares_its_volume_for_scoring_off_the_main_thread(scored, monkeypatch):
    from blender_viewsel.scene import explore

    obj, _ = scored
    bpy.ops.wm.save_mainfile()
    explore.release_scorer()
    reads = _count_reads(monkeypatch)
    bpy.ops.wm.open_mainfile(filepath=bpy.data.filepath)  # the load_post handler prepares it
    held = explore._HELD["scorer"]
    assert held.result(timeout=60).kept > 0 and len(reads) == 1 and reads[0] is not threading.main_thread()
    threads = _threads_of_scores(monkeypatch)
    explore.score_view(bpy.context.scene, _viewport())
    assert len(reads) == 1 and explore._HELD["scorer"] is held and len(threads) == 1


def test_live_is_off_by_default_and_its_timer_is_registered_with_the_add_on():
    from blender_viewsel.scene import explore

    assert not bpy.context.scene.viewsel_explore.live
    assert bpy.app.timers.is_registered(explore.live_tick)
    assert explore.live_tick() == explore.LIVE_TICK  # no window in background mode: nothing, and it goes on


def test_refine_moves_the_representatives_cameras_past_the_samples(scored):
    from blender_viewsel.scene import cameras, stored

    obj, result = scored
    bpy.ops.viewsel.create_cameras()
    before = {c["viewsel_view"]: tuple(c.location) for c in cameras.viewpoint_cameras(bpy.context.scene)}
    assert bpy.ops.viewsel.refine_views() == {"FINISHED"}
    refined = stored.stored_result(bpy.context.scene).refined
    assert [r.view for r in refined] == result.representatives
    placed = cameras.placed_volume(obj, result)
    for camera in cameras.viewpoint_cameras(bpy.context.scene):
        entry = next(r for r in refined if r.view == camera["viewsel_view"])
        to_camera = np.array(camera.location) - placed.world_centre
        assert scoring.angle_between(to_camera, placed.direction(entry.direction)) < 1e-3
        assert camera["viewsel_entropy"] == pytest.approx(entry.entropy, abs=1e-6)
        assert camera.name == cameras.camera_name(camera["viewsel_rank"], entry.entropy)
        if entry.gain > 0:
            assert tuple(camera.location) != before[camera["viewsel_view"]]
    assert all(r.gain >= 0 for r in refined) and any(r.gain > 0 for r in refined)


def test_refine_cancelled_part_way_leaves_the_scene_as_it_was(scored):
    from blender_viewsel.scene import cameras, explore

    bpy.ops.viewsel.create_cameras()
    props = bpy.context.scene.viewsel
    before = (props.result_json, [tuple(c.location) for c in cameras.viewpoint_cameras(bpy.context.scene)])
    job = explore.RefineJob(bpy.context)
    for _ in range(3):
        assert not job.step()
    job.close()
    assert (props.result_json, [tuple(c.location) for c in cameras.viewpoint_cameras(bpy.context.scene)]) == before


def test_refine_around_the_current_view_turns_the_viewport(scored):
    from blender_viewsel.scene import explore, viewport

    obj, result = scored
    where = _viewport()
    where.region.view_perspective = "PERSP"
    viewport.look_through(bpy.context, 7)
    job = explore.RefineJob(bpy.context, "VIEW", where)
    refinement = job.run()
    job.store(bpy.context.scene)
    (found,) = refinement.refined
    assert found.view == 7 and found.gain >= 0
    eye = explore.viewport_pose(where.region)[:3, 3]
    placed = framing.PlacedVolume.of(result.center, result.extent, np.array(obj.matrix_world))
    assert scoring.angle_between(eye - placed.world_centre, placed.direction(found.direction)) < 1e-3


def test_refine_needs_a_result_evaluated_with_these_settings(scored):
    bpy.context.scene.viewsel.bins = 32
    with pytest.raises(RuntimeError, match="evaluated with other settings .*bins"):
        bpy.ops.viewsel.refine_views()
    assert "refined" not in json.loads(bpy.context.scene.viewsel.result_json)


def test_refine_without_a_result_is_a_clear_message():
    with pytest.raises(RuntimeError, match="run Evaluate Views first"):
        bpy.ops.viewsel.refine_views()


def test_starting_points_are_listed_and_their_cameras_replaced_not_piled_up(scored):
    from blender_viewsel.scene import explore, stored

    obj, result = scored
    props = bpy.context.scene.viewsel_explore
    props.starting_count, props.starting_cameras = 4, True
    assert bpy.ops.viewsel.starting_points() == {"FINISHED"}
    instability = [v.instability for v in result.views]
    expected = sorted(range(len(instability)), key=lambda i: (-instability[i], i))[:4]
    assert [p.view for p in props.starting_points] == expected
    assert [c[explore.PROP_START] for c in explore.start_cameras(bpy.context.scene)] == expected
    assert [p.view for p in stored.stored_result(bpy.context.scene).starting_points] == expected
    props.starting_count = 2
    bpy.ops.viewsel.starting_points()
    assert len(explore.start_cameras(bpy.context.scene)) == 2
    assert len([o for o in bpy.data.objects if explore.PROP_START in o.keys()]) == 2
    assert len([c for c in bpy.data.collections if c.name.startswith(explore.STARTS)]) == 1
    props.starting_cameras = False
    bpy.ops.viewsel.starting_points()
    assert explore.start_cameras(bpy.context.scene) == [] and len(props.starting_points) == 2


def test_a_starting_point_clicked_looks_through_it(scored):
    from blender_viewsel.scene import cameras, explore

    obj, result = scored
    bpy.ops.viewsel.starting_points()
    props = bpy.context.scene.viewsel_explore
    props.active_start = 1
    placed = cameras.placed_volume(obj, result)
    eye = explore.viewport_pose(_viewport().region)[:3, 3]
    view = props.starting_points[1].view
    assert scoring.angle_between(eye - placed.world_centre, placed.direction(result.views[view].direction)) < 0.01


def test_an_operator_that_fails_leaves_no_camera_behind(scored, monkeypatch):
    from blender_viewsel.scene import explore

    def broken(*args, **kwargs):
        raise explore.ViewselError("broken on purpose")

    monkeypatch.setattr(explore, "_start_cameras", lambda *a: (bpy.data.objects.new("stray", None), broken())[1])
    bpy.context.scene.viewsel_explore.starting_cameras = True
    before = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="broken on purpose"):
        bpy.ops.viewsel.starting_points()
    assert len(bpy.data.objects) == before and "stray" not in bpy.data.objects


class _Layout:
    """Records what a panel draws (panels cannot draw in background mode)."""

    def __init__(self, log):
        self.log = log

    def _child(self, *args, **kwargs):
        return _Layout(self.log)

    row = column = box = _child

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def operator(self, idname, **kwargs):
        category, name = idname.split(".")
        assert getattr(getattr(bpy.ops, category), name).idname() in dir(bpy.types), idname
        self.log.append(("operator", idname))

    def label(self, **kwargs):
        self.log.append(("label", kwargs.get("text")))

    def template_list(self, list_type, list_id, data, propname, *args, **kwargs):
        assert hasattr(bpy.types, list_type) and propname in data.bl_rna.properties
        self.log.append(("list", propname))


def test_the_explore_panel_draws_its_controls(scored):
    from blender_viewsel.ui.explore_panel import VIEWSEL_PT_explore

    bpy.ops.viewsel.starting_points()
    bpy.context.scene.viewsel_explore.score_text = "13.82 bits"
    log = []
    VIEWSEL_PT_explore.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    operators = [entry[1] for entry in log if entry[0] == "operator"]
    assert operators == ["viewsel.score_view", "viewsel.refine_views", "viewsel.starting_points"]
    assert ("prop", "live") in log and ("label", "13.82 bits") in log and ("list", "starting_points") in log


def test_the_panel_evaluates_perspective_views_as_the_core_does(ball_npy, fast_settings):
    """Projection and Distance in the Evaluate panel: the views are seen by a camera at that distance."""
    from blender_viewsel.core.pipeline import evaluate
    from blender_viewsel.core.settings import ExploreOptions, Settings
    from blender_viewsel.core.view_sphere import parse_sphere
    from blender_viewsel.gpu import NumpyBackend
    from blender_viewsel.scene import material, stored, volume

    assert bpy.ops.viewsel.import_volume(filepath=str(ball_npy)) == {"FINISHED"}
    obj = bpy.context.active_object
    seen = bpy.context.scene.viewsel_explore
    seen.projection, seen.distance = "perspective", 3.0
    assert bpy.ops.viewsel.evaluate_views() == {"FINISHED"}
    result = stored.stored_result(bpy.context.scene)
    assert result.settings["projection"] == "perspective" and result.settings["distance"] == pytest.approx(3.0)
    data, tf = volume.read_object_volume(obj), material.transfer_function(obj)
    explore = ExploreOptions(projection="perspective", distance=3.0)
    want = run(evaluate(data, tf, parse_sphere("octahedron:1"), NumpyBackend(), Settings(partitions=3), None, explore))
    assert [v.entropy for v in result.views] == pytest.approx([v.entropy for v in want.views], abs=1e-6)
    seen.projection = "orthographic"  # a distance is for perspective: refused, named as the panel shows it
    with pytest.raises(RuntimeError, match="Distance is for the perspective projection"):
        bpy.ops.viewsel.evaluate_views()
