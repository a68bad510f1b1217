# SPDX-License-Identifier: GPL-3.0-or-later
"""What must not leak or leave things behind: scenes, unsaved files, cancelled and failed runs, registration."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")

import blender_viewsel  # noqa: E402


def _series_folder(folder: Path, count: int) -> Path:
    folder.mkdir()
    for i in range(count):
        np.save(folder / f"t{i}.npy", sphere_volume(12, offset=(i - count / 2, 0.0, 0.0)))
    return folder


def _datablocks() -> tuple:
    return (len(bpy.data.objects), len(bpy.data.volumes), len(bpy.data.materials), len(bpy.data.collections))


def _vdb_files(blend) -> list:
    return sorted((Path(blend).parent / "viewsel_volumes").glob("*.vdb"))


# ----------------------------------------------------------------------------- 1: each scene its own


def test_each_scene_keeps_its_own_cameras_and_map(scored):
    from blender_viewsel.scene import cameras, sphere_map

    obj, result = scored
    first = bpy.context.scene
    mine = cameras.create_cameras(first, obj, result)
    my_map = sphere_map.create_map(first, obj, result)
    second = bpy.data.scenes.new("Scene 2")
    second.collection.objects.link(obj)
    theirs = cameras.create_cameras(second, obj, result)
    their_map = sphere_map.create_map(second, obj, result)

    assert [c.name for c in cameras.viewpoint_cameras(first)] == [c.name for c in mine]  # still there
    assert [c.name for c in cameras.viewpoint_cameras(second)] == [c.name for c in theirs]
    assert not {c.name for c in mine} & {c.name for c in theirs}
    assert my_map.name in first.objects and their_map.name in second.objects
    assert my_map.name not in second.objects and their_map.name not in first.objects
    own, other = cameras.find_collection(first), cameras.find_collection(second)
    assert own.name == cameras.COLLECTION and other is not own
    assert [s.name for s in cameras.scenes_showing(other)] == ["Scene 2"]

    # Running again in one scene replaces only that scene's cameras and map.
    again = cameras.create_cameras(second, obj, result)
    sphere_map.create_map(second, obj, result)
    assert len(cameras.viewpoint_cameras(first)) == len(mine) == len(again)
    assert sum(1 for o in first.objects if sphere_map.PROP_MAP in o.keys()) == 1 + len(result.representatives)


# ----------------------------------------------------------------------------- 2, 3: Render Stills


def test_render_stills_refuses_a_relative_folder_in_an_unsaved_file(tmp_path, monkeypatch):
    bpy.ops.wm.read_homefile(use_empty=True)
    assert not bpy.data.filepath
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    with pytest.raises(RuntimeError, match="save the .blend first"):
        bpy.ops.viewsel.render_stills()  # the panel's default folder, //viewsel_stills/
    with pytest.raises(RuntimeError, match="save the .blend first"):
        bpy.ops.viewsel.render_stills(directory="stills")
    assert os.listdir(work) == []


def test_render_stills_puts_back_engine_settings_and_world(scored, tmp_path):
    scene = bpy.context.scene
    props = scene.viewsel
    props.resolution, props.samples = 16, 1
    bpy.ops.viewsel.create_cameras()
    cycles = scene.cycles
    cycles.samples, cycles.use_denoising, cycles.device = 77, True, "GPU"
    scene.eevee.taa_render_samples = 33
    assert scene.world is None
    assert "FINISHED" in bpy.ops.viewsel.render_stills(directory=str(tmp_path / "stills"))
    assert (cycles.samples, cycles.use_denoising, cycles.device) == (77, True, "GPU")
    assert scene.eevee.taa_render_samples == 33
    assert scene.world is None and len(bpy.data.worlds) == 0


# ----------------------------------------------------------------------------- 4, 5: Evaluate Series


def test_series_with_bad_settings_leaves_nothing_behind(tmp_path, fast_settings, blender_file):
    bpy.context.scene.viewsel_series.source = str(_series_folder(tmp_path / "series", 3))
    fast_settings.partitions = 64  # more than the 32 views
    before = _datablocks()
    with pytest.raises(RuntimeError, match="Regions 64 is more than the 32 views"):  # named as the panel shows it
        bpy.ops.viewsel.evaluate_series()
    assert _datablocks() == before and _vdb_files(blender_file) == []


def test_series_cancel_leaves_the_scene_as_it_was(tmp_path, fast_settings, blender_file):
    from blender_viewsel.scene.series import SeriesJob

    mine = bpy.data.objects.new("Mine", None)
    bpy.context.collection.objects.link(mine)
    mine.select_set(True)
    bpy.context.view_layer.objects.active = mine
    props = bpy.context.scene.viewsel_series
    props.source = str(_series_folder(tmp_path / "series", 3))
    before = _datablocks()
    job = SeriesJob(bpy.context)
    assert _vdb_files(blender_file)  # the series was brought in
    for _ in range(3):
        assert not job.step()
    job.close()  # what Esc does
    assert _datablocks() == before and _vdb_files(blender_file) == []
    assert bpy.context.view_layer.objects.active == mine and mine.select_get()
    assert not props.result_json


def test_series_path_is_used_when_it_is_not_the_active_sequence(tmp_path, fast_settings):
    from blender_viewsel.scene import volume

    props = bpy.context.scene.viewsel_series
    props.source = str(_series_folder(tmp_path / "a", 3))
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    first = bpy.context.active_object
    assert first.data.frame_duration == 3
    props.source = str(_series_folder(tmp_path / "b", 4))
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    second = bpy.context.active_object
    assert second != first and second[volume.PROP_SOURCE] == props.source
    assert second.data.frame_duration == 4 and props.result_object == second
    count = len(bpy.data.objects)
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()  # the path is the active sequence's own
    assert len(bpy.data.objects) == count and props.result_object == second


# ----------------------------------------------------------------------------- 6, 7: the job operators


class _Broken:
    warnings: list = []
    closed = False

    def check_object(self):
        pass

    def step(self):
        raise RuntimeError("boom\nsecond line")

    def close(self):
        self.closed = True


def test_modal_unexpected_error_ends_the_timer_and_reports():
    from blender_viewsel.ops.common import JobOperatorMixin

    removed, reports = [], []
    wm = SimpleNamespace(event_timer_remove=removed.append, progress_end=lambda: removed.append("progress"))
    context = SimpleNamespace(window_manager=wm, workspace=None)
    op = JobOperatorMixin()
    op.report = lambda kind, message: reports.append((kind, message))
    op._job, op._timer = _Broken(), "timer"
    assert op.modal(context, SimpleNamespace(type="TIMER", value="NOTHING")) == {"CANCELLED"}
    assert removed == ["timer", "progress"] and op._timer is None and op._job.closed
    assert reports == [({"ERROR"}, "Unexpected error: RuntimeError: boom second line")]


def test_volume_deleted_during_the_run_is_a_clear_message(ball_npy, fast_settings, monkeypatch):
    from blender_viewsel.scene import evaluation

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    run = evaluation.Job.run

    def run_and_delete(job):
        bpy.data.objects.remove(obj)  # as the user might, in the outliner, while the modal run goes on
        return run(job)

    monkeypatch.setattr(evaluation.Job, "run", run_and_delete)
    with pytest.raises(RuntimeError, match=r"was deleted \(or undone\) during the run"):
        bpy.ops.viewsel.evaluate_views()
    assert not bpy.context.scene.viewsel.result_json


# ----------------------------------------------------------------------------- 8: the cache folder


def test_cache_folder_expands_home_and_refuses_a_relative_one(ball_npy, tmp_path, monkeypatch):
    from blender_viewsel.scene import volume

    bpy.ops.wm.read_homefile(use_empty=True)
    prefs = SimpleNamespace(cache_dir="~/viewsel_cache")
    monkeypatch.setattr(volume, "_preferences", lambda: prefs)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("USERPROFILE", str(tmp_path / "home"))
    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    path = Path(bpy.context.active_object.data.filepath)
    assert path.parent == tmp_path / "home" / "viewsel_cache" and path.is_file()

    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    for relative in ("cache", "//cache/"):
        prefs.cache_dir = relative
        count = len(bpy.data.objects)
        with pytest.raises(RuntimeError, match="absolute"):
            bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
        assert len(bpy.data.objects) == count
    assert os.listdir(work) == []


# ----------------------------------------------------------------------------- 9: registration


def test_a_failed_register_leaves_nothing_registered(monkeypatch):
    blender_viewsel.unregister()
    classes = blender_viewsel.addon._classes()
    real = bpy.utils.register_class
    failing = classes[len(classes) // 2]

    def register_class(cls):
        if cls is failing:
            raise ValueError("cannot register")
        real(cls)

    monkeypatch.setattr(bpy.utils, "register_class", register_class)
    with pytest.raises(ValueError, match="cannot register"):
        blender_viewsel.register()
    assert [cls.__name__ for cls in classes if cls.is_registered] == []
    assert blender_viewsel.addon._registered == () and not hasattr(bpy.types.Scene, "viewsel")
    monkeypatch.setattr(bpy.utils, "register_class", real)
    blender_viewsel.register()  # and it registers cleanly afterwards (the fixture unregisters it)
    assert all(cls.is_registered for cls in classes)
