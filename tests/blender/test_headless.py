# SPDX-License-Identifier: GPL-3.0-or-later
"""The headless command end to end: the CLI with --blend/--render/--map, and the registered Blender command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")


def test_headless_end_to_end(tmp_path):
    from blender_viewsel import cli

    volume = tmp_path / "ball.npy"
    np.save(volume, sphere_volume(20))
    out = tmp_path / "out"
    argv = ["evaluate", str(volume), "--tf", "0.2:0,0.6:0.5,1:0.9", "--sphere", "octahedron:1", "--partitions", "3",
            "--backend", "numpy", "--quiet", "--json", str(out / "result.json"), "--blend", str(out / "demo.blend"),
            "--render", str(out / "stills"), "--map", str(out / "view_sphere.png"), "--resolution", "24",
            "--samples", "1"]  # fmt: skip
    out.mkdir()
    assert cli.main(argv, log=lambda *a, **k: None) == 0
    result = json.loads((out / "result.json").read_text())
    reps = len(result["representatives"])
    assert sorted(p.name for p in (out / "stills").glob("*.png")) == [f"view_{r:02d}.png" for r in range(1, reps + 1)]
    assert (out / "contact_sheet.png").stat().st_size > 0
    assert (out / "view_sphere.png").stat().st_size > 0
    assert (out / "viewsel_volumes" / "ball.vdb").is_file()  # beside the .blend
    assert not (out / "demo.blend1").exists()

    bpy.ops.wm.open_mainfile(filepath=str(out / "demo.blend"))
    scene = bpy.context.scene
    cams = [o for o in bpy.data.collections["Viewpoints"].objects if o.type == "CAMERA"]
    assert len(cams) == reps
    assert json.loads(scene.viewsel.result_json)["representatives"] == result["representatives"]
    obj = scene.viewsel.result_object
    assert obj.data.filepath == "//viewsel_volumes/ball.vdb"
    # The material carries the CLI's transfer function and the range that was scored.
    from blender_viewsel.scene import material

    tf = material.transfer_function(obj)
    assert tf.value_range == pytest.approx(tuple(result["settings"]["tf_range"]), rel=1e-5)
    assert np.interp(0.6, *zip(*tf.points, strict=True)) == pytest.approx(0.5, abs=0.01)


def test_blender_command_is_registered_and_reports_bad_input(tmp_path, capsys):
    from blender_viewsel import cli

    # register() registered it; the handler is the CLI's, with the same parser.
    assert cli.blender_command(["evaluate", str(tmp_path / "missing.nrrd"), "--blend", str(tmp_path / "x.blend")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "x.blend").exists()


def test_headless_in_plain_python_without_the_addon_registered(tmp_path):
    """``python -m blender_viewsel`` with the bpy module: build_scene registers what it needs itself."""
    import blender_viewsel
    from blender_viewsel import cli

    blender_viewsel.unregister()
    try:
        volume = tmp_path / "ball.npy"
        np.save(volume, sphere_volume(12))
        argv = ["evaluate", str(volume), "--sphere", "octahedron:0", "--partitions", "2", "--backend", "numpy",
                "--quiet", "--blend", str(tmp_path / "a.blend")]  # fmt: skip
        assert cli.main(argv, log=lambda *a, **k: None) == 0
        assert not hasattr(bpy.types.Scene, "viewsel")  # put back as it was
    finally:
        blender_viewsel.register()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "a.blend"))
    assert len(bpy.context.scene.viewsel.views) == 8


def test_headless_series_keys_the_camera_path(tmp_path):
    from blender_viewsel import cli
    from blender_viewsel.scene import camera_path

    steps = []
    for step in range(3):
        data = sphere_volume(16) * (1.0 + 0.5 * step)
        steps.append(tmp_path / f"blob_{step + 1:04d}.npy")
        np.save(steps[-1], data.astype(np.float32))
    out = tmp_path / "out"
    argv = ["evaluate", *map(str, steps), "--sphere", "octahedron:1", "--partitions", "2", "--backend", "numpy",
            "--quiet", "--json", str(out / "series.json"), "--blend", str(out / "series.blend")]  # fmt: skip
    assert cli.main(argv, log=lambda *a, **k: None) == 0
    path = json.loads((out / "series.json").read_text())["path"]
    bpy.ops.wm.open_mainfile(filepath=str(out / "series.blend"))
    obj = bpy.context.scene.viewsel.result_object
    assert obj.data.is_sequence and obj.data.frame_duration == 3
    rigs = [o for o in bpy.data.objects if o.type == "EMPTY" and o.animation_data and o.animation_data.action]
    assert len(rigs) == 1
    curves = camera_path.rotation_fcurves(rigs[0])
    assert [len(c.keyframe_points) for c in curves] == [len(path)] * 4


def test_headless_series_passes_its_reading_options_to_the_scene(tmp_path):
    """A series read with --nan-as-zero is imported into the .blend with it too, not refused there."""
    from blender_viewsel import cli

    steps = []
    for step in range(3):
        data = sphere_volume(16) * (1.0 + 0.5 * step)
        data[0, 0, : step + 1] = np.nan
        steps.append(tmp_path / f"holes_{step + 1:04d}.npy")
        np.save(steps[-1], data.astype(np.float32))
    blend = tmp_path / "out" / "holes.blend"
    argv = ["evaluate", *map(str, steps), "--nan-as-zero", "--sphere", "octahedron:0", "--partitions", "2",
            "--backend", "numpy", "--quiet", "--blend", str(blend)]  # fmt: skip
    assert cli.main(argv, log=lambda *a, **k: None) == 0
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    assert bpy.context.scene.viewsel.result_object.data.frame_duration == 3


def test_scene_builder_takes_plain_inputs(tmp_path):
    """What the command line builds, a Python caller builds too: SceneInputs, no parsed arguments."""
    from blender_viewsel.core.formats import read_volume
    from blender_viewsel.core.pipeline import evaluate, run
    from blender_viewsel.core.settings import ReadingOptions, Settings, StillsOptions
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.view_sphere import parse_sphere
    from blender_viewsel.gpu import NumpyBackend
    from blender_viewsel.scene import headless

    volume = tmp_path / "ball.npy"
    np.save(volume, sphere_volume(12))
    tf = parse_transfer_function("tent:0.4")
    result = run(
        evaluate(read_volume(volume), tf, parse_sphere("octahedron:0"), NumpyBackend(), Settings(partitions=2))
    )
    inputs = headless.SceneInputs(
        sources=(str(volume),), reading=ReadingOptions(), transfer_function="tent:0.4",
        blend=str(tmp_path / "plain.blend"), stills=StillsOptions(resolution=40),
    )  # fmt: skip
    headless.build_scene(inputs, result, log=lambda *a, **k: None)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "plain.blend"))
    scene = bpy.context.scene
    assert scene.render.resolution_x == 40
    assert sum(o.type == "CAMERA" for o in bpy.data.collections["Viewpoints"].objects) == 2
    assert json.loads(scene.viewsel.result_json)["representatives"] == result.representatives


def test_bad_stills_options_are_refused_before_the_scene_is_touched(tmp_path):
    from blender_viewsel.core.errors import ViewselError
    from blender_viewsel.core.settings import StillsOptions
    from blender_viewsel.scene import headless

    marker = bpy.data.objects.new("Mine", None)
    bpy.context.collection.objects.link(marker)
    inputs = headless.SceneInputs(sources=("x.npy",), stills=StillsOptions(engine="WORKBENCH"))
    with pytest.raises(ViewselError, match="--engine must be one of CYCLES, EEVEE"):
        headless.build_scene(inputs, result=None)
    assert bpy.data.objects.get("Mine") is not None


def test_headless_refine_puts_the_cameras_at_the_refined_views(tmp_path):
    from blender_viewsel import cli
    from blender_viewsel.core import framing
    from blender_viewsel.scene import cameras

    volume = tmp_path / "ball.npy"
    np.save(volume, sphere_volume(16))
    argv = ["evaluate", str(volume), "--sphere", "octahedron:1", "--partitions", "2", "--backend", "numpy",
            "--quiet", "--refine", "--blend", str(tmp_path / "r.blend")]  # fmt: skip
    said = []
    assert cli.main(argv, log=lambda *a, **k: said.append(a[0])) == 0
    assert any(line.startswith("moved ") and "refined views" in line for line in said)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "r.blend"))
    scene = bpy.context.scene
    result = json.loads(scene.viewsel.result_json)
    refined = {r["view"]: r for r in result["refined"]}
    obj = scene.viewsel.result_object
    placed = framing.PlacedVolume.of(np.array(result["center"]), np.array(result["extent"]), np.array(obj.matrix_world))
    for camera in cameras.viewpoint_cameras(scene):
        want = placed.direction([refined[camera["viewsel_view"]]["direction"]])[0]
        toward = np.array(camera.matrix_world.translation) - placed.world_centre
        assert np.dot(toward / np.linalg.norm(toward), want / np.linalg.norm(want)) > 0.9999
        assert camera["viewsel_entropy"] == pytest.approx(refined[camera["viewsel_view"]]["entropy"])
