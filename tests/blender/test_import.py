# SPDX-License-Identifier: GPL-3.0-or-later
"""Import Volume: every format, the material and its ramp, and bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")


def _write(kind: str, folder: Path) -> tuple[Path, dict]:
    data = sphere_volume(16)
    if kind == "npy":
        path = folder / "ball.npy"
        np.save(path, data)
        return path, {}
    if kind == "nrrd":
        import nrrd

        path = folder / "ball.nrrd"
        nrrd.write(str(path), data, index_order="F")
        return path, {}
    if kind in ("nii", "nii.gz"):
        import nibabel

        path = folder / f"ball.{kind}"
        nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(path))
        return path, {}
    if kind == "raw":
        path = folder / "ball.raw"
        np.asfortranarray(data).ravel(order="F").astype(np.float32).tofile(path)
        return path, {"shape": "16,16,16", "dtype": "float32"}
    if kind == "vdb":
        from blender_viewsel.core.formats.vdb import write_vdb
        from blender_viewsel.core.volume import VolumeData

        path = folder / "ball.vdb"
        write_vdb(VolumeData(data), path)
        return path, {}
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["vdb", "npy", "nrrd", "nii", "nii.gz", "raw"])
def test_import_every_format(kind, tmp_path, blender_file):
    source_dir = tmp_path / "sources"
    source_dir.mkdir()
    path, options = _write(kind, source_dir)
    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(path), **options)
    obj = bpy.context.active_object
    assert obj.type == "VOLUME"
    if kind == "vdb":
        assert Path(obj.data.filepath) == path  # kept as is
    else:
        # Written beside the saved .blend, with a relative path: the two move together.
        assert obj.data.filepath.startswith("//viewsel_volumes/")
        assert Path(bpy.path.abspath(obj.data.filepath)).is_file()
    obj.data.grids.load()
    assert obj.data.grids.is_loaded and obj.data.grids[0].name == "density"
    lo, hi = obj["viewsel_range"]
    assert lo == pytest.approx(float(sphere_volume(16).min())) and hi == pytest.approx(float(sphere_volume(16).max()))


def test_material_and_ramp(ball_npy):
    from blender_viewsel.scene import material

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    mat = obj.data.materials[0]
    ramp, map_range = material.find_nodes(obj)
    volume = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    # The ramp's alpha drives the density, through -ln(1 - alpha) / voxel size.
    node = volume.inputs["Density"].links[0].from_node
    assert node.name == material.DENSITY
    chain = []
    while node != ramp:
        chain.append(node.operation)
        link = next(s.links[0] for s in node.inputs if s.links)
        node = link.from_node
    assert chain == ["MULTIPLY", "LOGARITHM", "SUBTRACT", "MINIMUM"] and link.from_socket.name == "Alpha"
    assert ramp.inputs["Fac"].links[0].from_node == map_range
    lo, hi = obj["viewsel_range"]
    assert map_range.inputs["From Min"].default_value == pytest.approx(lo)
    assert map_range.inputs["From Max"].default_value == pytest.approx(hi)


def test_preset_fills_ramp_and_scoring_reads_it(ball_npy):
    from blender_viewsel.core.transfer_function import PRESETS
    from blender_viewsel.scene import material

    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    assert "FINISHED" in bpy.ops.viewsel.apply_preset(preset="tent", parameter=0.6)
    ramp, _ = material.find_nodes(obj)
    points = PRESETS["tent"](0.6)
    assert len(ramp.color_ramp.elements) == len(points)
    tf = material.transfer_function(obj)
    # What renders is what is scored: the TF read back matches the preset's opacity.
    positions, alphas = zip(*points, strict=True)
    t = np.linspace(0, 1, 101)
    assert np.allclose(np.interp(t, *zip(*tf.points, strict=True)), np.interp(t, positions, alphas), atol=2e-2)
    assert tf.value_range == pytest.approx(tuple(obj["viewsel_range"]))


@pytest.mark.parametrize("content", [b"", b"not a volume at all", b"\x00" * 100])
def test_bad_file_cancels_with_nothing_created(content, tmp_path):
    path = tmp_path / "broken.npy"
    path.write_bytes(content)
    objects, volumes, materials = len(bpy.data.objects), len(bpy.data.volumes), len(bpy.data.materials)
    with pytest.raises(RuntimeError, match="broken.npy"):
        bpy.ops.viewsel.import_volume(filepath=str(path))
    assert (len(bpy.data.objects), len(bpy.data.volumes), len(bpy.data.materials)) == (objects, volumes, materials)
    assert not (tmp_path / "viewsel_volumes" / "broken.vdb").exists()


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(RuntimeError, match="no such file"):
        bpy.ops.viewsel.import_volume(filepath=str(tmp_path / "nope.nrrd"))
    assert len(bpy.data.objects) == 0


def test_unsaved_file_uses_the_cache_folder(ball_npy, tmp_path, monkeypatch):
    from blender_viewsel.scene import volume

    bpy.ops.wm.read_homefile(use_empty=True)
    cache = tmp_path / "cache"

    class Prefs:
        cache_dir = str(cache)

    monkeypatch.setattr(volume, "_preferences", lambda: Prefs)
    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    assert Path(obj.data.filepath).parent == cache and Path(obj.data.filepath).is_file()


def test_a_missing_package_is_reported_not_a_traceback(tmp_path, hide_module):
    path = tmp_path / "v.nrrd"
    path.write_bytes(b"NRRD0004\n")
    objects = len(bpy.data.objects)
    hide_module("nrrd")
    with pytest.raises(RuntimeError, match="pynrrd"):
        bpy.ops.viewsel.import_volume(filepath=str(path))
    assert len(bpy.data.objects) == objects
