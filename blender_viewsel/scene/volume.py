# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume objects and their .vdb files: import, and read back for scoring."""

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
        folder = Path(bpy.path.abspath(prefs.cache_dir))
    else:
        from .properties import ADDON_PACKAGE

        try:
            folder = Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="volumes", create=True))
        except (ValueError, RuntimeError):  # not installed as an extension (source tree, bpy module)
            folder = Path(bpy.utils.user_resource("DATAFILES", path="blender_viewsel/volumes", create=True))
    return folder, str(folder)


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
    from ..core import readers
    from . import material

    path = os.fspath(path)
    volume = readers.read_volume(path, grid=grid, **read_options)
    if path.lower().endswith(".vdb"):
        vdb_path = path
        # NOTE: the reader's own grid choice, so the material shows the grid that was read.
        grid_name = readers.chosen_grid(path, grid)
    else:
        folder, stored = volume_folder()
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ViewselError(f"cannot make the volume folder ({error.strerror})", folder) from None
        name = _free_name(folder, volume.name)
        readers.write_vdb(volume, folder / name)
        vdb_path = stored.rstrip("/\\") + "/" + name if stored.startswith("//") else str(folder / name)
        grid_name = "density"
    lo, hi = float(volume.data.min()), float(volume.data.max())

    data = bpy.data.volumes.new(volume.name)
    data.filepath = vdb_path
    obj = bpy.data.objects.new(volume.name, data)
    obj[PROP_RANGE] = (lo, hi if hi > lo else lo + 1.0)
    obj[PROP_GRID] = grid_name
    obj[PROP_SOURCE] = str(path)
    context.collection.objects.link(obj)
    material.assign(obj, grid_name, obj[PROP_RANGE], min(volume.spacing))
    for other in context.view_layer.objects.selected:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj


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
    from ..core.readers import read_volume

    path = vdb_path(obj)
    if not obj.data.filepath or not os.path.isfile(path):
        raise ViewselError(f"the .vdb file of volume {obj.name!r} is missing on disk", path or None)
    grid = obj.get(PROP_GRID) or None
    volume = read_volume(path, grid=grid)
    return volume
