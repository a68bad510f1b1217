# SPDX-License-Identifier: GPL-3.0-or-later
""".npy: round trips, axis order, 4D steps and bad arrays."""

from __future__ import annotations

import numpy as np
import pytest
from ramps import assert_ramp, expect_error, ramp, ramp4

from blender_viewsel.core.formats import read_volume


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16, np.int8, bool])
def test_npy_round_trip(tmp_path, dtype):
    p = tmp_path / "ramp.npy"
    data = ramp(dtype=np.float64)
    if dtype is np.int8:
        data = data % 100
    elif dtype is bool:
        data = data % 2
    np.save(p, data.astype(dtype))
    v = read_volume(p)
    np.testing.assert_array_equal(v.data, data.astype(dtype).astype(np.float32))
    assert v.spacing == (1.0, 1.0, 1.0) and v.name == "ramp" and v.source == str(p) and v.step is None


def test_npy_fortran_order_and_upper_case_extension(tmp_path):
    p = tmp_path / "RAMP.NPY"
    with open(p, "wb") as f:  # np.save(path) would append ".npy" to a name ending in ".NPY"
        np.save(f, np.asfortranarray(ramp()))
    v = read_volume(p)
    assert_ramp(v)
    assert v.name == "RAMP"


def test_npy_time_series(tmp_path):
    p = tmp_path / "series.npy"
    np.save(p, ramp4())
    assert read_volume(p).step == 0
    assert_ramp(read_volume(p), 0)
    v = read_volume(p, step=2)
    assert_ramp(v, 2000)
    assert v.step == 2
    expect_error(p, r"--step 3 is out of range.*3 steps \(0\.\.2\)", step=3)


def test_npy_step_on_3d_file(tmp_path):
    p = tmp_path / "v.npy"
    np.save(p, ramp())
    assert read_volume(p, step=0).step is None
    expect_error(p, "not a time series", step=1)


@pytest.mark.parametrize(
    "array, match",
    [
        (np.zeros((4, 5)), "3D"),
        (np.zeros((2, 2, 2, 2, 2)), "3D"),
        (np.zeros((0, 5, 6)), "empty"),
        (np.zeros((2, 3, 4), dtype=np.complex64), "real number"),
        (np.zeros((2, 3, 4), dtype="U3"), "real number"),
    ],
)
def test_npy_bad_arrays(tmp_path, array, match):
    p = tmp_path / "bad.npy"
    np.save(p, array)
    expect_error(p, match)


def test_npy_pickled_objects_refused(tmp_path):
    p = tmp_path / "objects.npy"
    np.save(p, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    expect_error(p, "cannot read as .npy")


def test_npy_truncated_and_garbage(tmp_path):
    p = tmp_path / "cut.npy"
    np.save(p, ramp())
    p.write_bytes(p.read_bytes()[:-7])
    expect_error(p, "cannot read as .npy")
    g = tmp_path / "garbage.npy"
    g.write_bytes(b"this is not numpy" * 20)
    expect_error(g, "cannot read as .npy")
