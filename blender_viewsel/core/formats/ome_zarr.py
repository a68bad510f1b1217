# SPDX-License-Identifier: GPL-3.0-or-later
"""OME-Zarr (NGFF 0.4 on Zarr v2, 0.5 on Zarr v3; the ``zarr`` package): a local ``.zarr`` folder, read by chunks.

The store's ``multiscales`` name its axes and its pyramid levels. The time axis is a series (``step``), the
channel axis gives one channel (``channel``; the first by default), and the three space axes (last, as NGFF
orders them: z, y, x) are the volume. ``level`` picks a pyramid level; without it, at --max-resolution N the
coarsest level whose longest axis is at least N is read (and block-averaged down to N), else the finest.
The level's scale (with the multiscale's own) is the spacing, its translation the origin, both in the unit
of the x axis. A folder holding a plain 3D Zarr array (no OME metadata) is read as z, y, x.

Every chunk of the level read must be on disk: a store that leaves out chunks of the fill value (Zarr's
``write_empty_chunks=False``) cannot be told from one that lost them, and is refused.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume
from ..errors import ViewselError
from .common import (
    OPTION_MARK,
    Format,
    Frame,
    ReadOptions,
    check_real,
    describe_error,
    option_error,
    physical_spacing,
    pick_channel,
    shape_text,
    step_index,
)

_MARKERS = ("zarr.json", ".zgroup", ".zarray", ".zattrs")


def is_store(folder: Path) -> bool:
    """Whether ``folder`` is a Zarr store (v3 ``zarr.json``, or v2 ``.zgroup`` / ``.zarray``)."""
    return any((folder / name).is_file() for name in _MARKERS)


@dataclass(frozen=True)
class _Level:
    array: object  # zarr.Array
    path: str
    scale: tuple[float, ...]
    translation: tuple[float, ...]


@dataclass(frozen=True)
class _Image:
    axes: list[dict]  # {"name", "type", "unit"} per array axis
    levels: list[_Level]
    version: str


ZARR_PIN = "zarr==3.1.3"  # requirements.txt's pin, the same on both Python lines


def _zarr(path: Path):
    """The zarr package, or the one line that says how to install it (the add-on does not ship it: its numcodecs
    is compiled, for each platform and Python)."""
    try:
        import zarr
    except ModuleNotFoundError:
        raise ViewselError(
            f"reading OME-Zarr needs the Python package zarr, which is not installed: {sys.executable} -m pip "
            f"install {ZARR_PIN}",
            path,
        ) from None
    return zarr


def _open(path: Path):
    zarr = _zarr(path)
    try:
        return zarr.open(str(path), mode="r")
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot open as a Zarr store ({describe_error(e)})", path) from None


def _transforms(items) -> tuple[list[float] | None, list[float] | None]:
    scale = translation = None
    for item in items or []:
        if item.get("type") == "scale":
            scale = [float(v) for v in item["scale"]]
        elif item.get("type") == "translation":
            translation = [float(v) for v in item["translation"]]
    return scale, translation


def _axes(raw, ndim: int) -> list[dict]:
    if raw is None:  # NGFF 0.1/0.2 or a plain array: t, c, z, y, x from the end
        names = "tczyx"[-ndim:]
        return [{"name": n, "type": {"t": "time", "c": "channel"}.get(n, "space")} for n in names]
    axes = [{"name": a, "type": {"t": "time", "c": "channel"}.get(a, "space")} if isinstance(a, str) else dict(a)
            for a in raw]  # fmt: skip
    for axis in axes:  # a type is optional in 0.4: the usual names say it
        axis.setdefault("type", {"t": "time", "c": "channel"}.get(axis.get("name"), "space"))
    return axes


def _image(path: Path) -> _Image:
    """The axes and pyramid levels of an OME-Zarr image (or a plain array), from metadata alone."""
    node = _open(path)
    zarr = _zarr(path)
    if isinstance(node, zarr.Array):
        return _Image(_axes(None, node.ndim), [_Level(node, "", (1.0,) * node.ndim, (0.0,) * node.ndim)], "")
    attrs = dict(node.attrs)
    ome = attrs.get("ome", attrs)  # 0.5 keeps its metadata under "ome"
    multiscales = ome.get("multiscales") if isinstance(ome, dict) else None
    if not multiscales:
        raise ViewselError("a Zarr group without OME 'multiscales' metadata: not an OME-Zarr image", path)
    first = multiscales[0]
    version = str(ome.get("version") or first.get("version") or "")
    base_scale, base_shift = _transforms(first.get("coordinateTransformations"))
    levels = []
    for dataset in first.get("datasets", []):
        try:
            array = node[dataset["path"]]
        except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
            raise ViewselError(f"level {dataset.get('path')!r} cannot be opened ({describe_error(e)})", path) from None
        scale, shift = _transforms(dataset.get("coordinateTransformations"))
        ones, zeros = [1.0] * array.ndim, [0.0] * array.ndim
        scale, shift, s2, t2 = scale or ones, shift or zeros, base_scale or ones, base_shift or zeros
        levels.append(_Level(array, str(dataset["path"]), tuple(a * b for a, b in zip(scale, s2, strict=False)),
                             tuple(t * b + c for t, b, c in zip(shift, s2, t2, strict=False))))  # fmt: skip
    if not levels:
        raise ViewselError("the OME metadata list no datasets (pyramid levels)", path)
    axes = _axes(first.get("axes"), levels[0].array.ndim)
    if len(axes) != levels[0].array.ndim:
        raise ViewselError(f"the metadata name {len(axes)} axes, but level 0 has {levels[0].array.ndim}", path)
    return _Image(axes, levels, version)


def _roles(image: _Image, path: Path) -> tuple[int | None, int | None]:
    """(time axis, channel axis) of the image; the last three must be space, the others of length 1."""
    kinds = [a.get("type") for a in image.axes]
    shape = image.levels[0].array.shape
    if len(kinds) < 3 or any(k != "space" for k in kinds[-3:]):
        names = "".join(str(a.get("name", "?")) for a in image.axes)
        raise ViewselError(f"axes {names!r}: the last three must be space axes (z, y, x) for a volume", path)
    time = next((i for i, k in enumerate(kinds) if k == "time"), None)
    channel = next((i for i, k in enumerate(kinds) if k == "channel"), None)
    for i, n in enumerate(shape[:-3]):
        if i not in (time, channel) and n > 1:
            raise ViewselError(f"axis {image.axes[i].get('name')!r} of length {n} is neither time nor channel", path)
    return time, channel


def _level(image: _Image, options: ReadOptions, path: Path) -> int:
    count = len(image.levels)
    if options.level is not None:
        if not 0 <= options.level < count:
            raise option_error("level", f"{OPTION_MARK} {options.level} is out of range: levels 0..{count - 1}", path)
        return int(options.level)
    if options.max_resolution is None:
        return 0
    big_enough = [i for i, lv in enumerate(image.levels) if max(lv.array.shape[-3:]) >= options.max_resolution]
    return big_enough[-1] if big_enough else 0


def _check_chunks(array, folder: Path, level: int, path: Path) -> None:
    """Refuse a level whose chunks are not all on disk, before any is read: the chunk files under its folder
    (listed, so bounded by what is on disk, whatever the metadata claim) against the count its grid needs."""
    grid = tuple(getattr(array, "shards", None) or array.chunks)
    expected = math.prod(-(-int(n) // int(c)) for n, c in zip(array.shape, grid, strict=True))
    present = 0
    for _root, _dirs, names in os.walk(folder):
        present += sum(1 for name in names if name not in _MARKERS)
        if present >= expected:
            return
    raise ViewselError(
        f"level {level} ({shape_text(array.shape)}) holds {present} of its {expected} chunks on disk: chunks are "
        "missing (a store written without its empty chunks must be written with write_empty_chunks=True)",
        path,
    )


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    image = _image(path)
    time, channel = _roles(image, path)
    index = _level(image, options, path)
    level = image.levels[index]
    array = level.array
    dtype = np.dtype(array.dtype)
    check_real(dtype, path)
    shape = tuple(int(n) for n in array.shape)
    steps = shape[time] if time is not None else 1
    used = step_index((1, 1, 1, steps), step, path) if steps > 1 else step_index((1, 1, 1), step, path)
    chosen = pick_channel(options, shape[channel] if channel is not None else 1, path, notes)
    _check_chunks(array, path / level.path, index, path)
    fixed = [0] * (len(shape) - 3)
    if time is not None:
        fixed[time] = used or 0
    if channel is not None:
        fixed[channel] = chosen
    z, y, x = shape[-3:]
    chunks = tuple(getattr(array, "shards", None) or array.chunks)

    def read_box(box) -> np.ndarray:
        (x0, x1), (y0, y1), (z0, z1) = box
        try:
            part = np.asarray(array[(*fixed, slice(z0, z1), slice(y0, y1), slice(x0, x1))])
        except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
            raise ViewselError(
                f"the chunks of level {index} at z {z0}..{z1 - 1}, y {y0}..{y1 - 1}, x {x0}..{x1 - 1} cannot be "
                f"decoded: damaged ({describe_error(e)})",
                path,
            ) from None
        return part.transpose(2, 1, 0)  # (z, y, x) as stored -> [x, y, z]

    volume = ChunkedVolume((x, y, z), dtype, tuple(int(c) for c in chunks[-3:][::-1]), read_box)
    units = [image.axes[-1 - i].get("unit") for i in range(3)]
    spacing = physical_spacing([level.scale[-1 - i] for i in range(3)], units, path, notes)
    origin = tuple(level.translation[-1 - i] for i in range(3))
    if len(image.levels) > 1:
        why = f", the coarsest at least {options.max_resolution}" if options.level is None and index else ""
        notes.append(f"OME-Zarr {image.version or '?'}: pyramid level {index} of {len(image.levels)} read "
                     f"({shape_text((x, y, z))}){why}")  # fmt: skip
    return Frame(volume, spacing, origin, used if steps > 1 else None)


def time_steps(path: Path) -> int | None:
    image = _image(path)
    time, _ = _roles(image, path)
    steps = image.levels[0].array.shape[time] if time is not None else 1
    return int(steps) if steps > 1 else None


FORMAT = Format(
    name="OME-Zarr", extensions=(".zarr", ".ome.zarr"), library="zarr", read=read, time_steps=time_steps,
    store=is_store, chunked=True,
)  # fmt: skip
