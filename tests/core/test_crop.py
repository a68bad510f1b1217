# SPDX-License-Identifier: GPL-3.0-or-later
"""``--crop``: a box of the volume is what is scored (and, in the scene, what renders), in the same object space."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blender_viewsel.cli import main
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import read_volume
from blender_viewsel.core.volume import VolumeData, crop_bounds, cropped


def test_crop_bounds_take_voxels_or_fractions():
    assert crop_bounds("10,90,0,50,5,161", (103, 94, 161)) == (slice(10, 90), slice(0, 50), slice(5, 161))
    assert crop_bounds("0.0,0.5,0.25,1.0,0,200", (100, 40, 161)) == (slice(0, 50), slice(10, 40), slice(0, 161))
    for bad in ("1,2,3", "a,b,c,d,e,f", "5,5,0,1,0,1", "0,1,0,1,0,nan"):
        with pytest.raises(ViewselError, match="--crop"):
            crop_bounds(bad, (10, 10, 10))


def test_a_cropped_volume_keeps_its_object_space():
    data = np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4)
    volume = VolumeData(data, spacing=(0.5, 1.0, 2.0), origin=(1.0, 2.0, 3.0))
    part = cropped(volume, "2,5,1,3,0,4")
    assert part.shape == (3, 2, 4) and np.array_equal(part.data, data[2:5, 1:3, :])
    assert part.origin == (2.0, 3.0, 3.0) and part.spacing == volume.spacing
    assert "cropped to voxels 2:5, 1:3, 0:4 of 6x5x4" in part.notes[-1]
    assert cropped(volume, None) is volume


def test_the_command_line_scores_only_the_box(tmp_path):
    data = np.zeros((20, 20, 20), dtype=np.float32)
    data[2:6, 2:6, 2:6] = 1.0  # a "headrest" the crop cuts away
    data[10:18, 8:16, 8:16] = 0.7
    path = tmp_path / "scan.npy"
    np.save(path, data)
    out = tmp_path / "r.json"
    argv = ["evaluate", str(path), "--crop", "8,20,0.0,1.0,0,20", "--views", "8", "--backend", "numpy", "--json"]
    assert main([*argv, str(out)], log=lambda *a, **k: None) == 0
    result = json.loads(out.read_text())
    assert result["shape"] == [12, 20, 20] and result["center"][0] == pytest.approx(8 + 5.5)
    outline = np.array(result["outline"])
    assert outline[:, 0].min() == pytest.approx(9.5) and outline[:, 0].max() == pytest.approx(17.5)
    assert read_volume(path, crop="8,20,0,20,0,20").shape == (12, 20, 20)
    with pytest.raises(ViewselError, match=r"scan.npy: --crop 30,40,0,1,0,1 leaves nothing of axis x"):
        read_volume(path, crop="30,40,0,1,0,1")
