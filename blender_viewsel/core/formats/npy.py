# SPDX-License-Identifier: GPL-3.0-or-later
"""NumPy ``.npy``: one array, already ``a[x, y, z]``; a 4D array is a time series along its last axis."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..chunked import array_volume
from ..errors import ViewselError
from .common import Format, Frame, ReadOptions, as_numeric, check_dense_read, describe_error, pick_step


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    try:
        # mmap, so picking one step of a big 4D file reads only that step.
        data = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as .npy ({describe_error(e)})", path) from None
    if not isinstance(data, np.ndarray):
        raise ViewselError("expected one array, not an archive", path)
    as_numeric(data, path)
    frame, step_used = pick_step(data, step, path, axis=None)
    if options.max_resolution is not None and frame.ndim == 3:
        return Frame(array_volume(frame), step=step_used)  # read slab by slab from the memory map
    # A wider float stays as it is, so that finish_volume can tell values beyond float32 from NaN or Inf.
    wide = frame.dtype.kind == "f" and frame.dtype.itemsize > 4
    check_dense_read(
        frame.shape, frame.dtype.itemsize if wide else 0, path, chunked=True
    )  # the file itself is only mapped
    try:
        return Frame(np.array(frame, dtype=None if wide else np.float32), step=step_used)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as .npy ({describe_error(e)})", path) from None


def time_steps(path: Path) -> int | None:
    shape = tuple(np.load(path, allow_pickle=False, mmap_mode="r").shape)
    return shape[-1] if len(shape) == 4 else None


FORMAT = Format(name="NumPy", extensions=(".npy",), library="numpy", read=read, time_steps=time_steps,
                chunked=True)  # fmt: skip
