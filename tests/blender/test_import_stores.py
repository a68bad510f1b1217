# SPDX-License-Identifier: GPL-3.0-or-later
"""Import Volume of microscopy stores: OME-Zarr, TIFF stacks and slice folders, at Max Resolution a copy made as it
is read, its size and level said first, the physical pixel sizes as the object's size, and bad stores refused."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core" / "formats"))
from stores import pyramid, write_ome_zarr, write_slices  # noqa: E402

BALL = sphere_volume(16).transpose(2, 1, 0)  # z, y, x


def _grid_voxel_size(obj) -> tuple[float, float, float]:
    """The voxel size in object space of the .vdb the object shows, read back with openvdb."""
    from blender_viewsel.core.formats.vdb import import_openvdb

    vdb = import_openvdb()
    grid = vdb.readAll(bpy.path.abspath(obj.data.filepath))[0][0]
    return tuple(grid.transform.voxelSize())


def _bounds(obj) -> np.ndarray:
    corners = np.array([tuple(c) for c in obj.bound_box])
    return corners.max(axis=0) - corners.min(axis=0)


@pytest.mark.parametrize("kind", ["zarr", "zarr-file", "tiff", "slices", "slice-file"])
def test_import_a_store_with_its_physical_size(kind, tmp_path):
    if kind.startswith("zarr"):
        source = write_ome_zarr(tmp_path / "cells.zarr", [BALL], scale=(2.0, 0.5, 0.5))
        picked = source / "0" / ".zarray" if kind == "zarr-file" else source  # a file browser picks a file inside
    elif kind == "tiff":
        import tifffile

        source = picked = tmp_path / "cells.ome.tif"
        tifffile.imwrite(picked, BALL, metadata={"axes": "ZYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.5,
                                                  "PhysicalSizeZ": 2.0})  # fmt: skip
    else:
        source = tmp_path / "cells"
        files = write_slices(source, BALL)
        picked = files[3] if kind == "slice-file" else source
    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(picked))
    obj = bpy.context.active_object
    assert obj.type == "VOLUME" and obj["viewsel_source"] == str(source)
    if kind != "slices" and kind != "slice-file":
        assert _grid_voxel_size(obj) == pytest.approx((0.5, 0.5, 2.0))
        obj.data.grids.load()
        assert _bounds(obj) == pytest.approx((8.0, 8.0, 32.0), rel=0.1)  # 16 voxels of 0.5, 0.5, 2 units


def test_max_resolution_writes_the_copy_and_says_what_first(tmp_path, capsys):
    from blender_viewsel import api

    big = np.repeat(np.repeat(BALL, 2, axis=1), 2, axis=2)  # 16 x 32 x 32 (z, y, x)
    store = write_ome_zarr(tmp_path / "big.zarr", pyramid(big, 2), scale=(1.0, 1.0, 1.0), chunks=(4, 8, 8))
    plan = api.import_plan(store, max_resolution=12)
    assert plan == ("16x16x8 float32 (0.0 MiB), pyramid level 1 of 2 read (16x16x8), the coarsest at least 12: "
                    "a 12x12x6 copy, a block mean read chunk by chunk")  # fmt: skip
    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(store), max_resolution=12)
    obj = bpy.context.active_object
    assert _grid_voxel_size(obj) == pytest.approx((2 * 16 / 12,) * 3)
    said = capsys.readouterr()
    assert f"Reading {plan}" in said.out + said.err  # told before the read, in the report
    level = bpy.ops.viewsel.import_volume(filepath=str(store), level=0)
    assert "FINISHED" in level and _grid_voxel_size(bpy.context.active_object) == pytest.approx((1.0, 1.0, 1.0))


def test_a_broken_store_is_one_error_and_nothing_made(tmp_path):
    store = write_ome_zarr(tmp_path / "broken.zarr", [BALL], chunks=(4, 4, 4))
    next(p for p in (store / "0").iterdir() if not p.name.startswith(".")).unlink()
    before = (len(bpy.data.objects), len(bpy.data.volumes))
    with pytest.raises(RuntimeError, match=r"holds 63 of its 64 chunks on disk"):
        bpy.ops.viewsel.import_volume(filepath=str(store))
    assert (len(bpy.data.objects), len(bpy.data.volumes)) == before
    assert not (tmp_path / "viewsel_volumes").exists() or not any((tmp_path / "viewsel_volumes").iterdir())
