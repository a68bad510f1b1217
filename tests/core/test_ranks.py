# SPDX-License-Identifier: GPL-3.0-or-later
"""``--render-views``: views by entropy rank among all views, and the option's checks."""

from __future__ import annotations

import pytest

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.ranks import entropy_order, views_at_ranks
from blender_viewsel.core.result import Result, ViewRecord
from blender_viewsel.core.settings import StillsOptions


def _result(entropies) -> Result:
    views = [ViewRecord(direction=[0.0, 0.0, 1.0], entropy=h, likelihood=0.0, instability=0.0, partition=0)
             for h in entropies]  # fmt: skip
    return Result("x.npy", [2, 2, 2], [1.0] * 3, {}, "numpy", views, [0], 0)


def test_ranks_count_from_the_best_view_and_last_is_the_worst():
    result = _result([3.0, 5.0, 1.0, 5.0, 4.0])
    assert entropy_order(result) == [1, 3, 4, 0, 2]  # ties keep the lower index first
    assert views_at_ranks(result, "1, 3,last") == [(1, 1), (3, 4), (5, 2)]
    assert views_at_ranks(result, "2,2") == [(2, 3)]
    for bad in ("0", "6", "x", "1,,2"):
        with pytest.raises(ViewselError, match="--render-views takes ranks from 1"):
            views_at_ranks(result, bad)


def test_the_option_is_checked_before_any_work():
    StillsOptions(render_views="1,64,last").check_values()
    with pytest.raises(ViewselError, match="--render-views"):
        StillsOptions(render_views="best").check_values()


def test_the_quality_sets_what_is_left_auto():
    assert (StillsOptions().size(), StillsOptions().sample_count()) == ((1280, 720), 32)
    full = StillsOptions(quality="full")
    assert (full.size(), full.sample_count()) == ((1920, 1080), 64)
    assert StillsOptions(quality="full", resolution=640, samples=8).size() == (640, 360)
