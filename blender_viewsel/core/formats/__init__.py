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

import math
import os
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import chunked
from ..errors import ViewselError
from ..paths import file_status, os_error
from ..volume import FullSize, VolumeData, cropped, downsampled
from . import netcdf, nifti, npy, nrrd, ome_zarr, raw, tiff, vdb
from .common import (
    OPTION_MARK,
    Format,
    ReadOptions,
    check_chunked_read,
    check_dense_read,
    check_file,
    describe_error,
    finish_volume,
    library_messages,
    option_error,
    shape_text,
    size_text,
    user_path,
)

FORMATS: tuple[Format, ...] = (
    vdb.FORMAT, npy.FORMAT, nrrd.FORMAT, nifti.FORMAT, raw.FORMAT, netcdf.FORMAT, ome_zarr.FORMAT, tiff.FORMAT,
)  # fmt: skip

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


def store_format(path) -> Format | None:
    """The format of a folder that holds one volume (a Zarr store, a folder of TIFF slices), or None."""
    path = Path(os.fspath(path))
    status = file_status(path)
    if status is None or not stat.S_ISDIR(status.st_mode):
        return None
    return next((f for f in FORMATS if f.store is not None and f.store(path)), None)


def store_root(path) -> Path:
    """The folder store a path names or lies in (a file picked inside a Zarr store or a slice folder: a file
    browser cannot pick a folder), else the path itself."""
    path = Path(os.fspath(path))
    found = path if store_format(path) is not None else None
    for parent in list(path.parents)[:8]:  # a level's chunk lies a few folders deep (v3: 0/c/0/0/0/0)
        fmt = store_format(parent)
        if fmt is not None and (fmt is not tiff.FORMAT or parent == path.parent):
            found = parent
    return path if found is None else found


def read_plan(path, *, max_resolution: int | None = None, **keywords) -> str | None:
    """What reading ``path`` holds and gives, from its header and metadata alone ("2048x2048x1024 uint16
    (8.0 GiB), ...: a 256x128x64 copy, a block mean read chunk by chunk"), or None for a format read whole."""
    path = user_path(path)
    fmt = _volume_format(path)
    if not fmt.chunked:
        return None
    notes: list[str] = []
    # NOTE: a limit past any axis: the readers give their ChunkedVolume, and no level is chosen by it.
    limit = max_resolution or 1 << 62
    options = ReadOptions(keywords.get("grid"), keywords.get("shape"), keywords.get("dtype"), False,
                          keywords.get("channel"), keywords.get("level"), limit)  # fmt: skip
    with library_messages(notes, fmt.library):
        frame = fmt.read(path, keywords.get("step"), options, notes)
    volume = frame.data
    if not isinstance(volume, chunked.ChunkedVolume):
        return None
    size = math.prod(volume.shape) * volume.dtype.itemsize
    said = f"{shape_text(volume.shape)} {volume.dtype} ({size_text(size)})"
    level = next((n for n in notes if "pyramid level" in n), None)
    said += f", {level.split(': ', 1)[-1]}" if level else ""
    if max_resolution is not None and max(volume.shape) > max_resolution:
        copy = shape_text(chunked.downsampled_shape(volume.shape, max_resolution))
        return f"{said}: a {copy} copy, a block mean read chunk by chunk"
    return f"{said}: read whole"


def is_store(path) -> bool:
    """Whether ``path`` is a folder that holds one volume (or one time series along an axis), not a series of files."""
    return store_format(path) is not None


def volume_extension(path: Path) -> str:
    """The format's extension that ``path`` ends with (lower case), else its last suffix."""
    match = _match(path)
    return path.suffix.lower() if match is None else match[1]


def is_series_file(path) -> bool:
    """Whether the file's format holds a whole time series (NetCDF), read only by ``series.read_series``."""
    fmt = format_of(path)
    return fmt is not None and fmt.read_series is not None


def _volume_format(path: Path) -> Format:
    """The format that reads ``path`` (a store folder, or a file checked to be one), or the error saying none does."""
    store = store_format(path)
    if store is not None:
        return store
    check_file(path)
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
    channel: int | None = None,
    level: int | None = None,
    max_resolution: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    crop: str | None = None,
) -> VolumeData:
    """Read one volume (or one step of a 4D time series) from ``path``: a file, or a folder store (OME-Zarr, slices).

    ``grid`` picks a VDB grid, ``step`` a frame of a 4D file, ``shape``/``dtype`` describe a .raw file,
    ``channel`` and ``level`` a Zarr's or TIFF's channel and pyramid level. ``max_resolution``: a format read
    in chunks gives its copy downsampled to that longest axis as it reads (``chunked.block_mean``), never
    holding the full volume; its ``full`` says what it stands for; ``progress(done, total)`` is told per box.
    NaN/Inf voxels are an error unless ``nan_as_zero``, which sets them to the lowest finite value.
    ``crop`` keeps a box of it (``volume.crop_bounds``), in the same object space (read whole, then cut).
    """
    path = user_path(path)
    if step is not None and (not isinstance(step, (int, np.integer)) or isinstance(step, bool) or step < 0):
        raise option_error("step", f"{OPTION_MARK} must be a non-negative integer, got {step!r}", path)
    fmt = _volume_format(path)
    notes: list[str] = []
    # NOTE: a crop box is in the full volume's voxels: a cropped volume is read whole, then downsampled.
    options = ReadOptions(grid, shape, dtype, nan_as_zero, channel, level, None if crop else max_resolution)
    try:
        with library_messages(notes, fmt.library):
            frame = fmt.read(path, step, options, notes)
            data, full = frame.data, None
            if isinstance(data, chunked.ChunkedVolume):
                data, full = _read_chunks(data, frame, path, options, progress)
    except OSError as error:  # the file went away, or cannot be opened, between the check and the read
        raise os_error(error, path, "cannot read") from None
    except ViewselError as error:
        if error.path is None:  # a box reader (``chunked``) knows the bytes, not the file: name it
            raise ViewselError(error.message, path) from None
        raise
    data, empty = finish_volume(data, path, nan_as_zero, notes)
    volume = VolumeData(
        empty=None if full else empty,
        data=data if full is None else np.broadcast_to(np.zeros((), np.float32), full.shape),
        spacing=frame.spacing,
        name=_stem(path),
        source=str(path),
        step=frame.step,
        origin=tuple(float(o) for o in frame.origin),
        notes=tuple(notes),
    )
    if full is None:
        try:
            return cropped(volume, crop)
        except ViewselError as error:
            raise ViewselError(error.message, path) from None
    copy = downsampled(volume, data, empty, " (a block mean, read chunk by chunk)")
    return copy.with_data(copy.data, full=full)


def _read_chunks(volume: chunked.ChunkedVolume, frame, path: Path, options: ReadOptions, progress):
    """(the array, None) of a chunked volume read whole, or (its block mean, its ``FullSize``) at --max-resolution."""
    limit = options.max_resolution
    if limit is None or max(volume.shape) <= limit:
        check_dense_read(volume.shape, volume.dtype.itemsize, path, chunked=True)
        return volume.dense(), None
    check_chunked_read(volume.shape, limit, path)

    def refuse(count: int, box) -> Exception:
        where = " ".join(f"{axis} {a}..{b - 1}" for axis, (a, b) in zip("xyz", box, strict=True))
        return option_error(
            "nan_as_zero",
            f"{count} voxels are NaN or Inf (in the box {where}); {OPTION_MARK} treats them as empty",
            path,
        )

    sums, extremes = chunked.block_mean(
        volume, chunked.downsampled_shape(volume.shape, limit), options.nan_as_zero, refuse, progress
    )
    if extremes.low > extremes.high:
        raise ViewselError(f"every voxel of the {shape_text(volume.shape)} volume is NaN or Inf", path)
    return sums, FullSize(volume.shape, frame.spacing, tuple(frame.origin), (extremes.low, extremes.high))


def time_steps(path) -> int | None:
    """The length of a volume file's time axis, from its header only; None when it holds one 3D volume."""
    path = user_path(path)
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
    (NaN or Inf, read with ``nan_as_zero``) weighs 0.

    For a copy ``like`` downsampled as it was read, the importance is read to the same copy of the same full grid.
    """
    if kw.get("step") is None and (steps := count_steps(path)) > 1:
        raise ViewselError(f"the importance file holds {steps} time steps: it must be one volume on the volume's grid",
                           path)  # fmt: skip
    if like.full is not None:
        kw = kw | {"max_resolution": max(like.shape)}
    volume = read_volume(path, **kw)
    if volume.empty is not None:
        volume.data[volume.empty] = 0.0  # not the lowest finite value that a volume's empty voxel takes
    full = like.original().shape
    if volume.original().shape != full or volume.shape != like.shape:
        raise ViewselError(
            f"importance volume has shape {volume.original().shape}, but the volume has shape {full}", path
        )
    negative = int(np.count_nonzero(volume.data < 0))
    if negative:
        raise ViewselError(f"importance must be >= 0, but {negative} voxels are negative", path)
    return volume


def _either(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def volume_help() -> str:
    """The command line's help for its volume argument."""
    files = ", ".join(f"{f.name} {' '.join(f.extensions)}" for f in FORMATS if f.read is not None)
    files += "; a folder: an OME-Zarr store or numbered TIFF slices (one volume)"
    four_d = _either([f.name for f in FORMATS if f.time_steps is not None])
    whole = _either([f"{f.name} ({' '.join(f.extensions)})" for f in FORMATS if f.read_series is not None])
    series = f"several files, a folder, a numbered sequence, a 4D {four_d} file, or a {whole} file"
    return f"{files}; a time series: {series}"
