# SPDX-License-Identifier: GPL-3.0-or-later
"""NIfTI ``.nii`` / ``.nii.gz`` (nibabel): scaled values, spacing from the zooms; a 4D file is a time series."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume, file_volume, scaled, step_of
from ..errors import ViewselError
from .common import (
    DEFLATE_MAX_RATIO,
    ORIENTATION_NOTE,
    Format,
    Frame,
    ReadOptions,
    check_claimed_size,
    check_dense_read,
    check_real,
    clean_spacing,
    describe_error,
    is_axis_aligned,
    step_index,
)


def _shape(img) -> tuple[int, ...]:
    shape = tuple(int(n) for n in img.shape)
    # Trailing singleton axes (a 5D header with t = 1, say) carry nothing.
    while len(shape) > 4 and shape[-1] == 1:
        shape = shape[:-1]
    return shape


def _load(path: Path):
    """(image, shape) from the header alone, once the header is known to fit the file and hold real numbers."""
    import nibabel

    try:
        img = nibabel.load(str(path))
        shape, dtype = _shape(img), img.get_data_dtype()
        offset = int(img.header.get_data_offset())
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None
    check_real(dtype, path)
    size = path.stat().st_size
    if path.name.lower().endswith(".gz"):
        check_claimed_size(img.shape, dtype, size * DEFLATE_MAX_RATIO, path, "gzip")
    else:
        check_claimed_size(img.shape, dtype, size - offset, path)
    return img, shape


def _value_type(img) -> type:
    """float32, unless the header's scale can take values past float32's range: then float64, so that
    ``finish_volume`` can tell such values apart from NaN or Inf."""
    raw = img.get_data_dtype()
    limits = np.iinfo(raw) if raw.kind in "iu" else np.finfo(raw) if raw.kind == "f" else None
    top = 1.0 if limits is None else max(abs(float(limits.min)), float(limits.max))
    scale = [getattr(img.dataobj, name, default) for name, default in (("slope", 1.0), ("inter", 0.0))]
    slope, inter = (abs(float(np.nan_to_num(v, nan=0.0))) for v in scale)
    with np.errstate(over="ignore"):
        reach = slope * top + inter
    return np.float32 if reach <= float(np.finfo(np.float32).max) else np.float64


def _chunked(img, shape: tuple[int, ...], path: Path, index: int | None) -> ChunkedVolume:
    """The step's voxels read in z-slabs from the file (a memory map, or its gzip stream), scaled as nibabel would."""
    proxy = img.dataobj
    dtype = img.get_data_dtype()
    frame = math.prod(shape[:3]) * dtype.itemsize * (index or 0)
    slope, inter = (float(np.nan_to_num(getattr(proxy, k, d), nan=d)) for k, d in (("slope", 1.0), ("inter", 0.0)))
    gz = path.name.lower().endswith(".gz")
    offset = int(proxy.offset)
    depth = shape[2] * (shape[3] if index is not None else 1)
    if gz:  # the whole file is one gzip stream, the header in it
        volume = file_volume(path, 0, dtype, (*shape[:2], depth), gzip=True, skip=offset)
    else:
        volume = file_volume(path, offset + frame, dtype, shape[:3])
    if gz and index is not None:
        volume = step_of(volume, shape[2], index)
    return scaled(volume, slope or 1.0, inter)


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    img, shape = _load(path)
    step_used = step_index(shape, step, path)
    value_type = _value_type(img)
    if options.max_resolution is not None and len(img.shape) <= 4:
        frame = _chunked(img, shape, path, step_used)
        return Frame(frame, *_placement(img, path, notes), step_used)
    # Besides the float32 copy: the array as stored, and the float64 half of a wide read.
    check_dense_read(
        shape[:3], img.get_data_dtype().itemsize + (4 if value_type is np.float64 else 0), path, chunked=True
    )
    try:
        if step_used is not None:
            # Slicing the proxy reads (and scales) one frame only, not the whole series.
            frame = np.asarray(img.dataobj[(slice(None),) * 3 + (step_used,) + (0,) * (len(img.shape) - 4)])
        else:
            frame = img.get_fdata(dtype=value_type).reshape(shape)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None
    return Frame(frame, *_placement(img, path, notes), step_used)


def _placement(img, path: Path, notes: list[str]):
    """(spacing, origin) from the header's zooms and affine; a note when the affine turns the axes."""
    zooms = tuple(img.header.get_zooms()[:3]) + (1.0,) * max(0, 3 - len(img.header.get_zooms()))
    spacing = clean_spacing(zooms, path, notes)
    affine = np.asarray(img.affine, dtype=float)
    origin = tuple(affine[:3, 3]) if np.all(np.isfinite(affine[:3, 3])) else (0.0, 0.0, 0.0)
    # The affine's columns are the voxel axes in world space.
    if not is_axis_aligned(affine[:3, :3].T):
        notes.append(ORIENTATION_NOTE)
    return spacing, origin


def time_steps(path: Path) -> int | None:
    shape = _load(path)[1]
    return shape[3] if len(shape) == 4 else None


FORMAT = Format(name="NIfTI", extensions=(".nii", ".nii.gz"), library="nibabel", read=read, time_steps=time_steps,
                chunked=True)  # fmt: skip
