# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Tour in Blender: the keyed F-curves pass through every representative at its hold frames, with no
flips, continuous quaternions and constant framing; rendered to frames or a video."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_viewsel.core import framing  # noqa: E402
from blender_viewsel.core.settings import StillsOptions, TourOptions  # noqa: E402
from blender_viewsel.scene import camera_path, cameras, looks, stored, tour  # noqa: E402

FAST = TourOptions(tour_hold=3, tour_quarter_turn=8)


@pytest.fixture
def toured(scored):
    """The scored ball with its cameras and a tour: (result, empty, camera, plan)."""
    obj, result = scored
    bpy.ops.viewsel.create_cameras()
    looks.apply_look(bpy.context.scene, obj)
    empty, camera, plan = tour.create_tour(result, obj, bpy.context.scene, FAST)
    return result, empty, camera, plan


def _camera_at(scene, camera, frame: float) -> np.ndarray:
    scene.frame_set(int(frame), subframe=frame % 1.0)
    return np.array(camera.matrix_world)


def test_the_keys_are_the_plans_and_the_tour_passes_through_every_view(toured):
    result, empty, camera, plan = toured
    scene = bpy.context.scene
    frames = [k[0] for k in plan.keys()]
    curves = camera_path.rotation_fcurves(empty)
    assert len(curves) == 4 and all([p.co.x for p in c.keyframe_points] == frames for c in curves)
    rolls = camera_path.fcurves(camera, "rotation_euler")
    assert len(rolls) == 1 and rolls[0].array_index == 2
    assert sorted(empty["viewsel_views"]) == sorted(result.representatives)
    assert empty["viewsel_views"][0] == result.representatives[0]  # from the best view
    assert (scene.frame_start, scene.frame_end) == plan.frame_range and scene.camera == camera
    shots = {cam[cameras.PROP_VIEW]: cam for cam in cameras.viewpoint_cameras(scene)}
    for stop, view in enumerate(empty["viewsel_views"]):
        for frame in range(plan.arrive[stop], plan.leave[stop] + 1):
            # Held: looking as that view's camera does, from its direction (the tour keeps one distance, the
            # bounding sphere's; a view's camera stands as close as what the transfer function keeps allows).
            held, shot = _camera_at(scene, camera, frame), np.array(shots[view].matrix_world)
            np.testing.assert_allclose(held[:3, :3], shot[:3, :3], atol=1e-4)
            centre = np.array(empty.matrix_world)[:3, 3]
            along = [(m[:3, 3] - centre) / np.linalg.norm(m[:3, 3] - centre) for m in (held, shot)]
            np.testing.assert_allclose(along[0], along[1], atol=1e-4)


def test_between_the_views_the_camera_eases_along_great_circles_at_one_distance(toured):
    result, empty, camera, plan = toured
    scene = bpy.context.scene
    volume = cameras.placed_volume(scene.viewsel.result_object, result)
    distance = framing.fit_distance(volume.radius, cameras.field_of_view(camera.data, scene))
    quaternions = []
    for frame in np.linspace(*plan.frame_range, 6 * (plan.frame_range[1] - plan.frame_range[0])):
        pose = _camera_at(scene, camera, float(frame))
        offset = pose[:3, 3] - volume.world_centre
        assert np.linalg.norm(offset) == pytest.approx(distance, rel=1e-5)  # constant framing
        forward = -pose[:3, 2] / np.linalg.norm(pose[:3, 2])
        assert forward @ (-offset / np.linalg.norm(offset)) == pytest.approx(1.0, abs=1e-6)  # at the centre
        np.testing.assert_allclose(pose[:3, :3], plan.camera_matrix_at(float(frame)), atol=2e-5)  # as planned
        quaternions.append(np.array(empty.rotation_quaternion) / empty.rotation_quaternion.magnitude)
    quaternions = np.array(quaternions)
    assert np.all(np.sum(quaternions[1:] * quaternions[:-1], axis=1) > 0.995)  # continuous: no flips, no jumps
    for stop in range(len(plan.views) - 1):  # on the great circle through the two views
        a, b = plan.directions[stop], plan.directions[stop + 1]
        normal = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
        for frame in np.linspace(plan.leave[stop], plan.arrive[stop + 1], 9):
            offset = _camera_at(scene, camera, float(frame))[:3, 3] - volume.world_centre
            assert abs(offset @ normal) / distance < 1e-5


def test_a_second_tour_replaces_the_first_and_the_operator_reports_it(toured):
    scene = bpy.context.scene
    assert "FINISHED" in bpy.ops.viewsel.create_tour()
    rigs = [o for o in bpy.data.objects if tour.RIG_TAG in o.keys()]
    assert sorted(o.type for o in rigs) == ["CAMERA", "EMPTY"]
    assert scene.camera in rigs and looks.light_rig(scene).constraints[0].target == scene.camera
    scene.viewsel.tour_hold = 0
    assert scene.viewsel.tour_hold == 1  # the property's own limit: the option's minimum


def test_create_tour_needs_a_result():
    assert not bpy.ops.viewsel.create_tour.poll()


def test_render_the_tour_to_frames_and_to_a_video(toured, tmp_path):
    *_, plan = toured
    scene = bpy.context.scene
    options = StillsOptions(resolution=16, aspect="1:1", samples=1)
    output_before = (scene.render.filepath, scene.render.image_settings.file_format, scene.frame_current)
    folder = tour.render_tour(scene, str(tmp_path / "frames") + "/", options, log=lambda m: None)
    first, last = plan.frame_range
    assert sorted(p.name for p in folder.glob("*.png")) == [f"frame_{f:04d}.png" for f in range(first, last + 1)]
    if not bpy.app.build_options.codec_ffmpeg:
        with pytest.raises(Exception, match="no FFmpeg"):
            tour.render_tour(scene, str(tmp_path / "tour.mp4"), options)
        return
    video = tour.render_tour(scene, str(tmp_path / "tour.mp4"), options, log=lambda m: None)
    assert video == tmp_path / "tour.mp4" and video.read_bytes()[4:8] == b"ftyp"  # an MPEG-4 file
    assert (scene.render.filepath, scene.render.image_settings.file_format, scene.frame_current) == output_before


def test_tour_render_problems_are_clear_and_render_nothing(toured, tmp_path):
    from blender_viewsel.core.errors import ViewselError

    scene = bpy.context.scene
    out = tmp_path / "out"
    with pytest.raises(ViewselError, match="no transparency"):
        tour.render_tour(scene, str(out / "t.mp4"), StillsOptions(resolution=16, background="transparent"))
    with pytest.raises(ViewselError, match="even width and height"):
        tour.render_tour(scene, str(out / "t.mp4"), StillsOptions(resolution=15, aspect="1:1"))
    for obj in [o for o in bpy.data.objects if tour.RIG_TAG in o.keys()]:
        bpy.data.objects.remove(obj)
    with pytest.raises(ViewselError, match="no tour: run Create Tour first"):
        tour.render_tour(scene, str(out / "frames") + "/")
    assert not out.exists()


def test_tour_frames_follow_the_plans_clock(toured):
    """A half-way frame of a move: eased, so the camera has turned less than half in its first quarter."""
    *_, plan = toured
    a, b = plan.directions[0], plan.directions[1]
    start, end = plan.leave[0], plan.arrive[1]
    quarter = framing.rotation_matrix(plan.pose_at(start + 0.25 * (end - start))[0])[:, 2]
    turned = math.acos(np.clip(quarter @ a, -1, 1)) / math.acos(np.clip(a @ b, -1, 1))
    assert 0.1 < turned < 0.25  # smoothstep(0.25) = 0.156
    assert stored.stored_result(bpy.context.scene).representatives[0] == toured[1]["viewsel_views"][0]


def test_headless_tour_is_keyed_into_the_blend_and_rendered(tmp_path, ball_npy):
    from blender_viewsel import cli

    out = tmp_path / "out"
    argv = ["evaluate", str(ball_npy), "--sphere", "octahedron:1", "--partitions", "3", "--backend", "numpy", "--quiet",
            "--blend", str(out / "tour.blend"), "--tour", "--tour-hold", "2", "--tour-quarter-turn", "4", "--look",
            "magma", "--render-tour", str(out / "frames") + "/", "--resolution", "16", "--aspect", "1:1",
            "--samples", "1"]  # fmt: skip
    said = []
    assert cli.main(argv, log=lambda *a, **k: said.append(" ".join(map(str, a)))) == 0, said
    frames = sorted((out / "frames").glob("frame_*.png"))
    bpy.ops.wm.open_mainfile(filepath=str(out / "tour.blend"))
    scene = bpy.context.scene
    rig = next(o for o in scene.objects if o.type == "EMPTY" and tour.RIG_TAG in o.keys())
    assert scene.camera.parent == rig and len(camera_path.rotation_fcurves(rig)) == 4
    assert len(frames) == scene.frame_end - scene.frame_start + 1 == rig["viewsel_leave"][-1]
    assert looks.light_rig(scene).constraints[0].target == scene.camera
    assert scene.world.get(looks.PROP_LOOK) == "magma" and scene.viewsel.look == "magma"
    assert any("keyed ViewSel Tour Camera through 3 views" in line for line in said)


def test_headless_tour_options_are_checked_before_the_work(tmp_path, capsys):
    from blender_viewsel import cli

    (tmp_path / "a_file").write_text("x")
    for extra, message in ((["--tour-hold", "0"], "--tour-hold must be at least 1"),
                           (["--render-tour", str(tmp_path / "a_file" / "t.mp4")], "--render-tour")):  # fmt: skip
        code = cli.main(["evaluate", str(tmp_path / "missing.npy"), "--tour", *extra])
        assert code == 2 and message in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse refuses a look it does not list
        cli.main(["evaluate", str(tmp_path / "missing.npy"), "--look", "neon"])
    assert "invalid choice: 'neon'" in capsys.readouterr().err


def test_a_tour_in_a_scene_with_no_camera(scored):
    scene = bpy.context.scene
    assert scene.camera is None and not any(o.type == "CAMERA" for o in scene.objects)
    assert "FINISHED" in bpy.ops.viewsel.create_tour()
    assert scene.camera is not None and tour.RIG_TAG in scene.camera.keys()
