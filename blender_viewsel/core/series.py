# SPDX-License-Identifier: GPL-3.0-or-later
"""Time series of volumes: which inputs are one, and reading them as a list of steps.

A series is any of: several files given together, a folder of volume files,
a numbered sequence (``smoke_0001.vdb`` with its siblings ``smoke_0002.vdb``
..., or the pattern ``smoke_####.vdb`` / ``smoke_%04d.vdb``, the way Blender
names volume sequences), a 4D .npy/.nrrd/.nii(.gz) file, or a NetCDF variable
with a time dimension (``--grid`` names the variable). ``read_series`` gives
one ``VolumeData`` per step (``step`` = its position, 0-based); every step has
the same grid shape, and a series has at least two steps.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from . import readers
from .errors import ViewselError
from .volume import VolumeData

NETCDF_EXTENSIONS = (".nc", ".cdf", ".netcdf")
_FOUR_D_EXTENSIONS = (".npy", ".nrrd", ".nhdr", ".nii", ".nii.gz")
# The last run of digits in a file name is its frame number (Blender's rule for sequences too).
_NUMBERED = re.compile(r"^(.*?)(\d+)(\D*)$")
_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")


def natural_key(name: str) -> list:
    """Sort key that orders ``step_2`` before ``step_10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def volume_extension(path: Path) -> str:
    name = path.name.lower()
    for ext in NETCDF_EXTENSIONS:
        if name.endswith(ext):
            return ext
    return readers.volume_extension(path)


def _split_number(path: Path) -> tuple[str, str, str] | None:
    """(prefix, digits, suffix) of a file name whose stem ends in a frame number, else None."""
    ext = volume_extension(path)
    stem = path.name[: len(path.name) - len(ext)] if ext else path.name
    match = _NUMBERED.match(stem)
    if not match or match.group(3):
        return None
    return match.group(1), match.group(2), ext


def _pattern(path: Path) -> tuple[str, str] | None:
    """(prefix, suffix) of ``name_####.ext`` or ``name_%04d.ext``, else None."""
    name = path.name
    for regex in (_HASHES, _PRINTF):
        found = list(regex.finditer(name))
        if len(found) == 1:
            return name[: found[0].start()], name[found[0].end() :]
    return None


def _numbered_siblings(folder: Path, prefix: str, suffix: str) -> dict[int, Path]:
    """Frame number -> file for every ``prefix<digits>suffix`` in ``folder``."""
    regex = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(suffix) + "$")
    frames: dict[int, Path] = {}
    try:
        entries = sorted(os.listdir(folder))
    except OSError as error:
        raise ViewselError(f"cannot list the folder ({error.strerror})", folder) from None
    for entry in entries:
        match = regex.match(entry)
        if match and (folder / entry).is_file():
            frames.setdefault(int(match.group(1)), folder / entry)
    return frames


def sequence_files(path) -> list[Path]:
    """The files of the numbered sequence ``path`` belongs to (or names by a pattern), in frame order.

    A gap in the frame numbers is an error that names the first missing frame's file.
    """
    path = Path(os.fspath(path)).expanduser()
    folder = path.parent
    pattern = _pattern(path)
    if pattern is not None:
        prefix, suffix = pattern
    else:
        parts = _split_number(path)
        if parts is None:
            raise ViewselError("not a numbered sequence (the file name has no frame number)", path)
        prefix, _, suffix = parts
    frames = _numbered_siblings(folder, prefix, suffix)
    if not frames:
        raise ViewselError("no files of this sequence exist", path)
    numbers = sorted(frames)
    missing = sorted(set(range(numbers[0], numbers[-1] + 1)) - set(numbers))
    if missing:
        width = len(frames[numbers[0]].name) - len(prefix) - len(suffix)
        name = f"{prefix}{missing[0]:0{width}d}{suffix}"
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ViewselError(
            f"frame {missing[0]} of the sequence {numbers[0]}..{numbers[-1]} is missing: no {name}{more}", folder
        )
    return [frames[n] for n in numbers]


def frame_number(path) -> int | None:
    """The frame number at the end of a file's stem (``smoke_0012.vdb`` -> 12), else None."""
    parts = _split_number(Path(os.fspath(path)))
    return None if parts is None else int(parts[1])


def _folder_files(folder: Path) -> list[Path]:
    files = [
        folder / entry
        for entry in os.listdir(folder)
        if (folder / entry).is_file() and readers.volume_extension(folder / entry) in readers.SUPPORTED_EXTENSIONS
    ]
    if not files:
        raise ViewselError(f"no volume files ({', '.join(readers.SUPPORTED_EXTENSIONS)}) in the folder", folder)
    kinds = sorted({readers.volume_extension(f) for f in files})
    if len(kinds) > 1:
        raise ViewselError(f"the folder mixes volume formats ({', '.join(kinds)}); keep one per series", folder)
    return sorted(files, key=lambda f: natural_key(f.name))


def _step_count_4d(path: Path) -> int | None:
    """Number of steps of a 4D file read from its header only; None when it is 3D or unreadable."""
    ext = readers.volume_extension(path)
    try:
        if ext == ".npy":
            shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
        elif ext in (".nrrd", ".nhdr"):
            import nrrd

            shape = tuple(nrrd.read_header(str(path))["sizes"])
        elif ext in (".nii", ".nii.gz"):
            import nibabel

            shape = tuple(nibabel.load(str(path)).shape)
            while len(shape) > 4 and shape[-1] == 1:
                shape = shape[:-1]
        else:
            return None
    except Exception:  # noqa: BLE001 - unreadable here; read_volume gives the real error later
        return None
    if len(shape) != 4:
        return None
    if ext in (".nrrd", ".nhdr"):
        return None if not shape else _nrrd_time_length(path, shape)
    return int(shape[-1])


def _nrrd_time_length(path: Path, shape: tuple) -> int:
    # The reader takes the one non-spatial axis as time (else the last); read one frame to learn which.
    probe = readers.read_volume(path, step=0)
    spatial = list(probe.shape)
    for axis in range(4):
        if list(shape[:axis]) + list(shape[axis + 1 :]) == spatial:
            return int(shape[axis])
    return int(shape[-1])


def is_series(path, grid: str | None = None) -> bool:
    """Whether ``path`` alone names a time series (see the module docstring)."""
    path = Path(os.fspath(path)).expanduser()
    if path.is_dir():
        return True
    if volume_extension(path) in NETCDF_EXTENSIONS:
        return True
    if _pattern(path) is not None and not path.exists():
        return True
    if not path.is_file():
        return False
    ext = readers.volume_extension(path)
    if ext in _FOUR_D_EXTENSIONS and _step_count_4d(path) is not None:
        return True
    parts = _split_number(path)
    if parts is not None:
        prefix, _, suffix = parts
        return len(_numbered_siblings(path.parent, prefix, suffix)) > 1
    return False


def read_series(
    paths,
    *,
    grid: str | None = None,
    shape=None,
    dtype=None,
    nan_as_zero: bool = False,
) -> list[VolumeData]:
    """Read a time series; ``paths`` is one path (folder, sequence, 4D file, NetCDF) or several files.

    Several files, and the files of a folder, are taken in natural order (``t2`` before ``t10``).
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [Path(os.fspath(p)).expanduser() for p in paths]
    if not paths:
        raise ViewselError("no volume files given")
    kw = dict(grid=grid, shape=shape, dtype=dtype, nan_as_zero=nan_as_zero)
    if len(paths) > 1:
        files = sorted(paths, key=lambda p: natural_key(str(p)))
        steps = [readers.read_volume(f, **kw) for f in files]
    else:
        steps = _read_one(paths[0], kw)
    return check_steps(steps, paths[0])


def _read_one(path: Path, kw: dict) -> list[VolumeData]:
    if path.is_dir():
        return [readers.read_volume(f, **kw) for f in _folder_files(path)]
    if volume_extension(path) in NETCDF_EXTENSIONS:
        return read_netcdf(path, kw["grid"], kw["nan_as_zero"])
    if _pattern(path) is not None and not path.exists():
        return [readers.read_volume(f, **kw) for f in sequence_files(path)]
    readers.check_file(path)
    count = _step_count_4d(path) if readers.volume_extension(path) in _FOUR_D_EXTENSIONS else None
    if count is not None:
        return [readers.read_volume(path, step=i, **kw) for i in range(count)]
    if _split_number(path) is not None:
        return [readers.read_volume(f, **kw) for f in sequence_files(path)]
    raise ViewselError(
        "one 3D volume is not a time series; give several files, a folder, a sequence or a 4D file", path
    )


def check_steps(steps: list[VolumeData], where=None) -> list[VolumeData]:
    """At least two steps on one grid shape; returns them numbered 0.. by position."""
    if len(steps) < 2:
        raise ViewselError(
            f"a time series needs at least 2 steps, got {len(steps)}", steps[0].source if steps else where
        )
    first = steps[0]
    for index, step in enumerate(steps):
        if step.shape != first.shape:
            raise ViewselError(
                f"step {index} has grid shape {'x'.join(map(str, step.shape))}, but step 0 ({first.source}) has "
                f"{'x'.join(map(str, first.shape))}: every step of a series must share one grid",
                step.source or None,
            )
    # Position in the series, whatever numbering the files used.
    return [s.with_data(s.data, step=i) if s.step != i else s for i, s in enumerate(steps)]


# ----------------------------------------------------------------------------- NetCDF


def _attribute(variable, name: str):
    value = variable._attributes.get(name)
    if isinstance(value, bytes):
        return value.decode("latin-1")
    if isinstance(value, np.ndarray):
        return value.ravel()
    return value


def read_netcdf(path, variable: str | None = None, nan_as_zero: bool = False) -> list[VolumeData]:
    """Steps of a NetCDF-3 variable (time, z, y, x): time is the first dimension, the rest become [x, y, z].

    ``scale_factor``/``add_offset`` are applied; ``_FillValue``, ``missing_value`` and values outside
    ``valid_range``/``valid_min``/``valid_max`` are missing, an error unless ``nan_as_zero``.
    """
    from scipy.io import netcdf_file

    path = Path(os.fspath(path)).expanduser()
    readers.check_file(path)
    try:
        handle = netcdf_file(str(path), "r", mmap=False)
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        raise ViewselError(f"cannot read as NetCDF-3 ({readers.describe_error(e)})", path) from None
    try:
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
                f"variable {variable!r} has dimensions ({', '.join(var.dimensions)}); "
                "a time series needs (time, z, y, x)",
                path,
            )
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
        frame, empty = readers.finish_volume(frame, path, nan_as_zero, notes)
        steps.append(
            VolumeData(data=frame, name=f"{variable}[{i}]", source=str(path), step=i, notes=tuple(notes), empty=empty)
        )
    return steps
