# SPDX-License-Identifier: GPL-3.0-or-later
"""Render Stills (Cycles, tiny; one EEVEE render), the contact sheet, and every render setting put back."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_viewsel.core import drawing  # noqa: E402
from blender_viewsel.core.settings import StillsOptions  # noqa: E402
from blender_viewsel.scene import cameras, looks, stills  # noqa: E402

TOOTH = Path(__file__).resolve().parents[2] / "data" / "tooth.nrrd"
DEMO_TF = ((0.45, 0.0), (0.55, 0.015), (0.75, 0.03), (0.85, 0.7), (1.0, 0.9))  # the demo's (Makefile)


def settings_snapshot(scene) -> dict:
    """Every render-related setting of ``scene`` (all the properties of its render, output, engine and colour
    settings), the cameras' lenses and what the scene holds: to compare before and after a render."""
    snapshot = {}
    structs = {
        "render": scene.render, "image": scene.render.image_settings, "ffmpeg": scene.render.ffmpeg,
        "cycles": scene.cycles, "eevee": scene.eevee, "view": scene.view_settings,
        "display": scene.display_settings,
    }  # fmt: skip
    for prefix, struct in structs.items():
        for prop in struct.bl_rna.properties:
            if prop.identifier == "rna_type" or prop.type in {"POINTER", "COLLECTION"}:
                continue
            value = getattr(struct, prop.identifier)
            snapshot[f"{prefix}.{prop.identifier}"] = tuple(value) if getattr(prop, "is_array", False) else value
    snapshot["scene.camera"] = scene.camera.name if scene.camera else None
    snapshot["scene.world"] = scene.world.name if scene.world else None
    snapshot["scene.frames"] = (scene.frame_start, scene.frame_end, scene.frame_current)
    for obj in scene.objects:
        if obj.type == "CAMERA":
            snapshot[f"lens.{obj.name}"] = (obj.data.lens, obj.data.sensor_fit, obj.data.sensor_width)
    snapshot["objects"] = sorted(o.name for o in scene.objects)
    snapshot["data"] = {name: len(getattr(bpy.data, name)) for name in ("worlds", "lights", "collections", "cameras")}
    return snapshot


def _pixels(path) -> np.ndarray:
    return drawing.read_png(path)


def _changed(before: dict, after: dict) -> dict:
    return {k: (before.get(k), after.get(k)) for k in before.keys() | after.keys() if before.get(k) != after.get(k)}


def test_render_stills_and_contact_sheet(scored, tmp_path):
    obj, result = scored
    scene = bpy.context.scene
    props = scene.viewsel
    props.resolution, props.samples, props.sheet_map = 32, 2, True
    bpy.ops.viewsel.create_cameras()
    folder = tmp_path / "stills"
    assert "FINISHED" in bpy.ops.viewsel.render_stills(directory=str(folder))
    stills_written = sorted(folder.glob("view_*.png"))
    assert [p.name for p in stills_written] == [f"view_{r:02d}.png" for r in range(1, len(result.representatives) + 1)]
    pixels = _pixels(stills_written[0])
    assert pixels.shape == (18, 32, 4)  # 16:9 by default
    assert pixels[..., :3].max() > 0.1  # the volume shows: nothing lit the scene, so the look lit it
    assert pixels[6:12, 12:20, :3].mean() > pixels[:3, :3, :3].mean()  # brighter in the middle than the corner
    sheet = _pixels(folder / "contact_sheet.png")
    assert sheet.shape[1] > 3 * 32 and sheet.shape[0] > 18  # three stills and the map, labelled
    cams = cameras.viewpoint_cameras(scene)
    assert stills.still_label(cams[0], result) == (  # regions 1-based on the sheet, as ranks are
        f"#1  H {cams[0][cameras.PROP_ENTROPY]:.3f} bits\nregion 1 ({result.region_sizes()[0]} views), adds "
        f"{result.coverage.adds(0):.0%}"
    )
    title = stills.sheet_title(result).splitlines()
    assert title[0].startswith(f"{Path(result.source).name}   transfer function {result.settings['transfer_function']}")
    assert title[1] == result.coverage.sentence(len(result.views))


@pytest.mark.parametrize("background", ["look", "transparent", "#3366CC"])
def test_every_render_setting_is_put_back(scored, tmp_path, background):
    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    looks.apply_look(scene, scored[0], "viridis")
    scene.render.resolution_x, scene.render.resolution_y = 50, 50  # another aspect than the stills'
    scene.cycles.samples, scene.cycles.use_denoising, scene.cycles.device = 77, False, "GPU"
    scene.render.film_transparent, scene.render.use_persistent_data = False, False
    scene.eevee.taa_render_samples = 33
    before = settings_snapshot(scene)
    options = StillsOptions(resolution=24, aspect="16:9", samples=1, background=background)
    written = stills.render_stills(scene, tmp_path / "stills", options, log=lambda m: None)
    assert len(written) == 3
    assert _changed(before, settings_snapshot(scene)) == {}
    corner = _pixels(written[0][0])[0, 0]
    if background == "transparent":
        assert corner[3] == 0.0
    elif background == "#3366CC":
        assert tuple(np.rint(corner[:3] * 255)) == (0x33, 0x66, 0xCC) and corner[3] == 1.0
    else:
        assert corner[3] == 1.0 and corner[:3].max() < 0.2  # the viridis look's dark backdrop


def test_stills_keep_each_camera_framed_and_lit_as_it_was(scored, tmp_path):
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 40, 40  # the cameras are framed for a square
    bpy.ops.viewsel.create_cameras()
    looks.apply_look(scene, scored[0])
    shots = cameras.viewpoint_cameras(scene)
    framed = {cam.name: cameras.field_of_view(cam.data, scene) for cam in shots}
    seen = []

    def during(scene_rendering, *args):
        cam = scene_rendering.camera
        rig = looks.light_rig(scene_rendering)
        seen.append((cam.name, cameras.field_of_view(cam.data, scene_rendering), rig.constraints[0].target))

    bpy.app.handlers.render_pre.append(during)
    try:
        stills.render_stills(scene, tmp_path, StillsOptions(resolution=32, aspect="16:9", samples=1), log=print)
    finally:
        bpy.app.handlers.render_pre.remove(during)
    assert [name for name, _, _ in seen] == [cam.name for cam in shots]
    for name, fov, light_target in seen:
        assert fov == pytest.approx(framed[name])  # zoomed so the narrower side frames the volume as before
        assert light_target.name == name  # the lights follow the camera that renders
    assert looks.light_rig(scene).constraints[0].target == scene.camera


def _denoising_during_stills(scene, folder, log) -> list:
    """(use_denoising, denoiser) as each still renders."""
    seen = []

    def during(scene_rendering, *args):
        seen.append((scene_rendering.cycles.use_denoising, scene_rendering.cycles.denoiser))

    bpy.app.handlers.render_pre.append(during)
    try:
        stills.render_stills(scene, folder, StillsOptions(resolution=16, samples=1), log=log)
    finally:
        bpy.app.handlers.render_pre.remove(during)
    return seen


def test_stills_are_denoised_where_blender_can_and_say_so_where_it_cannot(scored, tmp_path, monkeypatch):
    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    said = []
    if stills.has_denoiser():  # both wheels here have OpenImageDenoise (checked)
        assert [on for on, _ in _denoising_during_stills(scene, tmp_path, said.append)] == [True] * 3
        assert {denoiser for _, denoiser in _denoising_during_stills(scene, tmp_path, said.append)} == {
            "OPENIMAGEDENOISE"
        }
        assert not any("OpenImageDenoise" in line for line in said)
    monkeypatch.setattr(stills, "has_denoiser", lambda: False)
    assert [on for on, _ in _denoising_during_stills(scene, tmp_path, said.append)] == [False] * 3
    assert any("no OpenImageDenoise: the stills are not denoised" in line for line in said)


def _unwritable(tmp_path) -> str:
    """A folder that exists and refuses new files, even to root."""
    if os.geteuid() == 0:
        return "/sys/kernel"  # sysfs makes no files for anyone
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    return str(folder)


def test_a_folder_that_cannot_be_written_is_a_clear_report_and_changes_nothing(scored, tmp_path):
    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    before = settings_snapshot(scene)
    with pytest.raises(RuntimeError, match="cannot write into the stills folder"):
        bpy.ops.viewsel.render_stills(directory=_unwritable(tmp_path))
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(RuntimeError, match="cannot make the stills folder"):
        bpy.ops.viewsel.render_stills(directory=str(tmp_path / "a_file" / "stills"))
    assert _changed(before, settings_snapshot(scene)) == {}


def test_a_scene_with_no_camera_is_a_clear_report_and_changes_nothing(scored, tmp_path):
    scene = bpy.context.scene
    assert scene.camera is None and not any(o.type == "CAMERA" for o in scene.objects)
    before = settings_snapshot(scene)
    with pytest.raises(RuntimeError, match="no viewpoint cameras: run Create Cameras first"):
        bpy.ops.viewsel.render_stills(directory=str(tmp_path / "stills"))
    assert _changed(before, settings_snapshot(scene)) == {}
    assert not (tmp_path / "stills").exists()
    # Viewpoint cameras but no scene camera: the stills render, and the scene still has none.
    bpy.ops.viewsel.create_cameras()
    scene.camera = None
    scene.viewsel.resolution, scene.viewsel.samples = 16, 1
    assert "FINISHED" in bpy.ops.viewsel.render_stills(directory=str(tmp_path / "stills"))
    assert scene.camera is None and len(list((tmp_path / "stills").glob("view_*.png"))) == 3


@pytest.fixture
def tooth_scored(tmp_path):
    """The bundled tooth, imported with the demo's transfer function and scored small: (object, result)."""
    from blender_viewsel.scene import material, stored

    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(TOOTH))
    obj = bpy.context.active_object
    material.fill_ramp(material.find_nodes(obj)[0], DEMO_TF)
    props = bpy.context.scene.viewsel
    props.sphere, props.partitions, props.backend, props.max_resolution = "octahedron:1", 2, "numpy", 48
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()
    return obj, stored.stored_result(bpy.context.scene)


def test_the_default_look_shows_the_tooths_shading_and_structure(tooth_scored, tmp_path):
    """The done-when measure: over the tooth's interior, the blurred luminance varies by at least 15%."""
    obj, _ = tooth_scored
    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    assert "FINISHED" in bpy.ops.viewsel.apply_preset(preset="ramp", look="bone")
    from blender_viewsel.scene import material

    material.fill_ramp(material.find_nodes(obj)[0], DEMO_TF)  # the demo's opacity again, under the look
    material.apply_colours(obj, looks.look_named("bone"))
    options = StillsOptions(resolution=128, aspect="4:3", samples=4)
    written = stills.render_stills(scene, tmp_path, options, log=lambda m: None)
    variation = drawing.interior_variation(_pixels(written[0][0]))
    assert variation >= 0.15, variation


@pytest.mark.slow
def test_eevee_renders_the_stills_and_the_tour(scored, tmp_path):
    """One small EEVEE render per Blender line (its first render compiles shaders for a minute here)."""
    from blender_viewsel.core.settings import TourOptions
    from blender_viewsel.scene import stored, tour

    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    for cam in cameras.viewpoint_cameras(scene)[1:]:
        bpy.data.objects.remove(cam)
    looks.apply_look(scene, scored[0])
    tour.create_tour(stored.stored_result(scene), scored[0], scene, TourOptions(tour_hold=1, tour_quarter_turn=1))
    before = settings_snapshot(scene)
    options = StillsOptions(resolution=24, aspect="1:1", samples=1, engine="EEVEE")
    written = stills.render_stills(scene, tmp_path / "stills", options, log=lambda m: None)
    pixels = _pixels(written[0][0])
    assert pixels.shape == (24, 24, 4)
    # NOTE: the bpy 4.5.17 wheel's EEVEE reads the volume's grid as 0 here (on llvmpipe): a constant density
    # shows, the grid's does not, with or without the add-on's nodes. Cycles shows it on both lines.
    if bpy.app.version >= (5, 0, 0):
        assert pixels[9:15, 9:15, :3].mean() > pixels[:3, :3, :3].mean() + 0.02  # the lit ball shows
    frames = tour.render_tour(scene, str(tmp_path / "frames") + "/", options, log=lambda m: None)
    assert len(list(frames.glob("frame_*.png"))) >= 2
    assert _changed(before, settings_snapshot(scene)) == {}


def test_render_views_renders_chosen_ranks_to_compare(scored, tmp_path):
    from blender_viewsel.core.ranks import entropy_order

    obj, result = scored
    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    options = StillsOptions(resolution=24, samples=1, aspect="1:1", denoise="off", render_views="1,last")
    written = stills.render_stills(scene, tmp_path / "stills", options, log=lambda *_: None)
    count = len(result.views)
    assert [Path(p).name for p, _ in written] == ["rank_001.png", f"rank_{count:03d}.png"]
    order = entropy_order(result)
    assert [cam[cameras.PROP_VIEW] for _, cam in written] == [order[0], order[-1]]
    assert [cam.name for _, cam in written] == [f"Rank 001 of {count}", f"Rank {count:03d} of {count}"]
    assert all(cam.users_collection[0].name == cameras.RANKED for _, cam in written)
    assert stills.still_label(written[1][1], result).startswith(f"view #{count} of {count} views  H ")
    assert len(cameras.viewpoint_cameras(scene)) == len(result.representatives)  # the regions' cameras stay
