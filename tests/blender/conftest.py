# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender tier: the bpy module, a fresh file and the add-on registered (from the source tree) per test."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="the Blender tier needs the bpy module (pip install bpy)")

import blender_viewsel  # noqa: E402


def sphere_volume(n: int = 24, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A soft ball with a denser off-centre lump, so that views differ."""
    g = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2
    r = np.sqrt((g**2).sum(axis=0))
    ball = np.clip(1.0 - r / (0.45 * n), 0.0, 1.0)
    lump_centre = (
        np.array([0.25 * n, 0.0, 0.1 * n], dtype=np.float32)[:, None, None, None]
        + np.asarray(offset, dtype=np.float32)[:, None, None, None]
    )
    lump = np.exp(-(((g - lump_centre) ** 2).sum(axis=0)) / (0.08 * n) ** 2)
    return (0.6 * ball + lump).astype(np.float32)


@pytest.fixture(autouse=True)
def blender_file(tmp_path):
    """An empty file saved in tmp_path (so imports write their .vdb beside it), with the add-on on."""
    bpy.ops.wm.read_homefile(use_empty=True)
    blender_viewsel.register()
    blend = tmp_path / "test.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    yield blend
    blender_viewsel.unregister()
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture
def ball_npy(tmp_path):
    path = tmp_path / "ball.npy"
    np.save(path, sphere_volume())
    return path


@pytest.fixture
def fast_settings():
    """Few views and numpy: a whole evaluation in well under a second."""
    props = bpy.context.scene.viewsel
    props.sphere = "octahedron:1"
    props.partitions = 3
    props.backend = "numpy"
    return props


@pytest.fixture
def scored(ball_npy, fast_settings):
    """A ball imported and evaluated: (volume object, Result)."""
    from blender_viewsel.scene import stored

    assert "FINISHED" in bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    obj = bpy.context.active_object
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()
    return obj, stored.stored_result(bpy.context.scene)
