# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume file formats: one module each, listed once in ``FORMATS``; every format-specific answer comes from here.

Every reader gives float32 arrays indexed ``data[x, y, z]`` (C-contiguous), with x the fastest-varying
axis on disk. A 4D file is a time series; ``step`` picks one frame. Every bad input raises
``ViewselError`` naming the file.

The file's orientation (axis flips, rotations in a NIfTI affine, NRRD space directions, VDB transform)
is not applied: object space is the index grid scaled by the voxel spacing and shifted by the origin.
A note says so when a file had such an orientation.

A new format is a module that declares ``FORMAT = Format(...)`` (see ``common.Format``) and one entry
in ``FORMATS``; the import dialog's filter, the command line's help and series detection follow.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ViewselError
from ..paths import os_error
from ..volume import VolumeData
from . import netcdf, nifti, npy, nrrd, raw, vdb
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

FORMATS: tuple[Format, ...] = (vdb.FORMAT, npy.FORMAT, nrrd.FORMAT, nifti.FORMAT, raw.FORMAT, netcdf.FORMAT)

# What read_volume reads: the formats that hold one volume (or one step of a 4D file) per read.
SUPPORTED_EXTENSIONS = tuple(ext for f in FORMATS if f.read is not None for ext in f.extensions)
# The import dialog's filter_glob.
FILE_FILTER = ";".join(f"*{ext}" for ext in SUPPORTED_EXTENSIONS)


def _match(path: Path) -> tuple[Format, str] | None:
    name = path.name.lower()
    # Longest first, so ".nii.gz" wins over any shorter match.
    found = [(len(ext), ext, f) for f in FORMATS for ext in f.extensions if name.endswith(ext)]
    if not found:
        return None
    _, ext, fmt = max(found, key=lambda item: item[0])
    return fmt, ext


def format_of(path) -> Format | None:
    """The format a file name says (``.nii.gz`` before ``.gz``), or None."""
    match = _match(Path(os.fspath(path)))
    return None if match is None else match[0]


def volume_extension(path: Path) -> str:
    """The format's extension that ``path`` ends with (lower case), else its last suffix."""
    match = _match(path)
    return path.suffix.lower() if match is None else match[1]


def is_series_file(path) -> bool:
    """Whether the file's format holds a whole time series (NetCDF), read only by ``series.read_series``."""
    fmt = format_of(path)
    return fmt is not None and fmt.read_series is not None


def _volume_format(path: Path) -> Format:
    fmt = format_of(path)
    if fmt is None or fmt.read is None:
        ext = volume_extension(path)
        supported = ", ".join(SUPPORTED_EXTENSIONS)
        raise ViewselError(f"unknown volume format {ext or '(no extension)'!r}; supported: {supported}", path)
    return fmt


def _stem(path: Path) -> str:
    ext = volume_extension(path)
    return path.name[: -len(ext)] if ext and path.name.lower().endswith(ext) else path.stem


def read_volume(
    path,
    *,
    grid: str | None = None,
    step: int | None = None,
    shape=None,
    dtype=None,
    nan_as_zero: bool = False,
) -> VolumeData:
    """Read one volume (or one step of a 4D time series) from ``path``.

    ``grid`` picks a VDB grid, ``step`` a frame of a 4D file, ``shape``/``dtype`` describe a .raw file.
    NaN/Inf voxels are an error unless ``nan_as_zero``, which sets them to the lowest finite value.
    """
    path = user_path(path)
    check_file(path)
    if step is not None and (not isinstance(step, (int, np.integer)) or isinstance(step, bool) or step < 0):
        raise option_error("step", f"{OPTION_MARK} must be a non-negative integer, got {step!r}", path)
    fmt = _volume_format(path)
    notes: list[str] = []
    try:
        with library_messages(notes, fmt.library):
            frame = fmt.read(path, step, ReadOptions(grid, shape, dtype, nan_as_zero), notes)
    except OSError as error:  # the file went away, or cannot be opened, between the check and the read
        raise os_error(error, path, "cannot read") from None
    data, empty = finish_volume(frame.data, path, nan_as_zero, notes)
    return VolumeData(
        empty=empty,
        data=data,
        spacing=frame.spacing,
        name=_stem(path),
        source=str(path),
        step=frame.step,
        origin=tuple(float(o) for o in frame.origin),
        notes=tuple(notes),
    )


def time_steps(path) -> int | None:
    """The length of a volume file's time axis, from its header only; None when it holds one 3D volume."""
    path = user_path(path)
    check_file(path)
    fmt = _volume_format(path)
    if fmt.time_steps is None:
        return None
    try:
        with library_messages([], fmt.library):  # a header read for counting has nothing to tell
            return fmt.time_steps(path)
    except (ViewselError, ModuleNotFoundError):  # a missing reader library: told with what to install
        raise
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read the header ({describe_error(e)})", path) from None


def count_steps(path) -> int:
    """How many steps ``read_volume(path, step=...)`` accepts: the 4th axis of a 4D file, else 1.

    Reads headers only (a memory map for .npy), so it is cheap on big series.
    """
    steps = time_steps(path)
    return 1 if steps is None else steps


def read_one_volume(path, **kw) -> VolumeData:
    """``read_volume``, refusing a file of several steps without ``step``: never its first step in silence."""
    if kw.get("step") is None and (steps := count_steps(path)) > 1:
        raise option_error("step", f"the file holds {steps} time steps; pick one with {OPTION_MARK}", path)
    return read_volume(path, **kw)


def read_importance(path, like: VolumeData, **kw) -> VolumeData:
    """Read a per-voxel importance volume matching ``like``'s shape; values must be >= 0. An empty voxel
    (NaN or Inf, read with ``nan_as_zero``) weighs 0."""
    if kw.get("step") is None and (steps := count_steps(path)) > 1:
        raise ViewselError(f"the importance file holds {steps} time steps: it must be one volume on the volume's grid",
                           path)  # fmt: skip
    volume = read_volume(path, **kw)
    if volume.empty is not None:
        volume.data[volume.empty] = 0.0  # not the lowest finite value that a volume's empty voxel takes
    if volume.shape != like.shape:
        raise ViewselError(f"importance volume has shape {volume.shape}, but the volume has shape {like.shape}", path)
    negative = int(np.count_nonzero(volume.data < 0))
    if negative:
        raise ViewselError(f"importance must be >= 0, but {negative} voxels are negative", path)
    return volume


def _either(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def volume_help() -> str:
    """The command line's help for its volume argument."""
    files = ", ".join(f"{f.name} {' '.join(f.extensions)}" for f in FORMATS if f.read is not None)
    four_d = _either([f.name for f in FORMATS if f.time_steps is not None])
    whole = _either([f"{f.name} ({' '.join(f.extensions)})" for f in FORMATS if f.read_series is not None])
    series = f"several files, a folder, a numbered sequence, a 4D {four_d} file, or a {whole} file"
    return f"{files}; a time series: {series}"
