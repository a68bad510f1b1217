# SPDX-License-Identifier: GPL-3.0-or-later
"""Headerless ``.raw``: the caller gives its shape X,Y,Z and element type (``shape``, ``dtype``), x fastest."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume, array_volume
from ..errors import ViewselError
from .common import OPTION_MARK, Format, Frame, ReadOptions, check_dense_read, describe_error, option_error, step_index


def _parse_shape(shape, path: Path) -> tuple[int, int, int]:
    if isinstance(shape, str):
        parts = shape.replace("x", ",").replace("X", ",").split(",")
    else:
        parts = list(shape)
    bad = option_error("shape", f"{OPTION_MARK} must be X,Y,Z (three positive integers), got {shape!r}", path)
    try:
        dims = tuple(int(p) for p in parts)
    except (TypeError, ValueError):
        raise bad from None
    if len(dims) != 3 or min(dims) <= 0:
        raise bad
    return dims


def _read_raw(path: Path, shape, dtype, chunked: bool) -> np.ndarray | ChunkedVolume:
    if shape is None:
        raise option_error(
            "shape", f"a .raw file needs {OPTION_MARK}: X,Y,Z, x fastest on disk (e.g. 256,256,128)", path
        )
    if dtype is None:
        raise option_error(
            "dtype", f"a .raw file needs {OPTION_MARK}: its element type (uint8, <u2, float32, ...)", path
        )
    dims = _parse_shape(shape, path)
    try:
        dt = np.dtype(dtype)
    except (TypeError, ValueError, SyntaxError):  # numpy parses '(2,3' with Python's own parser
        raise option_error("dtype", f"unknown {OPTION_MARK} {dtype!r} (try uint8, <u2, int16, float32)", path) from None
    if dt.kind not in "biuf":
        raise option_error("dtype", f"{OPTION_MARK} {dtype!r} is not a real number type", path)
    expected = dims[0] * dims[1] * dims[2] * dt.itemsize
    actual = path.stat().st_size
    if actual != expected:
        each = "1 byte" if dt.itemsize == 1 else f"{dt.itemsize} bytes"
        raise option_error(
            "shape",
            f"file is {actual} bytes, but {OPTION_MARK} {','.join(map(str, dims))} of {dt.name} ({each} each) "
            f"needs {expected} bytes",
            path,
        )
    if chunked:  # read slab by slab from a memory map, downsampled as it is read
        return array_volume(np.memmap(path, dtype=dt, mode="r", shape=dims, order="F"))
    check_dense_read(dims, dt.itemsize, path, chunked=True)
    try:
        flat = np.fromfile(path, dtype=dt)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read ({describe_error(e)})", path) from None
    # x fastest on disk: Fortran order gives data[x, y, z].
    return flat.reshape(dims, order="F")


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    data = _read_raw(path, options.shape, options.dtype, options.max_resolution is not None)
    return Frame(data, step=step_index(tuple(data.shape), step, path))  # one 3D volume: step 0 or none


# One volume per file: a .raw series is a sequence of files.
FORMAT = Format(name="raw", extensions=(".raw",), library="numpy", read=read, chunked=True)
