# SPDX-License-Identifier: GPL-3.0-or-later
"""Volumes this add-on did not make: Blender's own importer, hand-made shaders, moved and scaled objects.

Each case scores the object as its material renders it and checks it against a ``--tf`` run on the same
file, with the opacity the shader implies worked out here by hand (1 - exp(-density x voxel size)).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import spearmanr

bpy = pytest.importorskip("bpy")

from conftest import sphere_volume  # noqa: E402

from blender_viewsel import api  # noqa: E402
from blender_viewsel.core.errors import ViewselError  # noqa: E402
from blender_viewsel.core.formats import read_volume, vdb  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402
from blender_viewsel.scene import cameras, material, stored  # noqa: E402

VOXEL = 0.05  # world units: densities of a few per unit give voxels of visibly different opacity
SPHERE = "octahedron:1"


def lopsided(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The test ball with a second lump that breaks its mirror symmetry, so that one view is clearly best."""
    n = 24
    g = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2
    lump = np.exp(-(((g - np.array([-5.0, 7.0, -6.0])[:, None, None, None]) ** 2).sum(axis=0)) / 9.0)
    return (sphere_volume(n, offset) + 0.7 * lump).astype(np.float32)


def _write(path, data=None, grid="density", voxel=VOXEL):
    data = lopsided() if data is None else data
    vdb.write_vdb(VolumeData(data, spacing=(voxel,) * 3, name=path.stem), path, grid_name=grid)
    return path


def _imported(path):
    """The file brought in with File > Import > OpenVDB: Blender's own operator, no material."""
    assert "FINISHED" in bpy.ops.object.volume_import(filepath=str(path), align="WORLD", location=(0, 0, 0))
    return bpy.context.active_object


def _material(obj, name="Hand Made"):
    mat = bpy.data.materials.new(name)
    material.use_nodes(mat)
    tree = mat.node_tree
    tree.nodes.clear()
    obj.data.materials.append(mat)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    return tree, output


def _attribute(tree, grid="density"):
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_name = grid
    return node


def _math(tree, operation, value, into):
    node = tree.nodes.new("ShaderNodeMath")
    node.operation = operation
    node.inputs[1].default_value = value
    tree.links.new(node.outputs[0], into)
    return node


def _principled(tree, output):
    node = tree.nodes.new("ShaderNodeVolumePrincipled")
    node.inputs["Density Attribute"].default_value = ""
    tree.links.new(node.outputs[0], output.inputs["Volume"])
    return node


def _tf_spec(density_of, lo, hi, step=VOXEL, points=257) -> str:
    """The --tf a user would write for this shader: the opacity 1 - exp(-density step) over [lo, hi]."""
    values = np.linspace(lo, hi, points)
    alpha = 1.0 - np.exp(-np.maximum(density_of(values), 0.0) * step)
    return ",".join(f"{t:.6f}:{a:.6f}" for t, a in zip(np.linspace(0, 1, points), alpha, strict=True))


def _scored(obj):
    props = bpy.context.scene.viewsel
    props.sphere, props.partitions, props.backend = SPHERE, 3, "numpy"
    return api.evaluate_object(obj)


def _matches(result, reference):
    got = [v.entropy for v in result.views]
    want = [v.entropy for v in reference.views]
    assert spearmanr(got, want).statistic >= 0.99
    assert result.best == reference.best
    return got, want


def _reference(source, density_of, lo, hi, step=VOXEL):
    from blender_viewsel.core.settings import Settings

    return api.evaluate(source, _tf_spec(density_of, lo, hi, step), tf_range=(lo, hi), views=SPHERE,
                        settings=Settings(partitions=3), backend="numpy")  # fmt: skip


def _range(path, grid="density"):
    data = read_volume(path, grid=grid).data
    return float(data.min()), float(data.max())


# ----------------------------------------------------------------------------- the cases


def test_blender_importer_without_material_scores_the_default_volume_shader(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    obj = _imported(path)
    assert len(obj.material_slots) == 0
    result = _scored(obj)
    lo, hi = _range(path)
    got, want = _matches(result, _reference(path, lambda x: x, lo, hi))  # density 1 x the grid "density"
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert bpy.context.scene.viewsel.result_object == obj
    assert len(obj.material_slots) == 0  # nothing added


def _hand_made(path):
    """The shader most users build: Attribute "density" -> Math multiply by 8 -> Principled Volume Density."""
    obj = _imported(path)
    tree, output = _material(obj)
    volume = _principled(tree, output)
    times = _math(tree, "MULTIPLY", 8.0, volume.inputs["Density"])
    tree.links.new(_attribute(tree).outputs["Fac"], times.inputs[0])
    return obj, tree


def test_hand_made_attribute_math_principled(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    obj, tree = _hand_made(path)
    before = _tree_state(tree)
    result = _scored(obj)
    lo, hi = _range(path)
    got, want = _matches(result, _reference(path, lambda x: 8.0 * x, lo, hi))
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert _tree_state(tree) == before  # the foreign material is read, never changed
    # Left at its default, the Principled Volume's Density Attribute multiplies by the grid once more.
    principled = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    principled.inputs["Density Attribute"].default_value = "density"
    got, want = _matches(_scored(obj), _reference(path, lambda x: 8.0 * x * x, lo, hi))
    np.testing.assert_allclose(got, want, atol=2e-3)


def _tree_state(tree):
    return [(n.bl_idname, n.name, tuple(getattr(s, "default_value", 0) for s in n.inputs if s.type == "VALUE"))
            for n in tree.nodes]  # fmt: skip


def _float_curve_group(lo, hi):
    """A node group: Map Range (lo..hi to 0..1) -> Float Curve through (0, 0), (0.4, 0.05), (1, 1), straight."""
    group = bpy.data.node_groups.new("Density Curve", "ShaderNodeTree")
    group.interface.new_socket("Value", in_out="INPUT", socket_type="NodeSocketFloat")
    group.interface.new_socket("Density", in_out="OUTPUT", socket_type="NodeSocketFloat")
    inside, outside = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    map_range = group.nodes.new("ShaderNodeMapRange")
    map_range.inputs["From Min"].default_value, map_range.inputs["From Max"].default_value = lo, hi
    curve = group.nodes.new("ShaderNodeFloatCurve")
    points = curve.mapping.curves[0].points
    points[0].location, points[1].location = (0.0, 0.0), (1.0, 1.0)
    points.new(0.4, 0.05)
    for point in points:
        point.handle_type = "VECTOR"
    curve.mapping.update()
    group.links.new(inside.outputs[0], map_range.inputs["Value"])
    group.links.new(map_range.outputs["Result"], curve.inputs["Value"])
    group.links.new(curve.outputs[0], outside.inputs[0])
    return group


def test_map_range_and_float_curve_inside_a_node_group(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    lo, hi = _range(path)
    obj = _imported(path)
    tree, output = _material(obj)
    volume = _principled(tree, output)
    outer = tree.nodes.new("ShaderNodeGroup")
    outer.node_tree = _nested(_float_curve_group(lo, hi))
    times = _math(tree, "MULTIPLY", 30.0, volume.inputs["Density"])
    tree.links.new(_attribute(tree).outputs["Fac"], outer.inputs[0])
    tree.links.new(outer.outputs[0], times.inputs[0])
    result = _scored(obj)

    def by_hand(x):
        t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
        return 30.0 * np.interp(t, [0.0, 0.4, 1.0], [0.0, 0.05, 1.0])

    got, want = _matches(result, _reference(path, by_hand, lo, hi))
    np.testing.assert_allclose(got, want, atol=5e-3)


def _nested(inner):
    """``inner`` inside another group (groups are read recursively)."""
    group = bpy.data.node_groups.new("Outer", "ShaderNodeTree")
    group.interface.new_socket("Value", in_out="INPUT", socket_type="NodeSocketFloat")
    group.interface.new_socket("Density", in_out="OUTPUT", socket_type="NodeSocketFloat")
    inside, outside = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    node = group.nodes.new("ShaderNodeGroup")
    node.node_tree = inner
    reroute = group.nodes.new("NodeReroute")
    group.links.new(inside.outputs[0], reroute.inputs[0])
    group.links.new(reroute.outputs[0], node.inputs[0])
    group.links.new(node.outputs[0], outside.inputs[0])
    return group


def test_add_shader_of_absorption_and_scatter(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    obj = _imported(path)
    tree, output = _material(obj)
    add = tree.nodes.new("ShaderNodeAddShader")
    tree.links.new(add.outputs[0], output.inputs["Volume"])
    absorption, scatter = tree.nodes.new("ShaderNodeVolumeAbsorption"), tree.nodes.new("ShaderNodeVolumeScatter")
    absorption.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)  # absorbs 1 - 0.5 of its density
    scatter.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)  # scatters 0.4 of it, on average
    tree.links.new(absorption.outputs[0], add.inputs[0])
    tree.links.new(scatter.outputs[0], add.inputs[1])
    grid = _attribute(tree)
    for shader in (absorption, scatter):
        times = _math(tree, "MULTIPLY", 10.0, shader.inputs["Density"])
        tree.links.new(grid.outputs["Fac"], times.inputs[0])
    result = _scored(obj)
    lo, hi = _range(path)
    got, want = _matches(result, _reference(path, lambda x: (0.5 + 0.4) * 10.0 * x, lo, hi))
    np.testing.assert_allclose(got, want, atol=2e-3)


def test_volume_info_clamp_mix_value_ramp_and_a_mix_shader(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    obj = _imported(path)
    tree, output = _material(obj, "Chain")
    links = tree.links
    info, clamp = tree.nodes.new("ShaderNodeVolumeInfo"), tree.nodes.new("ShaderNodeClamp")
    clamp.inputs["Min"].default_value, clamp.inputs["Max"].default_value = 0.1, 0.9
    mix, quarter = tree.nodes.new("ShaderNodeMix"), tree.nodes.new("ShaderNodeValue")
    mix.data_type = "FLOAT"
    quarter.outputs[0].default_value = 0.25
    mix_input = {s.identifier: s for s in mix.inputs}  # its sockets share names ("A", "B"): by identifier
    mix_input["B_Float"].default_value = 1.0
    ramp = tree.nodes.new("ShaderNodeValToRGB")  # black to white: its colour, as a number, is its input
    principled, absorption = _principled(tree, output), tree.nodes.new("ShaderNodeVolumeAbsorption")
    shaders = tree.nodes.new("ShaderNodeMixShader")
    shaders.inputs["Fac"].default_value = 0.3
    links.new(info.outputs["Density"], clamp.inputs["Value"])
    links.new(quarter.outputs[0], mix_input["Factor_Float"])
    links.new(clamp.outputs[0], mix_input["A_Float"])
    links.new(mix.outputs[0], ramp.inputs["Fac"])
    times = _math(tree, "MULTIPLY", 6.0, principled.inputs["Density"])
    links.new(ramp.outputs["Color"], times.inputs[0])
    links.new(times.outputs[0], absorption.inputs["Density"])
    links.new(principled.outputs[0], shaders.inputs[1])
    links.new(absorption.outputs[0], shaders.inputs[2])
    links.new(shaders.outputs[0], output.inputs["Volume"])
    result = _scored(obj)

    def by_hand(x):
        m = np.clip(x, 0.1, 0.9) + 0.25 * (1.0 - np.clip(x, 0.1, 0.9))
        return (0.7 * 1.0 + 0.3 * (1.0 - 0.8)) * 6.0 * m  # the mix of the Principled's and the absorption's

    lo, hi = _range(path)
    got, want = _matches(result, _reference(path, by_hand, lo, hi))
    np.testing.assert_allclose(got, want, atol=2e-3)


def test_a_rotated_non_uniformly_scaled_object_is_scored_as_it_sits(tmp_path):
    path = _write(tmp_path / "ball.vdb")
    obj = _imported(path)
    obj.location = (3.0, -1.0, 2.0)
    obj.rotation_euler = (0.3, -0.5, 1.1)
    obj.scale = (1.0, 2.0, 0.5)
    obj.data.render.space = "WORLD"  # density per world unit, as the scene shows it
    bpy.context.view_layer.update()
    result = _scored(obj)
    data = read_volume(path, grid="density")
    scale = np.array([1.0, 2.0, 0.5])
    stretched = VolumeData(data.data, spacing=tuple(VOXEL * scale), origin=tuple(np.asarray(data.origin) * scale))
    lo, hi = _range(path)
    got, want = _matches(result, _reference(stretched, lambda x: x, lo, hi, step=VOXEL * 0.5))
    np.testing.assert_allclose(got, want, atol=2e-3)
    # The cameras stand around the object where it is, looking at its centre, along its rotated directions.
    made = cameras.create_cameras(bpy.context.scene, obj, result)
    bpy.context.view_layer.update()
    matrix = np.array(obj.matrix_world)
    centre = matrix[:3, :3] @ (np.asarray(data.center)) + matrix[:3, 3]
    rotation = matrix[:3, :3] / scale
    for camera in made:
        view = result.views[camera["viewsel_view"]]
        toward = np.array(camera.matrix_world.translation) - centre
        np.testing.assert_allclose(toward / np.linalg.norm(toward), rotation @ view.direction, atol=1e-4)
        forward = np.array(camera.matrix_world.to_3x3()) @ np.array([0.0, 0.0, -1.0])
        np.testing.assert_allclose(forward, -toward / np.linalg.norm(toward), atol=1e-4)


def test_object_render_space_scales_the_density_as_blender_does(tmp_path):
    """In Object space (the default) Blender divides the density by the object's scale: a uniformly scaled
    copy then looks, and scores, as the unscaled one."""
    path = _write(tmp_path / "ball.vdb")
    obj = _imported(path)
    unscaled = [v.entropy for v in _scored(obj).views]
    obj.scale = (3.0, 3.0, 3.0)
    bpy.context.view_layer.update()
    np.testing.assert_allclose([v.entropy for v in _scored(obj).views], unscaled, atol=1e-4)


def test_a_texture_is_refused_by_name(tmp_path):
    obj = _imported(_write(tmp_path / "ball.vdb"))
    tree, output = _material(obj, "Noisy")
    volume = _principled(tree, output)
    times = _math(tree, "MULTIPLY", 1.0, volume.inputs["Density"])
    tree.links.new(_attribute(tree).outputs["Fac"], times.inputs[0])
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.name = "Wispy Noise"
    tree.links.new(noise.outputs[0], times.inputs[1])
    refused = r"material 'Noisy': node 'Wispy Noise' \(Noise Texture\).*texture.*override"
    with pytest.raises(ViewselError, match=refused):
        _scored(obj)
    assert not bpy.context.scene.viewsel.result_json
    # The way out: the override scores it with an explicit transfer function.
    bpy.context.scene.viewsel.tf_override = "tent:0.5"
    assert _scored(obj).settings["transfer_function"] == "tent:0.5"


def test_a_second_grid_is_refused(tmp_path):
    path = tmp_path / "two.vdb"
    _write(path)
    obj = _imported(_two_grids(path))
    tree, output = _material(obj, "Two")
    volume = _principled(tree, output)
    add = _math(tree, "ADD", 0.0, volume.inputs["Density"])
    tree.links.new(_attribute(tree, "density").outputs["Fac"], add.inputs[0])
    tree.links.new(_attribute(tree, "heat").outputs["Fac"], add.inputs[1])
    with pytest.raises(ViewselError, match="mixes in a second grid"):
        _scored(obj)


def _two_grids(path):
    from blender_viewsel.core.formats.vdb import import_openvdb

    openvdb = import_openvdb(path)
    grids = []
    for name, data in (("density", lopsided()), ("heat", lopsided()[::-1].copy())):
        grid = openvdb.FloatGrid()
        grid.copyFromArray(data)
        grid.name = name
        grids.append(grid)
    openvdb.write(str(path), grids=grids)
    return path


def test_no_density_grid_and_no_material_says_what_to_add(tmp_path):
    obj = _imported(_write(tmp_path / "scan.vdb", grid="data_channel_0"))  # as Microscopy Nodes names its grids
    with pytest.raises(ViewselError, match=r"no material.*'data_channel_0'.*Attribute node"):
        _scored(obj)


def test_a_modifier_that_changes_the_grid_is_refused_by_name(tmp_path):
    obj = _imported(_write(tmp_path / "ball.vdb"))
    modifier = obj.modifiers.new("Wobble", "VOLUME_DISPLACE")
    with pytest.raises(ViewselError, match=r"modifier 'Wobble' \(Volume Displace\)"):
        _scored(obj)
    modifier.show_render = False  # off for renders: the files are what renders
    assert _scored(obj).views


def test_presets_and_looks_leave_a_foreign_material_alone(tmp_path):
    obj = _imported(_write(tmp_path / "ball.vdb"))
    tree, output = _material(obj, "Mine")
    _principled(tree, output)
    before = _tree_state(tree)
    with pytest.raises(RuntimeError, match="was not made by this add-on.*asks before"):
        bpy.ops.viewsel.apply_preset(preset="tent")
    assert _tree_state(tree) == before and [m.name for m in obj.data.materials] == ["Mine"]
    # Asked (the panel's button asks first) and answered yes: the add-on's material takes the slot, "Mine" stays.
    assert "FINISHED" in bpy.ops.viewsel.apply_preset(preset="tent", parameter=0.6, replace=True)
    mine = bpy.data.materials["Mine"]
    assert mine.use_fake_user and _tree_state(mine.node_tree) == before
    assert material.is_own(obj) and obj.material_slots[0].material != mine
    assert _scored(obj).settings["transfer_function"].startswith("ramp:")  # its ramp is what is scored now
    tf = material.transfer_function(obj)
    assert max(a for _, a in tf.points) == pytest.approx(1.0) and tf.points[0][1] == 0.0


def test_a_sequence_from_blenders_importer(tmp_path, fast_settings):
    from blender_viewsel.core.settings import SeriesOptions, Settings

    folder = tmp_path / "seq"
    folder.mkdir()
    files = [_write(folder / f"ball_{i:04d}.vdb", lopsided(offset=(2.0 * i, 0.0, 0.0))) for i in range(1, 4)]
    assert "FINISHED" in bpy.ops.object.volume_import(
        filepath=str(files[0]), directory=str(folder), files=[{"name": f.name} for f in files], align="WORLD"
    )
    obj = bpy.context.active_object
    assert obj.data.is_sequence and obj.data.frame_duration == 3
    assert "FINISHED" in bpy.ops.viewsel.evaluate_series()
    result = json.loads(bpy.context.scene.viewsel_series.result_json)
    ranges = [_range(f) for f in files]
    lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
    reference = api.evaluate_series(
        [str(f) for f in files], _tf_spec(lambda x: x, lo, hi), tf_range=(lo, hi), views="octahedron:1",
        settings=Settings(partitions=3), series=SeriesOptions(), backend="numpy",
    )  # fmt: skip
    got = [v["entropy"] for v in result["views"]]
    assert spearmanr(got, [v.entropy for v in reference.views]).statistic >= 0.99
    assert result["best"] == reference.best
    assert "FINISHED" in bpy.ops.viewsel.create_camera_path()
    # Headless, the same sequence by name scores the same.
    from blender_viewsel import cli

    out = tmp_path / "seq.json"
    argv = ["evaluate", "--object", obj.name, "--sphere", SPHERE, "--partitions", "3", "--backend", "numpy"]
    assert cli.main([*argv, "--quiet", "--json", str(out)], log=lambda *a, **k: None) == 0
    headless = json.loads(out.read_text())
    assert [v["entropy"] for v in headless["views"]] == pytest.approx(got, abs=1e-6)


def test_undo_of_an_evaluation_of_a_foreign_volume(tmp_path, fast_settings):
    name = _imported(_write(tmp_path / "ball.vdb")).name
    bpy.ops.ed.undo_push(message="imported")
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views("EXEC_DEFAULT", True)
    assert bpy.context.scene.viewsel.result_json
    bpy.ops.ed.undo()
    assert not bpy.context.scene.viewsel.result_json
    bpy.ops.ed.redo()
    assert bpy.context.scene.viewsel.result_json and bpy.context.scene.viewsel.result_object.name == name
    assert "FINISHED" in bpy.ops.viewsel.create_cameras("EXEC_DEFAULT", True)
    assert len(cameras.viewpoint_cameras(bpy.context.scene)) == 3
    assert stored.stored_result(bpy.context.scene).views


# ----------------------------------------------------------------------------- headless: --object NAME on a .blend


def test_headless_object_scores_what_the_material_renders_and_tf_overrides_it(tmp_path, blender_file):
    from blender_viewsel import cli

    path = _write(tmp_path / "ball.vdb")
    name = _hand_made(path)[0].name
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(blender_file))  # as blender -b FILE.blend would have it
    common = ["evaluate", "--object", name, "--sphere", SPHERE, "--partitions", "3", "--backend", "numpy", "--quiet"]
    out, saved = tmp_path / "shader.json", tmp_path / "scored.blend"
    sphere_map = tmp_path / "map.png"
    outputs = ["--json", str(out), "--blend", str(saved), "--map", str(sphere_map)]
    assert cli.main([*common, *outputs], log=lambda *a, **k: None) == 0
    assert sphere_map.stat().st_size > 0
    lo, hi = _range(path)
    spec = _tf_spec(lambda x: 8.0 * x, lo, hi)
    tf_out = tmp_path / "tf.json"
    assert (
        cli.main([*common, "--tf", spec, "--tf-range", f"{lo},{hi}", "--json", str(tf_out)], log=lambda *a, **k: None)
        == 0
    )
    shader, by_tf = (json.loads(p.read_text()) for p in (out, tf_out))
    got, want = [v["entropy"] for v in shader["views"]], [v["entropy"] for v in by_tf["views"]]
    assert spearmanr(got, want).statistic >= 0.99 and shader["best"] == by_tf["best"]
    assert shader["settings"]["transfer_function"] == "material 'Hand Made'"
    # The saved file keeps the result and the cameras, around the object as it sits.
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    assert json.loads(bpy.context.scene.viewsel.result_json)["best"] == shader["best"]
    assert len(cameras.viewpoint_cameras(bpy.context.scene)) == 3


def test_headless_object_refusals_are_one_line(tmp_path, capsys):
    from blender_viewsel import cli

    messages = []
    assert cli.main(["evaluate", "--object", "Nowhere", "--quiet"], log=lambda m, **k: messages.append(m)) == 2
    assert messages == [f"error: --object 'Nowhere': no object 'Nowhere' in {bpy.data.filepath}"]
    assert cli.main(["evaluate", "--quiet"], log=lambda m, **k: messages.append(m)) == 2
    assert "or --object NAME" in messages[-1]


# ----------------------------------------------------------------------------- the panel's operators on it


def test_every_view_operator_works_on_a_foreign_volume(tmp_path, fast_settings):
    obj, tree = _hand_made(_write(tmp_path / "ball.vdb"))
    obj.location, obj.rotation_euler, obj.scale = (1.0, 2.0, 0.0), (0.0, 0.4, 0.9), (1.5, 1.5, 0.75)
    before = _tree_state(tree)
    scene = bpy.context.scene
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()
    result = stored.stored_result(scene)
    assert "FINISHED" in bpy.ops.viewsel.create_cameras()
    best = cameras.viewpoint_cameras(scene)[0]
    scene.camera = best
    bpy.context.view_layer.update()
    assert "FINISHED" in bpy.ops.viewsel.score_view()
    # Through the best camera, the nearest sample is the view it was made for, where it was made.
    assert f"nearest sample #{best['viewsel_view']} (0.0 deg away" in scene.viewsel_explore.score_text
    assert "stale" not in scene.viewsel_explore.score_text
    assert "FINISHED" in bpy.ops.viewsel.refine_views()
    refined = stored.stored_result(scene).refined
    assert refined and all(r.entropy >= r.start_entropy - 1e-9 for r in refined)
    assert "FINISHED" in bpy.ops.viewsel.create_tour()
    props = scene.viewsel
    props.resolution, props.samples, props.sheet_map = 32, 2, False
    folder = tmp_path / "stills"
    assert "FINISHED" in bpy.ops.viewsel.render_stills(directory=str(folder))
    assert len(sorted(folder.glob("view_*.png"))) == len(result.representatives)
    assert _tree_state(tree) == before and [m.name for m in obj.data.materials] == ["Hand Made"]


# ----------------------------------------------------------------------------- setups other add-ons make


def test_a_microscopy_nodes_style_shader(tmp_path):
    """Microscopy Nodes' channel shader: Attribute -> Map Range -> Color Ramp -> Vector Math Scale into the
    Density and Color of a Volume Absorption and a Volume Scatter, added (its grids are "data_channel_N")."""
    path = _write(tmp_path / "x0y0z0c0t0000.vdb", grid="data_channel_0")
    lo, hi = _range(path, "data_channel_0")
    obj = _imported(path)
    tree, output = _material(obj, "channel 0 volume")
    attribute = _attribute(tree, "data_channel_0")
    normalise = tree.nodes.new("ShaderNodeMapRange")
    normalise.inputs["From Min"].default_value, normalise.inputs["From Max"].default_value = lo, hi
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position = 0.3  # the channel's threshold
    ramp.color_ramp.elements[1].color = (0.2, 0.9, 0.4, 1.0)  # the channel's colour
    shader_in = tree.nodes.new("NodeReroute")
    scale = tree.nodes.new("ShaderNodeVectorMath")
    scale.operation = "SCALE"
    scale.inputs["Scale"].default_value = 40.0
    absorb, scatter = tree.nodes.new("ShaderNodeVolumeAbsorption"), tree.nodes.new("ShaderNodeVolumeScatter")
    add = tree.nodes.new("ShaderNodeAddShader")
    links = tree.links
    links.new(attribute.outputs["Fac"], normalise.inputs["Value"])
    links.new(normalise.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], shader_in.inputs[0])
    links.new(shader_in.outputs[0], scale.inputs[0])
    for shader in (absorb, scatter):
        links.new(shader_in.outputs[0], shader.inputs["Color"])
        links.new(scale.outputs["Vector"], shader.inputs["Density"])
    links.new(absorb.outputs[0], add.inputs[0])
    links.new(scatter.outputs[0], add.inputs[1])
    links.new(add.outputs[0], output.inputs["Volume"])
    result = _scored(obj)

    def by_hand(x):
        # The ramp's colour is the channel colour times the ramp's rise; a vector plugged into a number is its mean.
        # Absorption takes (1 - colour) of the density and scatter the colour: together the density itself.
        rise = np.clip(((x - lo) / (hi - lo) - 0.3) / 0.7, 0.0, 1.0)
        return 40.0 * np.mean([0.2, 0.9, 0.4]) * rise

    got, want = _matches(result, _reference(path, by_hand, lo, hi))
    np.testing.assert_allclose(got, want, atol=5e-3)


def _geometry_nodes(obj, name, *kinds):
    """A geometry-nodes modifier: Group Input -> ``kinds`` -> Group Output (none: straight through)."""
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    socket = tree.nodes.new("NodeGroupInput").outputs[0]
    for kind in kinds:
        node = tree.nodes.new(kind)
        tree.links.new(socket, node.inputs[0])
        socket = node.outputs[0]
    tree.links.new(socket, tree.nodes.new("NodeGroupOutput").inputs[0])
    modifier = obj.modifiers.new(name, "NODES")
    modifier.node_group = tree
    return modifier


def test_geometry_nodes_that_pass_the_grid_through_are_fine_and_others_are_refused(tmp_path):
    obj = _imported(_write(tmp_path / "ball.vdb"))
    _geometry_nodes(obj, "Pass", "NodeReroute")
    assert _scored(obj).views
    # As Molecular Nodes' density styles do (Volume to Mesh), and Bioxel Nodes' layer node groups.
    surface = _geometry_nodes(obj, "MolecularNodes", "GeometryNodeVolumeToMesh")
    with pytest.raises(ViewselError, match=r"modifier 'MolecularNodes' \(Nodes\) changes the grid.*camera icon"):
        _scored(obj)
    surface.show_render = False
    assert _scored(obj).views


def test_a_geometry_nodes_volume_with_no_file_names_its_modifier():
    """Microscopy Nodes' holder: an empty volume object whose geometry nodes bring in other objects' grids."""
    assert "FINISHED" in bpy.ops.object.volume_add(align="WORLD", location=(0, 0, 0))
    holder = bpy.context.active_object
    _geometry_nodes(holder, "[Microscopy Nodes volume]", "GeometryNodeObjectInfo")
    with pytest.raises(ViewselError, match=r"modifier '\[Microscopy Nodes volume\]' \(Nodes\)"):
        _scored(holder)


def test_a_grid_rotated_and_mirrored_by_its_own_transform(tmp_path):
    """As older Molecular Nodes wrote its maps: the grid's transform turns and mirrors its index axes."""
    from mathutils import Vector

    from blender_viewsel.core.formats.common import ORIENTATION_NOTE
    from blender_viewsel.core.formats.vdb import import_openvdb

    path = tmp_path / "map.vdb"
    openvdb = import_openvdb(path)
    grid = openvdb.FloatGrid()
    grid.copyFromArray(lopsided())
    grid.name = "density"
    # Row-vector matrix: index x goes to -z, y to y, z to -x (a mirror), then a shift.
    turn = [[0.0, 0.0, -VOXEL, 0.0], [0.0, VOXEL, 0.0, 0.0], [-VOXEL, 0.0, 0.0, 0.0], [0.4, -0.2, 0.3, 1.0]]
    grid.transform = openvdb.createLinearTransform(turn)
    openvdb.write(str(path), grids=[grid])
    obj = _imported(path)
    obj.rotation_euler = (0.0, 0.0, 0.6)
    bpy.context.view_layer.update()
    result = _scored(obj)
    assert ORIENTATION_NOTE not in result.notes  # applied, not just noted
    lo, hi = _range(path)
    # In the grid's own axes at world lengths the volume is the file's array on a VOXEL grid.
    reference = _reference(VolumeData(lopsided(), spacing=(VOXEL,) * 3), lambda x: x, lo, hi)
    got, want = _matches(result, reference)
    np.testing.assert_allclose(got, want, atol=2e-3)
    made = cameras.create_cameras(bpy.context.scene, obj, result)
    bpy.context.view_layer.update()
    to_world = np.array(obj.matrix_world)[:3, :3] @ (np.array(turn)[:3, :3].T / VOXEL)  # index axes, unit length
    corners = np.array([tuple(obj.matrix_world @ Vector(c)) for c in obj.bound_box])
    centre = corners.mean(axis=0)
    for camera in made:
        view = result.views[camera["viewsel_view"]]
        toward = np.array(camera.matrix_world.translation) - centre
        np.testing.assert_allclose(toward / np.linalg.norm(toward), to_world @ view.direction, atol=2e-2)


def test_the_transfer_function_panel_of_a_foreign_volume(tmp_path):
    from types import SimpleNamespace

    from test_package import _Layout

    from blender_viewsel.ui.panels import VIEWSEL_PT_transfer_function

    obj, _ = _hand_made(_write(tmp_path / "ball.vdb"))
    log = []
    VIEWSEL_PT_transfer_function.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    assert ("prop", "tf_override") in log and ("ramp", "color_ramp") not in log
    assert ("label", "Scored as material 'Hand Made' renders it; material 'Hand Made' is left unchanged") in log
    bpy.context.scene.viewsel.tf_override = "tent"
    log.clear()
    VIEWSEL_PT_transfer_function.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    assert ("prop", "tf_override_range") in log
    assert ("label", "Scored with the override; material 'Hand Made' is left unchanged") in log
    assert obj.material_slots[0].material.name == "Hand Made"


def test_a_bioxel_nodes_style_layer(tmp_path):
    """Bioxel Nodes' layer: a "scalar" grid in World render space, under a geometry-nodes modifier of its own."""
    obj = _imported(_write(tmp_path / "layer.vdb", grid="scalar"))
    obj.data.render.space = "WORLD"
    inner = bpy.data.node_groups.new("_Layer", "GeometryNodeTree")
    modifier = _geometry_nodes(obj, "GeometryNodes", "NodeReroute")
    modifier.node_group.nodes.new("GeometryNodeGroup").node_tree = inner
    with pytest.raises(ViewselError, match=r"modifier 'GeometryNodes' \(Nodes\)"):
        _scored(obj)
    modifier.show_render = False
    with pytest.raises(ViewselError, match=r"no material.*\(its grids: 'scalar'\)"):
        _scored(obj)
    tree, output = _material(obj, "Layer")
    tree.links.new(_attribute(tree, "scalar").outputs["Fac"], _principled(tree, output).inputs["Density"])
    result = _scored(obj)
    lo, hi = _range(tmp_path / "layer.vdb", "scalar")
    _matches(result, _reference(tmp_path / "layer.vdb", lambda x: x, lo, hi))
