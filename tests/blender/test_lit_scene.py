# SPDX-License-Identifier: GPL-3.0-or-later
"""Looks in Blender: colours on their own ramp, lights in their own collection, a world; never what is scored."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_viewsel.core.looks import LOOKS  # noqa: E402
from blender_viewsel.scene import cameras, looks, material  # noqa: E402


def _views(scene) -> list:
    return json.loads(scene.viewsel.result_json)["views"]


@pytest.mark.parametrize("look", list(LOOKS))
def test_a_look_never_changes_what_is_scored(scored, look):
    obj, _ = scored
    scene = bpy.context.scene
    before_tf, before_views = material.transfer_function(obj), _views(scene)
    looks.apply_look(scene, obj, look)
    after_tf = material.transfer_function(obj)
    assert after_tf == before_tf  # the same points, range and spec: the opacity ramp is untouched
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()
    assert _views(scene) == before_views
    colour, glow = material.colour_nodes(obj)
    assert glow.inputs[1].default_value == pytest.approx(LOOKS[look].glow)
    assert len(colour.color_ramp.elements) == len(
        LOOKS[look].ramp_stops(material.ramp_points(material.find_nodes(obj)[0]))
    )


def test_apply_preset_sets_the_look_and_a_second_run_replaces_it(scored):
    obj, _ = scored
    scene = bpy.context.scene
    mine = bpy.data.objects.new("My Lamp", bpy.data.lights.new("My Lamp", "POINT"))
    scene.collection.objects.link(mine)
    bpy.ops.viewsel.create_cameras()
    for look in ("bone", "magma", "bone"):
        assert "FINISHED" in bpy.ops.viewsel.apply_preset(preset="tent", parameter=0.6, look=look)
        collection = looks.lights_collection(scene)
        suns = [o for o in collection.objects if o.type == "LIGHT"]
        assert [o.name for o in collection.objects if o.type == "EMPTY"] == [looks.RIG]
        assert sorted(o.data.energy for o in suns) == sorted(light.strength for light in LOOKS[look].lights)
        assert all(o.parent == looks.light_rig(scene) for o in suns)
        assert sum(o.type == "LIGHT" for o in scene.objects) == len(LOOKS[look].lights) + 1  # replaced, not piled up
        assert len(bpy.data.lights) == len(LOOKS[look].lights) + 1
    assert scene.objects.get("My Lamp") is not None  # the user's own light stays
    assert looks.light_rig(scene).constraints[0].target == scene.camera  # the lights follow the scene camera
    other = next(c for c in cameras.viewpoint_cameras(scene) if c != scene.camera)
    assert "FINISHED" in bpy.ops.viewsel.set_active_camera(camera=other.name)
    assert looks.light_rig(scene).constraints[0].target == other == scene.camera  # and follow a new one
    world = scene.world
    assert world.name.startswith(looks.WORLD) and len(bpy.data.worlds) == 1
    backdrop = next(n for n in world.node_tree.nodes if n.label == "Backdrop")
    assert backdrop.inputs["Color"].default_value[:3] == pytest.approx(
        tuple(np.asarray(LOOKS["bone"].backdrop) ** 2.2), abs=0.02
    )
    assert scene.view_settings.view_transform == LOOKS["bone"].view_transform
    assert scene.view_settings.look == LOOKS["bone"].contrast
    # The material: the preset's opacity, and the look's colours spread over what it shows.
    ramp, _ = material.find_nodes(obj)
    assert [round(p, 4) for p, _ in material.ramp_points(ramp)] == [0.0, 0.45, 0.6, 0.75, 1.0]
    colour, _ = material.colour_nodes(obj)
    positions = [e.position for e in colour.color_ramp.elements]
    # Bone's colours start on the opaque part: where the tent reaches a quarter of its peak (0.45 + 0.15 / 4).
    assert positions[0] == pytest.approx(0.4875, abs=2e-3) and positions[-1] == pytest.approx(0.7125, abs=2e-3)


def test_a_user_world_is_kept_when_a_look_replaces_it(scored):
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("Mine")
    looks.apply_look(scene, scored[0])
    assert scene.world.name.startswith(looks.WORLD)
    assert bpy.data.worlds["Mine"].use_fake_user  # saved with the file although no scene uses it


def test_a_material_made_before_looks_gets_its_colour_ramp(scored):
    obj, _ = scored
    nodes = obj.data.materials[0].node_tree.nodes
    for name in (material.COLOUR, material.GLOW):
        nodes.remove(nodes[name])
    before = material.transfer_function(obj)
    looks.apply_look(bpy.context.scene, obj, "viridis")
    colour, glow = material.colour_nodes(obj)
    volume = next(n for n in nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    assert volume.inputs["Color"].links[0].from_node == colour
    assert volume.inputs["Emission Strength"].links[0].from_node == glow
    assert material.transfer_function(obj) == before


def test_stills_of_an_unlit_scene_are_lit_for_them_only(scored, tmp_path):
    from blender_viewsel.core.settings import StillsOptions
    from blender_viewsel.scene import stills

    scene = bpy.context.scene
    bpy.ops.viewsel.create_cameras()
    assert not looks.is_lit(scene)
    seen = []

    def during(scene_rendering, *args):
        seen.append((scene_rendering.world is not None, looks.light_rig(scene_rendering) is not None))

    bpy.app.handlers.render_pre.append(during)
    try:
        stills.render_stills(scene, tmp_path, StillsOptions(resolution=16, samples=1), log=lambda m: None)
    finally:
        bpy.app.handlers.render_pre.remove(during)
    assert seen == [(True, True)] * 3
    assert scene.world is None and looks.lights_collection(scene) is None and len(bpy.data.lights) == 0


def test_a_look_in_a_scene_with_no_camera(scored):
    scene = bpy.context.scene
    assert scene.camera is None
    assert "FINISHED" in bpy.ops.viewsel.apply_preset(preset="ramp", look="coolwarm")
    rig = looks.light_rig(scene)
    assert rig.constraints[0].target is None  # nothing to follow yet: the rig lights the volume from the front
    bpy.ops.viewsel.create_cameras()
    looks.follow(scene, scene.camera)
    assert rig.constraints[0].target == scene.camera
