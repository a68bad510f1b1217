# SPDX-License-Identifier: GPL-3.0-or-later
"""NetCDF-3 ``.nc`` / ``.cdf`` / ``.netcdf`` (scipy): a variable over (time, z, y, x) is a whole time series.

``--grid`` names the variable (default: the only 4D one). ``scale_factor``/``add_offset`` are applied;
``_FillValue``, ``missing_value`` and values outside ``valid_range``/``valid_min``/``valid_max`` are
missing, an error unless ``nan_as_zero``. A NetCDF file is never read as one volume.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ViewselError
from ..volume import VolumeData
from .common import Format, ReadOptions, check_file, describe_error, finish_volume


def _attribute(variable, name: str):
    value = variable._attributes.get(name)
    if isinstance(value, bytes):
        return value.decode("latin-1")
    if isinstance(value, np.ndarray):
        return value.ravel()
    return value


def _variable(handle, variable: str | None, path: Path):
    """(name, variable) of the 4D variable asked for, or the only one."""
    four_d = [name for name, v in handle.variables.items() if len(v.dimensions) == 4]
    if variable is None:
        if len(four_d) != 1:
            listing = ", ".join(four_d) or "none"
            raise ViewselError(f"pick a variable with --grid (4D variables: {listing})", path)
        variable = four_d[0]
    if variable not in handle.variables:
        raise ViewselError(f"no variable {variable!r} (4D variables: {', '.join(four_d) or 'none'})", path)
    var = handle.variables[variable]
    if len(var.dimensions) != 4:
        raise ViewselError(
            f"variable {variable!r} has dimensions ({', '.join(var.dimensions)}); a time series needs (time, z, y, x)",
            path,
        )
    return variable, var


def _values(var) -> np.ndarray:
    """The variable's values as float64, unpacked by its scale and offset, with NaN where they are missing."""
    raw = np.array(var.data)
    values = raw.astype(np.float64)
    missing = np.zeros(raw.shape, dtype=bool)
    for name in ("_FillValue", "missing_value"):
        fill = _attribute(var, name)
        if fill is not None:
            missing |= np.isin(raw, np.asarray(fill, dtype=raw.dtype).ravel())
    valid = _attribute(var, "valid_range")
    lo = valid[0] if valid is not None and len(valid) == 2 else _attribute(var, "valid_min")
    hi = valid[1] if valid is not None and len(valid) == 2 else _attribute(var, "valid_max")
    if lo is not None:
        missing |= raw < np.asarray(lo).ravel()[0]
    if hi is not None:
        missing |= raw > np.asarray(hi).ravel()[0]
    scale, offset = _attribute(var, "scale_factor"), _attribute(var, "add_offset")
    if scale is not None:
        values *= float(np.asarray(scale).ravel()[0])
    if offset is not None:
        values += float(np.asarray(offset).ravel()[0])
    values[missing] = np.nan
    return values


def read_netcdf(path, variable: str | None = None, nan_as_zero: bool = False) -> list[VolumeData]:
    """Steps of a NetCDF-3 variable (time, z, y, x): time is the first dimension, the rest become [x, y, z]."""
    from scipy.io import netcdf_file

    path = Path(os.fspath(path)).expanduser()
    check_file(path)
    try:
        handle = netcdf_file(str(path), "r", mmap=False)
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        raise ViewselError(f"cannot read as NetCDF-3 ({describe_error(e)})", path) from None
    try:
        variable, var = _variable(handle, variable, path)
        values = _values(var)
        dims = var.dimensions
    finally:
        handle.close()
    steps = []
    for i in range(values.shape[0]):
        notes: list[str] = []
        # NetCDF stores (time, level, lat, lon) with lon fastest: reversed, lon = x, lat = y, level = z.
        frame = np.ascontiguousarray(values[i].transpose(2, 1, 0))
        if np.isnan(frame).any() and not nan_as_zero:
            bad = int(np.isnan(frame).sum())
            raise ViewselError(
                f"{variable}[{dims[0]}={i}]: {bad} voxels are missing (fill or out of the valid range); "
                "pass --nan-as-zero to treat them as empty",
                path,
            )
        frame, empty = finish_volume(frame, path, nan_as_zero, notes)
        steps.append(
            VolumeData(data=frame, name=f"{variable}[{i}]", source=str(path), step=i, notes=tuple(notes), empty=empty)
        )
    return steps


def read_series(path: Path, options: ReadOptions) -> list[VolumeData]:
    return read_netcdf(path, options.grid, options.nan_as_zero)


FORMAT = Format(name="NetCDF-3", extensions=(".nc", ".cdf", ".netcdf"), read_series=read_series)
