# SPDX-License-Identifier: GPL-3.0-or-later
"""NetCDF-3: a variable over (time, z, y, x) read whole as a series; packing, fill values, variable choice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blender_viewsel.core import series
from blender_viewsel.core.errors import ViewselError

DATA = Path(__file__).resolve().parents[3] / "data"


def test_netcdf_variable_with_time(tmp_path):
    from scipy.io import netcdf_file

    path = DATA / "contour.cdf"
    assert series.is_series(path)
    steps = series.read_series(path, grid="T")
    assert len(steps) == 7 and steps[0].shape == (36, 33, 10)  # lon, lat, level
    with netcdf_file(str(path), "r", mmap=False) as handle:
        raw = np.array(handle.variables["T"].data)
    np.testing.assert_array_equal(steps[4].data, raw[4].transpose(2, 1, 0))
    assert 150 < steps[0].data.min() < steps[0].data.max() < 350  # kelvin
    with pytest.raises(ViewselError, match="pick a variable with --grid"):
        series.read_series(path)
    with pytest.raises(ViewselError, match="a time series needs"):
        series.read_series(path, grid="Psl")


def test_netcdf_scale_offset_and_fill(tmp_path):
    from scipy.io import netcdf_file

    path = tmp_path / "packed.nc"
    with netcdf_file(str(path), "w") as handle:
        for name, size in (("time", 2), ("z", 2), ("y", 3), ("x", 4)):
            handle.createDimension(name, size)
        var = handle.createVariable("rho", "h", ("time", "z", "y", "x"))
        values = np.arange(48, dtype=np.int16).reshape(2, 2, 3, 4)
        values[1, 0, 0, 0] = -1
        var[:] = values
        var.scale_factor = 0.5
        var.add_offset = 10.0
        var._FillValue = np.int16(-1)
    with pytest.raises(ViewselError, match=r"rho\[time=1\]: 1 voxels are missing"):
        series.read_series(path)
    steps = series.read_series(path, nan_as_zero=True)
    assert steps[0].data[3, 2, 1] == pytest.approx(10.0 + 0.5 * values[0, 1, 2, 3])
    assert steps[1].data[0, 0, 0] == steps[1].data.min()
    assert steps[1].notes
