# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluate Views in background, cancelling, bad input, and results kept in the .blend."""

from __future__ import annotations

import json
import os

import pytest

bpy = pytest.importorskip("bpy")


def test_evaluate_stores_results(scored):
    obj, result = scored
    props = bpy.context.scene.viewsel
    assert len(props.views) == len(result.views) == 32
    assert props.result_object == obj
    ranks = sorted(v.rank for v in props.views if v.rank)
    assert ranks == list(range(1, len(result.representatives) + 1))
    best = next(v for v in props.views if v.rank == 1)
    assert best.index == result.representatives[0]
    assert best.entropy == pytest.approx(result.views[result.representatives[0]].entropy, abs=1e-5)
    assert all(v.instability >= 0 for v in props.views)  # a tessellated sphere: every view has neighbours


def test_scoring_uses_the_ramp(ball_npy, fast_settings):
    """Changing the ramp changes what is scored: the ramp is the transfer function."""
    from blender_viewsel.scene import stored

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    bpy.ops.viewsel.evaluate_views()
    first = stored.stored_result(bpy.context.scene)
    bpy.ops.viewsel.apply_preset(preset="high", parameter=0.7)
    bpy.ops.viewsel.evaluate_views()
    second = stored.stored_result(bpy.context.scene)
    assert first.settings["tf_points"] != second.settings["tf_points"]
    assert [v.entropy for v in first.views] != [v.entropy for v in second.views]


def test_cancel_leaves_scene_unchanged(ball_npy, fast_settings):
    """What Esc does in the modal operator: close the job part-way; nothing is written."""
    from blender_viewsel.scene.evaluation import EvaluationJob

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    props = bpy.context.scene.viewsel
    before = (props.result_json, len(props.views), len(bpy.data.objects), len(bpy.data.collections))
    job = EvaluationJob(bpy.context)
    for _ in range(5):
        assert not job.step()
    job.close()
    assert (props.result_json, len(props.views), len(bpy.data.objects), len(bpy.data.collections)) == before


def test_cancel_keeps_an_earlier_result(scored):
    from blender_viewsel.scene.evaluation import EvaluationJob

    props = bpy.context.scene.viewsel
    before = props.result_json
    props.partitions = 2
    job = EvaluationJob(bpy.context)
    job.step()
    job.close()
    assert props.result_json == before


def test_no_volume_selected_is_a_clear_message():
    with pytest.raises(RuntimeError, match="select a volume object"):
        bpy.ops.viewsel.evaluate_views()


def test_missing_vdb_is_a_clear_message(ball_npy, fast_settings):
    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    os.remove(bpy.path.abspath(bpy.context.active_object.data.filepath))
    with pytest.raises(RuntimeError, match="missing on disk"):
        bpy.ops.viewsel.evaluate_views()
    assert not bpy.context.scene.viewsel.result_json


def test_transparent_ramp_is_a_clear_message(ball_npy, fast_settings):
    from blender_viewsel.scene import material

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    material.fill_ramp(material.find_nodes(obj)[0], ((0.0, 0.0), (1.0, 0.0)))
    with pytest.raises(RuntimeError, match="transparent"):
        bpy.ops.viewsel.evaluate_views()
    # Nearly transparent: below the opacity threshold everywhere.
    material.fill_ramp(material.find_nodes(obj)[0], ((0.0, 0.0), (1.0, 1e-5)))
    with pytest.raises(RuntimeError, match="nothing to score"):
        bpy.ops.viewsel.evaluate_views()


def test_results_survive_save_and_reload(scored, blender_file):
    obj, result = scored
    name = obj.name
    bpy.ops.viewsel.create_cameras()
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.read_homefile(use_empty=True)
    assert not bpy.context.scene.viewsel.result_json
    bpy.ops.wm.open_mainfile(filepath=str(blender_file))
    props = bpy.context.scene.viewsel
    assert json.loads(props.result_json)["representatives"] == result.representatives
    assert len(props.views) == len(result.views)
    assert props.result_object.name == name
    assert len(bpy.data.collections["Viewpoints"].objects) == len(result.representatives)
    # The relative .vdb path still resolves after reload.
    assert os.path.isfile(bpy.path.abspath(props.result_object.data.filepath))


def test_operators_that_change_the_file_take_part_in_undo():
    """Every operator takes part in undo (background mode has no undo stack to exercise)."""
    for name in ("import_volume", "apply_preset", "evaluate_views", "create_cameras", "view_sphere_map",
                 "set_active_camera"):  # fmt: skip
        op = getattr(bpy.types, f"VIEWSEL_OT_{name}")
        assert "UNDO" in op.bl_options, name


def test_invoke_without_a_window_runs_to_the_end(ball_npy, fast_settings):
    """With no window (background) there is no timer: invoke does the work at once."""
    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views("INVOKE_DEFAULT")
    assert len(bpy.context.scene.viewsel.views) == 32


@pytest.mark.parametrize("key", ["RANK", "ENTROPY", "LIKELIHOOD", "INSTABILITY", "REGION"])
def test_views_list_sorts_by_each_measure(scored, key):
    from types import SimpleNamespace

    from blender_viewsel.ui.lists import VIEWSEL_UL_views

    props = bpy.context.scene.viewsel
    stand_in = SimpleNamespace(sort_key=key, only_representatives=False, bitflag_filter_item=1 << 30)
    flags, order = VIEWSEL_UL_views.filter_items(stand_in, bpy.context, props, "views")
    shown = sorted(range(len(props.views)), key=lambda i: order[i])  # list position -> item
    views = [props.views[i] for i in shown]
    if key == "RANK":
        assert [v.rank for v in views[:3]] == [1, 2, 3]
    elif key == "REGION":
        assert [v.region for v in views] == sorted(v.region for v in views)
    else:
        values = [getattr(v, key.lower()) for v in views]
        assert values == sorted(values, reverse=True)  # highest first: the most unstable lead
    stand_in.only_representatives = True
    flags, _ = VIEWSEL_UL_views.filter_items(stand_in, bpy.context, props, "views")
    assert sum(1 for f in flags if f) == 3


def test_cover_in_the_panel_picks_the_cameras_and_the_list_says_what_they_add(ball_npy, fast_settings):
    from blender_viewsel.scene import stored

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    props = bpy.context.scene.viewsel
    props.partitions = 0  # automatic: Cover picks the number
    props.cover = 0.6
    assert bpy.ops.viewsel.evaluate_views() == {"FINISHED"}
    result = stored.stored_result(bpy.context.scene)
    assert result.settings["cover"] == pytest.approx(0.6)
    assert result.coverage.relative >= 0.6 or any("--cover" in note for note in result.notes)
    cameras = [v for v in props.views if v.rank]
    assert len(cameras) == len(result.representatives)
    assert sum(v.adds for v in cameras) == pytest.approx(result.coverage.relative, abs=1e-4)
    assert all(v.adds == -1.0 for v in props.views if not v.rank)
    assert props.coverage_text == result.coverage.sentence(len(result.views))
    props.partitions = 3  # both: refused, naming the panel's option
    with pytest.raises(RuntimeError, match="Cover picks the number of regions"):
        bpy.ops.viewsel.evaluate_views()
