# SPDX-License-Identifier: GPL-3.0-or-later
""".raw: the caller's shape and type, x fastest on disk, and every bad layout."""

from __future__ import annotations

import numpy as np
import pytest
from ramps import SHAPE, assert_ramp, expect_error, peak_allocation, ramp

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import common, read_volume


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
    expect_error(p, "needs --shape: X,Y,Z")
    expect_error(p, "needs --dtype: its element type", shape=SHAPE)
    expect_error(p, "needs --shape: X,Y,Z", dtype="float32")
    expect_error(p, "is 480 bytes, but .* needs 240 bytes", shape=SHAPE, dtype="<u2")
    expect_error(p, "is 480 bytes, but .* needs 960 bytes", shape=SHAPE, dtype="float64")
    expect_error(p, "unknown --dtype", shape=SHAPE, dtype="floaty")
    expect_error(p, "not a real number", shape=SHAPE, dtype="complex64")
    expect_error(p, "three positive integers", shape=(4, 5), dtype="float32")
    expect_error(p, "three positive integers", shape="4,0,120", dtype="float32")
    expect_error(p, "three positive integers", shape="a,b,c", dtype="float32")


@pytest.mark.parametrize("dtype", ["(2,3", "(999999999999,)f4", "(2,)f4", "i4,i4", "V0", ""])
def test_raw_dtypes_numpy_refuses_or_that_hold_no_number(tmp_path, dtype):
    # '(2,3' is a SyntaxError and '(999999999999,)f4' a ValueError inside numpy's parser.
    p = tmp_path / "ramp.raw"
    ramp().tofile(p)
    expect_error(p, "--dtype", shape=SHAPE, dtype=dtype)


def test_raw_too_big_for_memory_is_refused_before_reading(tmp_path, monkeypatch):
    # A sparse 128 MiB file: a dense read would need its bytes and a float32 copy, more than is free.
    p = tmp_path / "big.raw"
    with open(p, "wb") as handle:
        handle.truncate(512**3)
    monkeypatch.setattr(common, "available_memory", lambda: 256 << 20)
    error, peak = peak_allocation(lambda: read_volume(p, shape=(512, 512, 512), dtype="uint8"))
    assert isinstance(error, ViewselError), error
    assert "big.raw" in str(error) and "too large to read" in str(error) and "free" in str(error)
    assert peak < 16 << 20
