# SPDX-License-Identifier: GPL-3.0-or-later
"""NRRD ``.nrrd`` and detached ``.nhdr`` (pynrrd): spacing from the space directions or spacings.

A 4D file is a time series along its one non-spatial axis (``time``, or a ``list`` axis first as
some tools write), else along the last axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ViewselError
from .common import (
    ORIENTATION_NOTE,
    Format,
    Frame,
    ReadOptions,
    as_numeric,
    clean_spacing,
    describe_error,
    is_axis_aligned,
    pick_step,
)

_SPATIAL_KINDS = ("domain", "space", "none", "???", "")


def _axes(header, ndim: int, path: Path):
    """(kinds, space directions, time axis or None) of an NRRD header; a non-spatial axis in 3D is an error."""
    kinds = [str(k).lower() for k in header.get("kinds", [])] or ["domain"] * ndim
    directions = header.get("space directions")

    def non_spatial(axis: int) -> bool:
        if axis < len(kinds) and kinds[axis] not in _SPATIAL_KINDS:
            return True
        if directions is not None and axis < len(directions):
            return bool(np.all(np.isnan(np.asarray(directions[axis], dtype=float))))
        return False

    flagged = [a for a in range(ndim) if non_spatial(a)]
    if ndim == 4:
        # The one non-spatial axis holds the steps ('time', or 'list' first as some tools write); else the last.
        return kinds, directions, flagged[0] if len(flagged) == 1 else 3
    if ndim == 3 and flagged:
        kind = kinds[flagged[0]] if flagged[0] < len(kinds) else "none"
        raise ViewselError(
            f"axis {flagged[0]} is a {kind!r} axis, not a spatial one: this is not a 3D scalar volume", path
        )
    return kinds, directions, None


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    import nrrd as pynrrd

    try:
        # index_order="F" (pynrrd's default) gives data[x, y, z] with x the fastest axis on disk.
        data, header = pynrrd.read(str(path), index_order="F")
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NRRD ({describe_error(e)})", path) from None
    as_numeric(data, path)
    ndim = data.ndim
    _kinds, directions, time_axis = _axes(header, ndim, path)
    spacings = header.get("spacings")
    frame, step_used = pick_step(data, step, path, axis=time_axis)
    axes = [a for a in range(ndim) if a != time_axis]

    spacing = (1.0, 1.0, 1.0)
    origin = (0.0, 0.0, 0.0)
    if directions is not None:
        matrix = np.asarray([directions[a] for a in axes], dtype=float)
        if matrix.shape[1] == 3 and not np.isnan(matrix).any():
            spacing = clean_spacing(np.linalg.norm(matrix, axis=1), path, notes)
            if not is_axis_aligned(matrix):
                notes.append(ORIENTATION_NOTE)
        else:
            notes.append(f"unusual 'space directions' in {path.name}; using spacing 1")
    elif spacings is not None:
        spacing = clean_spacing([spacings[a] for a in axes], path, notes)
    space_origin = header.get("space origin")
    if space_origin is not None:
        o = np.asarray(space_origin, dtype=float).ravel()
        if o.size == 3 and np.all(np.isfinite(o)):
            origin = tuple(o)
    return Frame(frame, spacing, origin, step_used)


def time_steps(path: Path) -> int | None:
    import nrrd as pynrrd

    header = pynrrd.read_header(str(path))
    sizes = [int(n) for n in header.get("sizes", [])]
    _kinds, _dirs, axis = _axes(header, len(sizes), path)
    return sizes[axis] if axis is not None else None


FORMAT = Format(name="NRRD", extensions=(".nrrd", ".nhdr"), read=read, time_steps=time_steps)
