# SPDX-License-Identifier: GPL-3.0-or-later
"""NRRD ``.nrrd`` and detached ``.nhdr`` (pynrrd): spacing from the space directions or spacings.

A 4D file is a time series along its one non-spatial axis (``time``, or a ``list`` axis first as
some tools write), else along the last axis.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume, file_volume, step_of
from ..errors import ViewselError
from ..paths import not_a_file
from .common import (
    DEFLATE_MAX_RATIO,
    ORIENTATION_NOTE,
    Format,
    Frame,
    ReadOptions,
    as_numeric,
    check_claimed_size,
    check_dense_read,
    clean_spacing,
    describe_error,
    is_axis_aligned,
    pick_step,
    step_index,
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
        axis = flagged[0]
        kind = kinds[axis] if axis < len(kinds) else "none"
        if kind in _SPATIAL_KINDS:  # flagged by its space direction, 'none'
            raise ViewselError(f"axis {axis} has no space direction ('none' in 'space directions'): a 3D volume "
                               "needs one for each of its three axes", path)  # fmt: skip
        raise ViewselError(f"axis {axis} is a {kind!r} axis, not a spatial one: this is not a 3D scalar volume", path)
    return kinds, directions, None


def _data_bytes(header, offset: int, itemsize: int, path: Path) -> tuple[float, str]:
    """(most bytes of voxels the data can give, its encoding if not raw), the header read up to ``offset``."""
    name = header.get("datafile", header.get("data file"))
    if name is None:
        size = path.stat().st_size - offset
    else:
        data_path = Path(name) if Path(name).is_absolute() else path.parent / name
        problem = not_a_file(data_path)
        if problem is not None:
            raise ViewselError(f"its data file {data_path}: {problem}", path)
        size = data_path.stat().st_size
    encoding = str(header.get("encoding", "raw")).lower()
    if encoding in ("gzip", "gz"):
        return size * DEFLATE_MAX_RATIO, "gzip"
    if encoding in ("ascii", "text", "txt"):
        return (size + 1) // 2 * itemsize, "text"  # a digit and a separator for each value, at the least
    if encoding in ("bzip2", "bz2"):
        return math.inf, "bzip2"  # runs of bytes pack far beyond any useful bound
    return size, ""


def _check_header(header, offset: int, path: Path, dense: bool = True) -> None:
    """Refuse a header whose sizes the file cannot hold, or (``dense``) whose dense copy cannot fit, before reading."""
    import nrrd as pynrrd

    try:
        sizes = [int(n) for n in header["sizes"]]
        # NOTE: pynrrd's own type table, private but the only full list of NRRD's type names.
        dtype = pynrrd.reader._determine_datatype(header)
    except Exception:  # noqa: BLE001 -- a header pynrrd cannot make sense of: read_data says why
        return
    available, packed = _data_bytes(header, offset, dtype.itemsize, path)
    check_claimed_size(sizes, dtype, available, path, packed)
    time_axis = _axes(header, len(sizes), path)[2]
    spatial = [n for axis, n in enumerate(sizes) if axis != time_axis]
    if dense:
        check_dense_read(
            spatial, dtype.itemsize * (sizes[time_axis] if time_axis is not None else 1), path, chunked=True
        )


def _utf8_data_file(header, path: Path) -> None:
    """The ``data file:`` name as UTF-8: pynrrd reads the header as ASCII and drops other characters."""
    key = next((k for k in ("data file", "datafile") if k in header), None)
    if key is None:
        return
    with open(path, "rb") as handle:
        for line in handle.read(1 << 16).split(b"\n"):
            if line.strip() == b"":
                break
            field, _, value = line.partition(b":")
            if field.strip().decode("ascii", "replace") == key:
                header[key] = value.strip().decode("utf-8", "surrogateescape")
                return


def _chunked(header, offset: int, path: Path, step: int | None):
    """The step's volume read in z-slabs (``chunked.file_volume``), or None where the layout does not allow it:
    an encoding other than raw or gzip, skipped lines or bytes, or a time axis other than the slowest."""
    import nrrd as pynrrd

    encoding = str(header.get("encoding", "raw")).lower()
    sizes = [int(n) for n in header["sizes"]]
    if encoding not in ("raw", "gzip", "gz") or header.get("line skip") or header.get("byte skip"):
        return None
    time_axis = _axes(header, len(sizes), path)[2]
    if time_axis not in (None, 3):
        return None
    index = step_index(tuple(sizes), step, path)
    dtype = pynrrd.reader._determine_datatype(header)
    name = header.get("datafile", header.get("data file"))
    where = path if name is None else (Path(name) if Path(name).is_absolute() else path.parent / name)
    start = 0 if name is not None else offset
    frame = math.prod(sizes[:3]) * dtype.itemsize * (index or 0)
    if encoding == "raw":
        return file_volume(where, start + frame, dtype, sizes[:3]), index
    volume = file_volume(where, start, dtype, [sizes[0], sizes[1], sizes[2] * (sizes[3] if index is not None else 1)],
                         gzip=True)  # fmt: skip
    return step_of(volume, sizes[2], index or 0), index


def _read(path: Path, options: ReadOptions, step: int | None):
    """(data, header, step used or None), the header checked against the file before pynrrd reads the data;
    data is a ``ChunkedVolume`` of the step at --max-resolution where the layout allows."""
    import nrrd as pynrrd

    try:
        with open(path, "rb") as handle:
            header = pynrrd.read_header(handle)
            _utf8_data_file(header, path)
            offset = handle.tell()
            chunked = options.max_resolution is not None and _header_ok(header)
            _check_header(header, offset, path, dense=not chunked)
            found = _chunked(header, offset, path, step) if chunked else None
            if found is not None:
                return found[0], header, found[1]
            # index_order="F" (pynrrd's default) gives data[x, y, z] with x the fastest axis on disk.
            return pynrrd.read_data(header, handle, str(path), index_order="F"), header, False
    except ViewselError:
        raise
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NRRD ({describe_error(e)})", path) from None


def _header_ok(header) -> bool:
    try:
        [int(n) for n in header["sizes"]]
        import nrrd as pynrrd

        return pynrrd.reader._determine_datatype(header).kind in "biuf"
    except Exception:  # noqa: BLE001 -- a header pynrrd cannot make sense of: read_data says why
        return False


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    data, header, taken = _read(path, options, step)
    chunked = isinstance(data, ChunkedVolume)
    if not chunked:
        as_numeric(data, path)
    ndim = len(header["sizes"]) if chunked else data.ndim
    _kinds, directions, time_axis = _axes(header, ndim, path)
    frame, step_used = (data, taken) if chunked else pick_step(data, step, path, axis=time_axis)
    spacings = header.get("spacings")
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


FORMAT = Format(name="NRRD", extensions=(".nrrd", ".nhdr"), library="nrrd", read=read, time_steps=time_steps,
                chunked=True)  # fmt: skip
