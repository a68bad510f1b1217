# SPDX-License-Identifier: GPL-3.0-or-later
"""The density curve of a volume shader and the opacity it implies (no Blender: the scene reads the nodes)."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core import density
from blender_viewsel.core.errors import ViewselError


def test_voxel_opacity_is_beer_lambert_over_the_voxel():
    # Two voxels of half the size let through as much as one whole one.
    one = density.voxel_opacity(3.0, 0.1)
    half = density.voxel_opacity(3.0, 0.05)
    assert 1 - one == pytest.approx((1 - half) ** 2)
    assert one == pytest.approx(1 - np.exp(-0.3))
    assert density.voxel_opacity(-2.0, 1.0) == 0.0  # a negative density renders as none


def test_opacity_transfer_function_over_the_grid_values():
    values = density.grid_values((2.0, 6.0), 5)
    tf = density.opacity_transfer_function(values, 0.5 * values, 0.2, "material 'x'")
    assert tf.value_range == (2.0, 6.0) and tf.spec == "material 'x'"
    np.testing.assert_allclose([p for p, _ in tf.points], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose([a for _, a in tf.points], 1 - np.exp(-0.5 * values * 0.2))
    np.testing.assert_allclose(tf.opacity(np.array([2.0, 6.0], dtype=np.float32)), 1 - np.exp([-0.2, -0.6]), atol=1e-6)


def test_a_density_of_nothing_is_refused():
    with pytest.raises(ViewselError, match="the density is 0 at every grid value"):
        density.opacity_transfer_function(density.grid_values((0, 1), 3), 0.0, 1.0, "material 'm'")
    with pytest.raises(ViewselError, match="not a number"):
        density.opacity_transfer_function(density.grid_values((0, 1), 3), np.nan, 1.0, "material 'm'")
    opaque = density.opacity_transfer_function(density.grid_values((0, 1), 3), [0.0, 1.0, np.inf], 1.0, "m")
    assert opaque.points[-1][1] == 1.0  # an infinite density: a voxel nothing crosses


@pytest.mark.parametrize(
    "operation,a,b,c,want",
    [
        ("DIVIDE", 1.0, 0.0, 0.0, 0.0),  # Cycles' safe divide
        ("POWER", -2.0, 0.5, 0.0, 0.0),  # and safe power
        ("POWER", -2.0, 2.0, 0.0, 4.0),
        ("LOGARITHM", 8.0, 2.0, 0.0, 3.0),
        ("LOGARITHM", -1.0, 2.0, 0.0, 0.0),
        ("SQRT", -4.0, 0.0, 0.0, 0.0),
        ("MULTIPLY_ADD", 2.0, 3.0, 1.0, 7.0),
        ("GREATER_THAN", 0.6, 0.5, 0.0, 1.0),
        ("COMPARE", 0.5, 0.52, 0.05, 1.0),
        ("WRAP", 1.25, 1.0, 0.0, 0.25),
        ("PINGPONG", 1.25, 1.0, 0.0, 0.75),
        ("SNAP", 1.26, 0.25, 0.0, 1.25),
    ],
)
def test_math_as_cycles_does_it(operation, a, b, c, want):
    assert float(density.math(operation, a, b, c)) == pytest.approx(want)


def test_math_clamps_when_asked():
    assert float(density.math("MULTIPLY", 3.0, 2.0, 0.0, use_clamp=True)) == 1.0


def test_map_range_modes():
    x = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(density.map_range(x, 0, 1, 10, 20), [10, 10, 15, 20, 20])
    np.testing.assert_allclose(density.map_range(x, 0, 1, 10, 20, clamp=False), [0, 10, 15, 20, 30])
    np.testing.assert_allclose(density.map_range(x, 0, 1, 0, 1, steps=4, interpolation="STEPPED"),
                               [0, 0, 0.5, 1, 1])  # fmt: skip
    smooth = density.map_range(np.array([0.25]), 0, 1, 0, 1, interpolation="SMOOTHSTEP")
    assert float(smooth[0]) == pytest.approx(0.25 * 0.25 * (3 - 0.5))
    assert float(density.map_range(0.5, 1, 1, 3, 4)[()]) == 3.0  # an empty From range maps to To Min


def test_clamp_and_mix():
    np.testing.assert_allclose(density.clamp([0.0, 5.0], 3.0, 1.0, "RANGE"), [1.0, 3.0])
    np.testing.assert_allclose(density.clamp([0.0, 5.0], 3.0, 1.0, "MINMAX"), [1.0, 1.0])
    np.testing.assert_allclose(density.mix([0.25, 2.0], 0.0, 4.0), [1.0, 4.0])
    np.testing.assert_allclose(density.mix(np.array([0.5, 1.0]), np.zeros((2, 3)), np.ones((2, 3))),
                               [[0.5] * 3, [1.0] * 3])  # fmt: skip


def test_shader_extinctions_follow_cycles():
    grey = np.full(3, 0.5)
    # Principled Volume, black absorption colour: the density itself, whatever the colour.
    assert float(density.principled_extinction(2.0, grey, np.zeros(3))) == pytest.approx(2.0)
    assert float(density.principled_extinction(2.0, np.ones(3), np.zeros(3))) == pytest.approx(2.0)
    # A white absorption colour absorbs nothing: only the scattered share (the colour) is left.
    assert float(density.principled_extinction(2.0, grey, np.ones(3))) == pytest.approx(1.0)
    assert float(density.absorption_extinction(2.0, np.array([0.8, 0.8, 0.8]))) == pytest.approx(0.4)
    assert float(density.scatter_extinction(2.0, np.array([0.2, 0.4, 0.6]))) == pytest.approx(0.8)
    assert float(density.scatter_extinction(-1.0, grey)) == 0.0
    np.testing.assert_allclose(density.grey(np.array([[1.0, 1.0, 1.0]])), [1.0])
