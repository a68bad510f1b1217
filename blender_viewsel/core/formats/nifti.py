# SPDX-License-Identifier: GPL-3.0-or-later
"""NIfTI ``.nii`` / ``.nii.gz`` (nibabel): scaled values, spacing from the zooms; a 4D file is a time series."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ViewselError
from .common import (
    ORIENTATION_NOTE,
    Format,
    Frame,
    ReadOptions,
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
    import nibabel

    try:
        img = nibabel.load(str(path))
        return img, _shape(img)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    img, shape = _load(path)
    step_used = step_index(shape, step, path)
    try:
        if step_used is not None:
            # Slicing the proxy reads (and scales) one frame only, not the whole series.
            frame = np.asarray(img.dataobj[(slice(None),) * 3 + (step_used,) + (0,) * (len(img.shape) - 4)])
        else:
            frame = img.get_fdata(dtype=np.float32).reshape(shape)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None
    zooms = tuple(img.header.get_zooms()[:3]) + (1.0,) * max(0, 3 - len(img.header.get_zooms()))
    spacing = clean_spacing(zooms, path, notes)
    affine = np.asarray(img.affine, dtype=float)
    origin = tuple(affine[:3, 3]) if np.all(np.isfinite(affine[:3, 3])) else (0.0, 0.0, 0.0)
    # The affine's columns are the voxel axes in world space.
    if not is_axis_aligned(affine[:3, :3].T):
        notes.append(ORIENTATION_NOTE)
    return Frame(frame, spacing, origin, step_used)


def time_steps(path: Path) -> int | None:
    import nibabel

    shape = _shape(nibabel.load(str(path)))
    return shape[3] if len(shape) == 4 else None


FORMAT = Format(name="NIfTI", extensions=(".nii", ".nii.gz"), read=read, time_steps=time_steps)
