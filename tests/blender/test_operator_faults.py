# SPDX-License-Identifier: GPL-3.0-or-later
"""The operators when things change under them: files on disk, objects during a modal run, undo and redo, a
volume folder that cannot be written, a bad option. Each gives one clear report and leaves the file as it was.

Modal runs are driven as Blender drives them (``invoke``, then a ``modal`` call per timer event), with
stand-ins for the window manager and the events: timers and modal handlers do not run in background mode.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")

from blender_viewsel.core.errors import ViewselError  # noqa: E402
from blender_viewsel.core.formats import vdb  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402
from blender_viewsel.ops import common  # noqa: E402
from blender_viewsel.ops.evaluate_series import VIEWSEL_OT_evaluate_series  # noqa: E402
from blender_viewsel.ops.evaluate_views import VIEWSEL_OT_evaluate_views  # noqa: E402
from blender_viewsel.scene import cameras, evaluation, series, volume  # noqa: E402

KINDS = ("objects", "volumes", "materials", "images", "cameras", "meshes", "collections", "actions")


def _state() -> dict:
    """What an operator may change: datablocks, stored results, selection, scene camera and frames."""
    scene, layer = bpy.context.scene, bpy.context.view_layer
    return {
        **{kind: sorted(block.name for block in getattr(bpy.data, kind)) for kind in KINDS},
        "result": scene.viewsel.result_json,
        "scored": getattr(scene.viewsel.result_object, "name", None),
        "series": scene.viewsel_series.result_json,
        "selected": sorted(o.name for o in layer.objects.selected),
        "active": getattr(layer.objects.active, "name", None),
        "camera": getattr(scene.camera, "name", None),
        "frames": (scene.frame_start, scene.frame_end),
    }


def _mine():
    """An object of the user's, selected and active, that every failed or cancelled run must leave so."""
    mine = bpy.data.objects.new("Mine", None)
    bpy.context.collection.objects.link(mine)
    mine.select_set(True)
    bpy.context.view_layer.objects.active = mine
    return mine


def _delete(obj) -> None:
    """Delete an object as the user does: the view layer catches up afterwards, as it does after an operator."""
    bpy.data.objects.remove(obj)
    bpy.context.view_layer.update()


def _imported(path) -> tuple:
    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(path))
    obj = bpy.context.active_object
    return obj, Path(volume.vdb_path(obj))


def _series_folder(folder: Path, count: int = 3) -> Path:
    folder.mkdir()
    for i in range(count):
        np.save(folder / f"t_{i:04d}.npy", sphere_volume(12, offset=(i - count / 2, 0.0, 0.0)))
    return folder


def _vdb_files(folder: Path) -> list[str]:
    return sorted(p.name for p in (folder / "viewsel_volumes").glob("*.vdb"))


# ----------------------------------------------------------------------------- a volume file changed on disk


def test_evaluate_views_when_the_vdb_is_gone_or_not_a_file(ball_npy, fast_settings):
    _, path = _imported(ball_npy)
    before = _state()
    path.unlink()
    with pytest.raises(RuntimeError, match=r"ball\.vdb: the \.vdb file of volume 'ball' is missing on disk"):
        bpy.ops.viewsel.evaluate_views()
    path.mkdir()
    with pytest.raises(RuntimeError, match="the .vdb file of volume 'ball' is a directory, not a file"):
        bpy.ops.viewsel.evaluate_views()
    path.rmdir()
    os.mkfifo(path)  # refused at once: a FIFO is never opened, so nothing waits on it
    with pytest.raises(RuntimeError, match=r"volume 'ball' is a FIFO \(named pipe\): only regular files are read"):
        bpy.ops.viewsel.evaluate_views()
    path.unlink()
    path.write_bytes(b"VDB, but cut short")
    with pytest.raises(RuntimeError, match=r"ball\.vdb: cannot read as OpenVDB"):
        bpy.ops.viewsel.evaluate_views()
    assert _state() == before


def test_a_vdb_changed_on_disk_is_scored_with_a_warning(ball_npy, fast_settings):
    obj, path = _imported(ball_npy)
    job = evaluation.EvaluationJob(bpy.context)
    job.close()
    assert job.warnings == []
    vdb.write_vdb(VolumeData(sphere_volume() * 3.0), path)  # the same grid, three times the values
    job = evaluation.EvaluationJob(bpy.context)
    job.close()
    assert re.fullmatch(
        r"the data of volume 'ball' now span 0\.\.3\.40\d, not 0\.\.1\.13\d as at import \(its file changed on disk "
        r"since\): the material still maps the old range; import it again",
        " ".join(job.warnings),
    )
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()  # scored as it renders: through the material's range


def _sequence(tmp_path, count: int = 4):
    """A sequence object brought in by Evaluate Series, and its files (numbered from 0); the Series path cleared."""
    props = bpy.context.scene.viewsel_series
    props.source = str(_series_folder(tmp_path / "series", count))
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    props.source = ""
    obj = bpy.context.active_object
    return obj, [volume.sequence_file(Path(volume.vdb_path(obj)), n) for n in range(count)]


@pytest.mark.parametrize("gone", [0, 2, 3])
def test_evaluate_series_when_a_file_it_shows_is_gone(tmp_path, fast_settings, gone):
    """First, middle or last: each is named with the frame that shows it (none is silently left out)."""
    obj, files = _sequence(tmp_path)
    before = _state()
    files[gone].unlink()
    message = rf"t_{gone:04d}\.vdb: the file that volume 't_0000' shows at frame {1 + gone} is missing on disk"
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.viewsel.evaluate_series()
    assert _state() == before


def test_a_sequence_changed_on_disk_is_scored_with_a_warning(tmp_path, fast_settings):
    obj, files = _sequence(tmp_path, 3)
    vdb.write_vdb(VolumeData(sphere_volume(12) * 5.0), files[1])
    job = series.SeriesJob(bpy.context)
    job.close()
    assert len(job.warnings) == 1 and "the data of volume 't_0000' now span" in job.warnings[0]


# ----------------------------------------------------------------------------- modal runs


class _WindowManager:
    """Stands in for the window manager of a modal run: what the run asks of it, in order."""

    def __init__(self):
        self.calls: list[str] = []

    def event_timer_add(self, step, window=None):
        self.calls.append("timer")
        return "timer"

    def event_timer_remove(self, timer):
        self.calls.append("timer removed")

    def modal_handler_add(self, operator):
        self.calls.append("modal")

    def progress_begin(self, low, high):
        pass

    def progress_update(self, value):
        pass

    def progress_end(self):
        self.calls.append("progress ended")


TIMER = SimpleNamespace(type="TIMER", value="NOTHING")


def _context(wm):
    """The context Blender hands a modal operator: fresh for each call, the real scene and view layer."""
    c = bpy.context
    return SimpleNamespace(
        window="window", window_manager=wm, workspace=None, scene=c.scene, view_layer=c.view_layer,
        collection=c.collection, active_object=c.active_object,
    )  # fmt: skip


def _modal(operator, monkeypatch):
    """A modal run of ``operator``'s job, one job step per timer event; its reports in ``run.reports``."""
    monkeypatch.setattr(common, "_STEP_SECONDS", 0.0)

    class Run(common.JobOperatorMixin):
        make_job = operator.make_job
        job_finished = operator.job_finished
        cancelled_report = operator.cancelled_report

    run = Run()
    run.reports = []
    run.report = lambda kind, message: run.reports.append((next(iter(kind)), message))
    run.wm = _WindowManager()
    assert run.invoke(_context(run.wm), TIMER) == {"RUNNING_MODAL"}
    assert run.modal(_context(run.wm), TIMER) == {"RUNNING_MODAL"}
    return run


def _to_the_end(run) -> set:
    for _ in range(1000):
        state = run.modal(_context(run.wm), TIMER)
        if state != {"RUNNING_MODAL"}:
            return state
    raise AssertionError("the modal run did not end")


def test_a_volume_renamed_during_a_modal_run_gets_its_result(ball_npy, fast_settings, monkeypatch):
    obj, _ = _imported(ball_npy)
    run = _modal(VIEWSEL_OT_evaluate_views, monkeypatch)
    obj.name = "Renamed"
    assert _to_the_end(run) == {"FINISHED"}
    props = bpy.context.scene.viewsel
    assert props.result_object == obj and obj.name == "Renamed" and props.result_json
    assert run.wm.calls == ["timer", "modal", "timer removed", "progress ended"]


def test_a_volume_deleted_during_a_modal_run_stops_it_at_once(ball_npy, fast_settings, monkeypatch):
    obj, _ = _imported(ball_npy)
    run = _modal(VIEWSEL_OT_evaluate_views, monkeypatch)
    bpy.data.objects.remove(obj)
    assert run.modal(_context(run.wm), TIMER) == {"CANCELLED"}  # the next tick, not the end of the run
    assert run.reports[-1] == (
        "ERROR", "the volume object 'ball' was deleted (or undone) during the run: nothing was stored; run it again"
    )  # fmt: skip
    assert run.wm.calls[-2:] == ["timer removed", "progress ended"]
    assert not bpy.context.scene.viewsel.result_json


def test_a_series_deleted_during_a_modal_run_leaves_nothing_behind(tmp_path, fast_settings, blender_file, monkeypatch):
    mine = _mine()
    before = _state()
    bpy.context.scene.viewsel_series.source = str(_series_folder(tmp_path / "series"))
    run = _modal(VIEWSEL_OT_evaluate_series, monkeypatch)
    assert _vdb_files(tmp_path) and bpy.context.view_layer.objects.active != mine  # brought in, made active
    bpy.data.objects.remove(run._job.obj)  # its data and material stay, with no user, unless the run removes them
    assert run.modal(_context(run.wm), TIMER) == {"CANCELLED"}
    assert "the volume object 't_0000' was deleted (or undone)" in run.reports[-1][1]
    assert _state() == before and _vdb_files(tmp_path) == []
    assert bpy.context.view_layer.objects.active == mine and mine.select_get()


def test_an_undo_during_a_modal_run_stops_it(ball_npy, fast_settings, monkeypatch):
    """Ctrl+Z while the run goes on (the modal handler passes it through) takes back the import it scores."""
    bpy.ops.ed.undo_push(message="before the import")
    assert "FINISHED" in bpy.ops.viewsel.import_volume("EXEC_DEFAULT", True, filepath=str(ball_npy))
    run = _modal(VIEWSEL_OT_evaluate_views, monkeypatch)
    bpy.ops.ed.undo()
    assert "ball" not in bpy.data.objects
    assert run.modal(_context(run.wm), TIMER) == {"CANCELLED"}
    assert "was deleted (or undone) during the run" in run.reports[-1][1]
    assert not bpy.context.scene.viewsel.result_json


def test_a_modal_run_stores_into_the_scene_it_began_in(ball_npy, fast_settings, monkeypatch):
    obj, _ = _imported(ball_npy)
    first = bpy.context.scene
    run = _modal(VIEWSEL_OT_evaluate_views, monkeypatch)
    other = bpy.data.scenes.new("Other")
    bpy.context.window.scene = other  # the user switches scenes while the run goes on
    assert _to_the_end(run) == {"FINISHED"}
    assert first.viewsel.result_object == obj and first.viewsel.result_json
    assert not other.viewsel.result_json


# ----------------------------------------------------------------------------- undo and redo


def _undo_and_redo(operator, **properties) -> None:
    """Run ``operator`` as the UI does (an undo step after it), then undo and redo it: each puts its state back."""
    before = _state()
    assert "FINISHED" in operator("EXEC_DEFAULT", True, **properties)
    after = _state()
    assert after != before
    bpy.ops.ed.undo()
    assert _state() == before
    bpy.ops.ed.redo()
    assert _state() == after


def test_undo_and_redo_right_after_each_view_operator(ball_npy, fast_settings):
    bpy.ops.ed.undo_push(message="start")
    _undo_and_redo(bpy.ops.viewsel.import_volume, filepath=str(ball_npy))
    assert Path(volume.vdb_path(bpy.context.active_object)).is_file()  # the file outlives the undo, for the redo
    _undo_and_redo(bpy.ops.viewsel.evaluate_views)
    _undo_and_redo(bpy.ops.viewsel.create_cameras)
    _undo_and_redo(bpy.ops.viewsel.view_sphere_map)
    last = cameras.viewpoint_cameras(bpy.context.scene)[-1]
    _undo_and_redo(bpy.ops.viewsel.set_active_camera, camera=last.name)
    assert "FINISHED" in bpy.ops.viewsel.create_cameras("EXEC_DEFAULT", True)  # and it all goes on working


def test_undo_and_redo_right_after_each_series_operator(tmp_path, fast_settings):
    bpy.context.scene.viewsel_series.source = str(_series_folder(tmp_path / "series"))
    bpy.ops.ed.undo_push(message="start")
    _undo_and_redo(bpy.ops.viewsel.evaluate_series)
    files = _vdb_files(tmp_path)
    assert files == ["t_0000.vdb", "t_0001.vdb", "t_0002.vdb"]
    _undo_and_redo(bpy.ops.viewsel.create_camera_path)
    bpy.ops.ed.undo()
    bpy.ops.ed.undo()  # back before the series was brought in: its files stay, for a redo
    assert bpy.context.scene.viewsel_series.result_object is None and _vdb_files(tmp_path) == files


# ----------------------------------------------------------------------------- a volume folder that cannot be written


def _read_only(monkeypatch, folder: Path) -> None:
    """``folder`` refuses writes, as the OS says through os.access (root writes anywhere, so it is simulated)."""
    access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: Path(path) != folder and access(path, mode, **kw))


def test_a_read_only_blend_folder_is_refused_before_any_work(
    ball_npy, tmp_path, fast_settings, blender_file, monkeypatch
):
    source = _series_folder(tmp_path / "series")
    _mine()
    before = _state()
    _read_only(monkeypatch, blender_file.parent)
    message = (
        rf"viewsel_volumes: cannot write the volume folder: {re.escape(str(blender_file.parent))} is read-only; "
        r"converted volumes go beside the \.blend: save it in a folder you can write"
    )
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    bpy.context.scene.viewsel_series.source = str(source)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.viewsel.evaluate_series()
    with pytest.raises(ViewselError, match=message):  # the headless scene builder's import
        volume.import_series(bpy.context, str(source), None)
    assert _state() == before and not (blender_file.parent / "viewsel_volumes").exists()


def _refused_by_the_system(folder: str) -> bool:
    try:
        with open(os.path.join(folder, "viewsel_probe"), "x"):
            pass
    except OSError:
        return True
    os.remove(os.path.join(folder, "viewsel_probe"))
    return False


def test_a_cache_folder_that_cannot_be_written_leaves_nothing_behind(ball_npy, tmp_path, monkeypatch):
    bpy.ops.wm.read_homefile(use_empty=True)  # unsaved: converted volumes go to the cache folder
    prefs = SimpleNamespace(cache_dir=str(tmp_path / "a_file" / "cache"))
    monkeypatch.setattr(volume, "_preferences", lambda: prefs)
    (tmp_path / "a_file").write_text("not a folder")
    source = _series_folder(tmp_path / "series")
    _mine()
    before = _state()
    with pytest.raises(RuntimeError, match=r"cannot make the volume folder: \S+a_file is a file; choose a Volume"):
        bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    if not (os.path.isdir("/sys/kernel") and _refused_by_the_system("/sys/kernel")):
        pytest.skip("no folder here that refuses even root")
    prefs.cache_dir = "/sys/kernel"  # the system refuses: os.access says yes, the write says no
    advice = "choose a Volume Cache Folder you can write in the add-on's preferences"
    with pytest.raises(RuntimeError, match=rf"/sys/kernel/ball\.vdb: cannot write VDB \(.*\); {advice}"):
        bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    bpy.context.scene.viewsel.backend = "numpy"
    bpy.context.scene.viewsel_series.source = str(source)
    with pytest.raises(RuntimeError, match=rf"/sys/kernel/t_0000\.vdb: cannot write VDB \(.*\); {advice}"):
        bpy.ops.viewsel.evaluate_series()
    assert _state() == before


# ----------------------------------------------------------------------------- options named as the panel shows them


def test_an_operator_names_an_option_as_the_panel_shows_it():
    from blender_viewsel.core.options import OPTION_MARK, OptionError
    from blender_viewsel.core.settings import Settings

    @common.reports_errors
    def execute(self, context):
        raise OptionError(Settings.described_option("partitions"), f"{OPTION_MARK} 64 is more than the 32 views")

    reports = []
    operator = SimpleNamespace(report=lambda kind, message: reports.append(message))
    assert execute(operator, bpy.context) == {"CANCELLED"}
    assert reports == ["Regions 64 is more than the 32 views"]


def _two_grids(path: Path) -> Path:
    openvdb = vdb.import_openvdb()
    grids = []
    for name in ("a", "b"):
        grid = openvdb.FloatGrid()
        grid.copyFromArray(np.ones((4, 4, 4), dtype=np.float32))
        grid.name = name
        grids.append(grid)
    openvdb.write(str(path), grids)
    return path


def test_the_import_dialog_names_its_options_as_it_shows_them(tmp_path):
    raw = tmp_path / "v.raw"
    np.zeros(60, dtype=np.uint8).tofile(raw)
    holes = tmp_path / "holes.npy"
    data = sphere_volume(8)
    data[1, 2, 3] = np.nan
    np.save(holes, data)
    cases = [
        ({"filepath": str(raw)}, "a .raw file needs Raw Shape: X,Y,Z"),
        ({"filepath": str(raw), "shape": "3,4,5"}, "a .raw file needs Raw Type: its element type"),
        ({"filepath": str(raw), "shape": "3,4", "dtype": "uint8"}, "Raw Shape must be X,Y,Z"),
        ({"filepath": str(raw), "shape": "3,4,5", "dtype": "floaty"}, "unknown Raw Type 'floaty'"),
        ({"filepath": str(raw), "shape": "3,4,6", "dtype": "uint8"},
         "file is 60 bytes, but Raw Shape 3,4,6 of uint8 (1 byte each) needs 72 bytes"),
        ({"filepath": str(holes)}, "1 voxels are NaN or Inf; NaN as Empty treats them as empty"),
        ({"filepath": str(_two_grids(tmp_path / "two.vdb"))}, "no 'density' grid; pick one with Grid (grids: a, b)"),
    ]  # fmt: skip
    before = _state()
    for properties, message in cases:
        with pytest.raises(RuntimeError) as caught:
            bpy.ops.viewsel.import_volume(**properties)
        said = str(caught.value).strip()
        assert message in said and "--" not in said, said
    assert _state() == before


# ----------------------------------------------------------------------------- a failed run makes nothing


@pytest.mark.parametrize("kind", [ViewselError, KeyError])  # bad input, and a bug
def test_a_failed_import_leaves_no_half_made_object(ball_npy, monkeypatch, kind):
    from blender_viewsel.scene import material

    _mine()
    before = _state()

    def fail(*args, **kwargs):
        # NOTE: made here, not in the parameters: pytest keeps those to the end, and a raised exception's
        # traceback would keep bpy alive through exit, which hangs bpy 4.5 (its sound thread's condvar).
        raise kind("the preset went wrong")

    monkeypatch.setattr(material, "apply_preset", fail)  # after the object, its data and material are made
    with pytest.raises(RuntimeError, match="the preset went wrong"):
        bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    assert _state() == before


# ----------------------------------------------------------------------------- the scored volume renamed or deleted


def test_result_operators_follow_a_rename_and_refuse_a_deleted_volume(scored, tmp_path):
    obj, _ = scored
    obj.name = "Renamed"
    assert "FINISHED" in bpy.ops.viewsel.create_cameras()  # the result keeps the object, not its name
    _delete(obj)
    before = _state()
    for operator in (
        bpy.ops.viewsel.create_cameras,
        bpy.ops.viewsel.view_sphere_map,
        bpy.ops.viewsel.look_through_view,
    ):
        with pytest.raises(RuntimeError, match="the scored volume is no longer in the scene: run Evaluate Views again"):
            operator()
    camera = cameras.viewpoint_cameras(bpy.context.scene)[0].name
    _delete(bpy.data.objects[camera])
    with pytest.raises(RuntimeError, match=f"no camera '{camera}'"):
        bpy.ops.viewsel.set_active_camera(camera=camera)
    assert _state() == {**before, "objects": sorted(set(before["objects"]) - {camera}),
                        "cameras": _state()["cameras"], "camera": _state()["camera"]}  # fmt: skip


def test_look_through_and_the_map_png_refuse_what_they_cannot_do(scored, tmp_path):
    with pytest.raises(RuntimeError, match=r"no view 999 to look through: the result has views 0\.\.31"):
        bpy.ops.viewsel.look_through_view(index=999)
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(RuntimeError, match=r"cannot write the map PNG: \S+a_file is a file, not a folder"):
        bpy.ops.viewsel.save_view_sphere_png(filepath=str(tmp_path / "a_file" / "map.png"))
    with pytest.raises(RuntimeError, match="the map PNG needs a file, not a folder"):
        bpy.ops.viewsel.save_view_sphere_png(filepath=str(tmp_path))


def test_create_camera_path_refuses_a_deleted_sequence(tmp_path, fast_settings):
    obj, _ = _sequence(tmp_path, 3)
    _delete(obj)
    before = _state()
    with pytest.raises(RuntimeError, match="the scored series is no longer in the scene: run Evaluate Series again"):
        bpy.ops.viewsel.create_camera_path()
    assert _state() == before
