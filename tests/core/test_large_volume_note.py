# SPDX-License-Identifier: GPL-3.0-or-later
"""A volume past 256^3 scored whole is told up front that it takes a while, and what copy would not."""

from __future__ import annotations

import numpy as np

from blender_viewsel import api
from blender_viewsel.core import preparation
from blender_viewsel.core.settings import Settings


def test_a_large_volume_is_told_before_the_work_with_advice_that_names_the_option():
    note = preparation.size_note((512, 512, 512), Settings())
    assert str(note) == (
        "512x512x512 is 134M voxels, scored whole: expect a minute or more on a CPU; --max-resolution 256 scores a "
        "copy 8 times smaller"
    )
    assert str(note.named(lambda option: option.label)).endswith("Max Resolution 256 scores a copy 8 times smaller")
    assert preparation.size_note((256, 256, 256), Settings()) is None  # 2^24 voxels: seconds
    assert preparation.size_note((512, 512, 512), Settings(max_resolution=512)) is None  # asked for: no nagging


def test_the_note_comes_first_through_the_api(monkeypatch):
    monkeypatch.setattr(preparation, "LARGE_VOXELS", 10**3)  # a small volume stands in for a large one
    said = []
    api.evaluate(np.random.default_rng(0).random((12, 12, 12), dtype=np.float32), views=8, backend="numpy",
                 log=said.append)  # fmt: skip
    assert (
        said[0].startswith("note: 12x12x12 is 0M voxels, scored whole: expect a minute or more")
        and "--max-resolution" in said[0]
    )
