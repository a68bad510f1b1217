# SPDX-License-Identifier: GPL-3.0-or-later
""".raw: the caller's shape and type, x fastest on disk, and every bad layout."""

from __future__ import annotations

import numpy as np
import pytest
from ramps import SHAPE, assert_ramp, expect_error, ramp

from blender_viewsel.core.formats import read_volume


@pytest.mark.parametrize("dtype", ["uint8", "<u2", "float32", ">f4"])
def test_raw_round_trip(tmp_path, dtype):
    p = tmp_path / "ramp.raw"
    expected = ramp() % 256 if dtype == "uint8" else ramp()
    # x fastest on disk: write the [z, y, x] C-order array.
    expected.astype(dtype).transpose(2, 1, 0).tofile(p)
    v = read_volume(p, shape=SHAPE, dtype=dtype)
    np.testing.assert_array_equal(v.data, expected)
    assert v.data[1, 0, 0] == 1 and v.data[0, 1, 0] == 10 and v.data[0, 0, 1] == 100
    assert v.spacing == (1.0, 1.0, 1.0) and v.name == "ramp"


def test_raw_shape_as_string(tmp_path):
    p = tmp_path / "ramp.raw"
    ramp().transpose(2, 1, 0).tofile(p)
    assert_ramp(read_volume(p, shape="4,5,6", dtype="float32"))
    assert_ramp(read_volume(p, shape="4x5x6", dtype="float32"))


def test_raw_errors(tmp_path):
    p = tmp_path / "ramp.raw"
    ramp().transpose(2, 1, 0).tofile(p)
    expect_error(p, "--shape X,Y,Z --dtype")
    expect_error(p, "--shape X,Y,Z --dtype", shape=SHAPE)
    expect_error(p, "--shape X,Y,Z --dtype", dtype="float32")
    expect_error(p, "is 480 bytes, but .* needs 240 bytes", shape=SHAPE, dtype="<u2")
    expect_error(p, "is 480 bytes, but .* needs 960 bytes", shape=SHAPE, dtype="float64")
    expect_error(p, "unknown --dtype", shape=SHAPE, dtype="floaty")
    expect_error(p, "not a real number", shape=SHAPE, dtype="complex64")
    expect_error(p, "three positive integers", shape=(4, 5), dtype="float32")
    expect_error(p, "three positive integers", shape="4,0,120", dtype="float32")
    expect_error(p, "three positive integers", shape="a,b,c", dtype="float32")
