# SPDX-License-Identifier: GPL-3.0-or-later
"""Render Stills (Cycles, tiny) and the contact sheet."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


def _pixels(path):
    image = bpy.data.images.load(str(path))
    pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    return image.size[:], pixels.reshape(image.size[1], image.size[0], 4)


def test_render_stills_and_contact_sheet(scored, tmp_path):
    obj, result = scored
    scene = bpy.context.scene
    props = scene.viewsel
    props.resolution, props.samples = 32, 2
    bpy.ops.viewsel.create_cameras()
    camera_before, engine_before = scene.camera, scene.render.engine
    folder = tmp_path / "stills"
    assert "FINISHED" in bpy.ops.viewsel.render_stills(directory=str(folder))
    stills = sorted(folder.glob("view_*.png"))
    assert [p.name for p in stills] == [f"view_{r:02d}.png" for r in range(1, len(result.representatives) + 1)]
    size, pixels = _pixels(stills[0])
    assert size == (32, 32)
    assert pixels[..., :3].max() > 0.1  # the volume shows: emission follows the ramp's density
    assert pixels[12:20, 12:20, :3].mean() > pixels[:3, :3, :3].mean()  # brighter in the middle than the corner
    sheet_size, _ = _pixels(folder / "contact_sheet.png")
    assert sheet_size[0] > 3 * 32 and sheet_size[1] > 32
    assert scene.camera == camera_before and scene.render.engine == engine_before  # put back


def test_render_needs_cameras(scored, tmp_path):
    with pytest.raises(RuntimeError, match="Create Cameras first"):
        bpy.ops.viewsel.render_stills(directory=str(tmp_path))
