# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume objects and their .vdb files: import (one volume or a series), and read back for scoring."""

from __future__ import annotations

import os
from pathlib import Path

import bpy

from ..core.errors import ViewselError

# Custom properties on a volume object: the data range the material's Map Range was built from,
# the grid scored, and the file it came from.
PROP_RANGE = "viewsel_range"
PROP_GRID = "viewsel_grid"
PROP_SOURCE = "viewsel_source"
VOLUME_FOLDER = "viewsel_volumes"


def _preferences():
    from .properties import ADDON_PACKAGE

    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    return getattr(addon, "preferences", None)


def volume_folder() -> tuple[Path, str]:
    """(absolute folder, folder as Blender should store it) for converted .vdb files.

    Beside the saved .blend (a relative ``//`` path, so the two move together), else the
    preferences' cache folder, else the add-on's user folder: never a temporary one.
    """
    if bpy.data.filepath:
        folder = Path(bpy.path.abspath("//" + VOLUME_FOLDER))
        return folder, "//" + VOLUME_FOLDER
    prefs = _preferences()
    if prefs is not None and prefs.cache_dir:
        raw = str(prefs.cache_dir)
        if raw.startswith("//"):  # relative to a .blend that is not saved: it would be the working directory
            raise ViewselError(
                "the Volume Cache Folder in the add-on's preferences is relative to the .blend, which is not "
                "saved yet: save the .blend first, or choose an absolute cache folder"
            )
        folder = Path(os.path.expanduser(bpy.path.abspath(raw)))
        if not folder.is_absolute():
            raise ViewselError(
                f"the Volume Cache Folder {raw!r} in the add-on's preferences is not an absolute path: "
                "choose an absolute folder"
            )
    else:
        from .properties import ADDON_PACKAGE

        try:
            folder = Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="volumes", create=True))
        except (ValueError, RuntimeError):  # not installed as an extension (source tree, bpy module)
            folder = Path(bpy.utils.user_resource("DATAFILES", path="blender_viewsel/volumes", create=True))
    return folder, str(folder)


def _made_volume_folder() -> tuple[Path, str]:
    """``volume_folder()``, created if it is not there yet."""
    folder, stored = volume_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ViewselError(f"cannot make the volume folder ({error.strerror})", folder) from None
    return folder, stored


def _free_name(folder: Path, stem: str) -> str:
    name = f"{stem}.vdb"
    n = 1
    while (folder / name).exists():
        name = f"{stem}.{n:03d}.vdb"
        n += 1
    return name


def import_volume(context, path: str, *, grid: str | None = None, **read_options) -> bpy.types.Object:
    """Read ``path``, write it as .vdb unless it is one, and link a volume object with the TF material.

    Everything that can fail (reading, writing) happens before any datablock is made, so a
    failure leaves the file as it was.
    """
    from ..core.formats import read_volume, vdb

    path = os.fspath(path)
    volume = read_volume(path, grid=grid, **read_options)
    if path.lower().endswith(".vdb"):
        vdb_path = path
        # NOTE: the reader's own grid choice, so the material shows the grid that was read.
        grid_name = vdb.chosen_grid(path, grid)
    else:
        folder, stored = _made_volume_folder()
        name = _free_name(folder, volume.name)
        vdb.write_vdb(volume, folder / name)
        vdb_path = stored.rstrip("/\\") + "/" + name if stored.startswith("//") else str(folder / name)
        grid_name = "density"
    data = bpy.data.volumes.new(volume.name)
    data.filepath = vdb_path
    return _link_volume_object(context, volume.name, data, [volume], grid_name, path)


def _value_range(volumes) -> tuple[float, float]:
    """The data range over ``volumes`` (widened to one unit when the data are constant)."""
    lo, hi = min(float(v.data.min()) for v in volumes), max(float(v.data.max()) for v in volumes)
    return lo, hi if hi > lo else lo + 1.0


def _link_volume_object(context, name: str, data, volumes, grid_name: str, source) -> bpy.types.Object:
    """Make object ``name`` of volume ``data`` (read from ``volumes``) with the TF material, linked and active."""
    from . import material

    obj = bpy.data.objects.new(name, data)
    value_range = _value_range(volumes)
    obj[PROP_RANGE] = value_range
    obj[PROP_GRID] = grid_name
    obj[PROP_SOURCE] = str(source)
    context.collection.objects.link(obj)
    material.assign(obj, grid_name, value_range, min(volumes[0].spacing))
    for other in context.view_layer.objects.selected:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj


def _free_stem(folder: Path, stem: str) -> str:
    candidate, n = stem, 1
    while any(folder.glob(f"{candidate}_[0-9][0-9][0-9][0-9].vdb")):
        n += 1
        candidate = f"{stem}.{n:03d}"
    return candidate


def import_series(context, source: str, grid: str | None, written: list | None = None):
    """Read a series and link it as a volume sequence object with the transfer-function material.

    A VDB series is used as it is; any other is written as numbered .vdb files first (their paths
    appended to ``written`` when it is given; none are left behind when writing fails).
    Returns (object, steps). The object shows step i at frame ``scene.frame_start + i``.
    """
    from ..core import series
    from ..core.formats import vdb, volume_extension

    steps = series.read_series(source, grid=grid)
    first = Path(steps[0].source)
    if volume_extension(first) == ".vdb" and all(s.source.lower().endswith(".vdb") for s in steps):
        files = [Path(s.source) for s in steps]
        grid_name = vdb.chosen_grid(first, grid)
    else:
        folder, _ = _made_volume_folder()
        stem = _free_stem(folder, steps[0].name.rstrip("0123456789_-.") or "series")
        files, target = [], None
        try:
            for i, step in enumerate(steps):
                target = folder / f"{stem}_{i + 1:04d}.vdb"
                files.append(vdb.write_vdb(step, target))
        except BaseException:
            for done in [*files, target]:
                if done is not None:
                    Path(done).unlink(missing_ok=True)
            raise
        if written is not None:
            written.extend(str(f) for f in files)
        grid_name = "density"
    data = bpy.data.volumes.new(first.stem)
    data.filepath = str(files[0])
    data.is_sequence = True
    data.frame_duration = len(files)
    data.frame_start = context.scene.frame_start
    # Blender shows file number n at frame n - 1 - offset + start: the first file at frame_start.
    data.frame_offset = (series.frame_number(files[0]) or 1) - 1
    return _link_volume_object(context, data.name, data, steps, grid_name, source), steps


def active_volume(context) -> bpy.types.Object:
    """The active volume object, or a clear error."""
    obj = context.active_object
    if obj is None or obj.type != "VOLUME":
        raise ViewselError("select a volume object first (ViewSel > Import Volume makes one)")
    return obj


def vdb_path(obj) -> str:
    return bpy.path.abspath(obj.data.filepath, library=obj.data.library)


def read_object_volume(obj):
    """The VolumeData of a volume object, read from its .vdb (the grid the material shows)."""
    from ..core.formats import read_volume

    path = vdb_path(obj)
    if not obj.data.filepath or not os.path.isfile(path):
        raise ViewselError(f"the .vdb file of volume {obj.name!r} is missing on disk", path or None)
    grid = obj.get(PROP_GRID) or None
    volume = read_volume(path, grid=grid)
    return volume


def is_sequence(obj) -> bool:
    """Whether ``obj`` is a volume sequence object."""
    return obj is not None and obj.type == "VOLUME" and obj.data.is_sequence


def sequence_steps(obj):
    """The steps of a volume sequence object, in frame order (as many as the sequence shows)."""
    from ..core import series

    files = series.sequence_files(vdb_path(obj))
    # Blender shows file number 1 + frame_offset at frame_start, then frame_duration files (0: all).
    volume = obj.data
    lo = 1 + volume.frame_offset
    hi = volume.frame_offset + volume.frame_duration if volume.frame_duration else float("inf")
    shown = [f for f in files if lo <= (series.frame_number(f) or 0) <= hi]
    if not shown:
        raise ViewselError(f"volume {obj.name!r} shows files {lo} on, but its sequence has no such file", files[0])
    return series.read_series([str(f) for f in shown], grid=obj.get(PROP_GRID) or None)
