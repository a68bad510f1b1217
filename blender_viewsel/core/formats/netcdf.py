# SPDX-License-Identifier: GPL-3.0-or-later
"""NetCDF-3 ``.nc`` / ``.cdf`` / ``.netcdf`` (scipy): a variable over (time, z, y, x) is a whole time series.

``--grid`` names the variable (default: the only 4D one). ``scale_factor``/``add_offset`` are applied;
``_FillValue``, ``missing_value`` and values outside ``valid_range``/``valid_min``/``valid_max`` are
missing, an error unless ``nan_as_zero``. A NetCDF file is never read as one volume.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import ViewselError
from ..paths import os_error
from ..volume import VolumeData
from .common import (
    OPTION_MARK,
    Format,
    ReadOptions,
    check_file,
    describe_error,
    finish_volume,
    library_messages,
    option_error,
    user_path,
)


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
            raise option_error("grid", f"pick a variable with {OPTION_MARK} (4D variables: {listing})", path)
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


class _ClampedReader(io.BufferedReader):
    """A file whose reads never ask for more than it holds: a damaged length allocates nothing."""

    def __init__(self, raw: io.FileIO):
        super().__init__(raw)
        self.size = os.fstat(raw.fileno()).st_size

    def read(self, size: int | None = -1) -> bytes:
        if size is not None and size > 0:
            size = min(size, max(0, self.size - self.tell()))
        return super().read(size)


def _open(path: Path):
    """scipy's handle on a NetCDF-3 file, reading a header's lengths and a variable's size with care.

    NOTE: mapped, not read: without mmap scipy reads every variable at open, allocating whatever size
    the header claims (a damaged 600-byte file asked for 1 GiB). A mapped variable the file is too short
    for fails at open instead, and _values copies the one variable out of the map. The header's own
    lengths (names, attributes) are read through _ClampedReader for the same reason.
    """
    from scipy.io import netcdf_file

    try:
        reader = _ClampedReader(io.FileIO(path, "r"))
    except OSError as error:
        raise os_error(error, path, "cannot read") from None
    try:
        return netcdf_file(reader, "r", mmap=True)
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        reader.close()
        raise ViewselError(f"cannot read as NetCDF-3 ({describe_error(e)})", path) from None


def _read_variable(path: Path, variable: str | None) -> tuple[str, np.ndarray, tuple[str, ...]]:
    """(name, values, dimensions) of the variable asked for, copied out of the file."""
    handle = _open(path)
    try:
        variable, var = _variable(handle, variable, path)
        return variable, _values(var), var.dimensions
    except ViewselError:
        raise
    except Exception as e:  # noqa: BLE001 - a damaged attribute or variable is a bad file
        raise ViewselError(f"cannot read as NetCDF-3 ({describe_error(e)})", path) from None
    finally:
        with warnings.catch_warnings():
            # Views of the map may outlive close() in a traceback; the map closes when they go.
            warnings.filterwarnings("ignore", "Cannot close a netcdf_file", RuntimeWarning)
            handle.close()


def read_netcdf(path, variable: str | None = None, nan_as_zero: bool = False) -> list[VolumeData]:
    """Steps of a NetCDF-3 variable (time, z, y, x): time is the first dimension, the rest become [x, y, z]."""
    path = user_path(path)
    check_file(path)
    said: list[str] = []
    with library_messages(said, FORMAT.library):
        variable, values, dims = _read_variable(path, variable)
    steps = []
    for i in range(values.shape[0]):
        notes = list(said)
        # NetCDF stores (time, level, lat, lon) with lon fastest: reversed, lon = x, lat = y, level = z.
        frame = np.ascontiguousarray(values[i].transpose(2, 1, 0))
        if np.isnan(frame).any() and not nan_as_zero:
            bad = int(np.isnan(frame).sum())
            raise option_error(
                "nan_as_zero",
                f"{variable}[{dims[0]}={i}]: {bad} voxels are missing (fill or out of the valid range); "
                f"{OPTION_MARK} treats them as empty",
                path,
            )
        frame, empty = finish_volume(frame, path, nan_as_zero, notes)
        steps.append(
            VolumeData(data=frame, name=f"{variable}[{i}]", source=str(path), step=i, notes=tuple(notes), empty=empty)
        )
    return steps


def read_series(path: Path, options: ReadOptions) -> list[VolumeData]:
    return read_netcdf(path, options.grid, options.nan_as_zero)


FORMAT = Format(name="NetCDF-3", extensions=(".nc", ".cdf", ".netcdf"), library="scipy", read_series=read_series)
