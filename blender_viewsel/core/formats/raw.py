# SPDX-License-Identifier: GPL-3.0-or-later
"""Headerless ``.raw``: the caller gives ``--shape X,Y,Z --dtype TYPE``; x is the fastest axis on disk."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ViewselError
from .common import Format, Frame, ReadOptions, check_dense_read, describe_error, pick_step


def _parse_shape(shape, path: Path) -> tuple[int, int, int]:
    if isinstance(shape, str):
        parts = shape.replace("x", ",").replace("X", ",").split(",")
    else:
        parts = list(shape)
    try:
        dims = tuple(int(p) for p in parts)
    except (TypeError, ValueError):
        raise ViewselError(f"--shape must be X,Y,Z (three positive integers), got {shape!r}", path) from None
    if len(dims) != 3 or min(dims) <= 0:
        raise ViewselError(f"--shape must be X,Y,Z (three positive integers), got {shape!r}", path)
    return dims


def _read_raw(path: Path, shape, dtype) -> np.ndarray:
    if shape is None or dtype is None:
        raise ViewselError(
            "a .raw file needs --shape X,Y,Z --dtype TYPE (e.g. --shape 256,256,128 --dtype uint8)", path
        )
    dims = _parse_shape(shape, path)
    try:
        dt = np.dtype(dtype)
    except (TypeError, ValueError, SyntaxError):  # numpy parses '(2,3' with Python's own parser
        raise ViewselError(f"unknown --dtype {dtype!r} (try uint8, <u2, int16, float32)", path) from None
    if dt.kind not in "biuf":
        raise ViewselError(f"--dtype {dtype!r} is not a real number type", path)
    expected = dims[0] * dims[1] * dims[2] * dt.itemsize
    actual = path.stat().st_size
    if actual != expected:
        raise ViewselError(
            f"file is {actual} bytes, but --shape {','.join(map(str, dims))} --dtype {dt.str} needs {expected} bytes",
            path,
        )
    check_dense_read(dims, dt.itemsize, path)
    try:
        flat = np.fromfile(path, dtype=dt)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read ({describe_error(e)})", path) from None
    # x fastest on disk: Fortran order gives data[x, y, z].
    return flat.reshape(dims, order="F")


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    data, step_used = pick_step(_read_raw(path, options.shape, options.dtype), step, path, axis=None)
    return Frame(data, step=step_used)


# One volume per file: a .raw series is a sequence of files.
FORMAT = Format(name="raw", extensions=(".raw",), library="numpy", read=read)
