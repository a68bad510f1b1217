# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume objects and their .vdb files: import (one volume or a series), and read back for scoring."""

from __future__ import annotations

import contextlib
import glob
import itertools
import math
import os
import re
import stat
from pathlib import Path

import bpy
import numpy as np

from ..core.errors import ViewselError
from ..core.paths import claim_free_name, file_status, not_a_file, user_path

# Custom properties on a volume object: the data range the material's Map Range was built from,
# the grid scored, and the file it came from.
PROP_RANGE = "viewsel_range"
PROP_GRID = "viewsel_grid"
PROP_SOURCE = "viewsel_source"
VOLUME_FOLDER = "viewsel_volumes"


def _preferences():
    from . import ADDON_PACKAGE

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
        from . import ADDON_PACKAGE

        try:
            folder = Path(bpy.utils.extension_path_user(ADDON_PACKAGE, path="volumes", create=True))
        except (ValueError, RuntimeError):  # not installed as an extension (source tree, bpy module)
            folder = Path(bpy.utils.user_resource("DATAFILES", path="blender_viewsel/volumes", create=True))
    return folder, str(folder)


def _folder_advice() -> str:
    """What a user can do about a volume folder that cannot be written."""
    if bpy.data.filepath:
        return "converted volumes go beside the .blend: save it in a folder you can write"
    return "choose a Volume Cache Folder you can write in the add-on's preferences"


def _checked_volume_folder() -> tuple[Path, str]:
    """``volume_folder()``, refused before anything is read when it, or the folder it would be made in, is not writable.

    NOTE: only checked here; ``_made_volume_folder`` makes it once there is something to write, so a
    volume that cannot be read leaves no empty folder behind.
    """
    folder, stored = volume_folder()
    for place in (folder, *folder.parents):
        status = file_status(place)
        if status is None:
            continue
        if not stat.S_ISDIR(status.st_mode):
            raise ViewselError(f"cannot make the volume folder: {place} is a file; {_folder_advice()}", folder)
        if not os.access(place, os.W_OK | os.X_OK):
            raise ViewselError(f"cannot write the volume folder: {place} is read-only; {_folder_advice()}", folder)
        break
    return folder, stored


def _made_volume_folder(folder: Path, written: list | None) -> None:
    """Make ``folder``; when this makes it, it is added to ``written`` (so that a failed run removes it)."""
    if written is not None and not folder.is_dir():
        written.append(str(folder))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ViewselError(f"cannot make the volume folder ({error.strerror}); {_folder_advice()}", folder) from None


def _write_vdb(volume, path: Path) -> Path:
    """``vdb.write_vdb``, its error saying what the user can do."""
    from ..core.formats import vdb

    try:
        return vdb.write_vdb(volume, path)
    except ViewselError as error:
        raise ViewselError(f"{error.message}; {_folder_advice()}", error.path) from None


def _stored_path(folder: Path, stored: str, name: str) -> str:
    """How the volume data keeps the path of file ``name`` in the volume folder: relative to the .blend when it is."""
    return stored.rstrip("/\\") + "/" + name if stored.startswith("//") else str(folder / name)


def _claimed_name(folder: Path, stem: str) -> str:
    """A free ``STEM.vdb`` (``STEM.001.vdb``, ...) in ``folder``, made there empty so that no other run takes it."""
    names = itertools.chain([f"{stem}.vdb"], (f"{stem}.{n:03d}.vdb" for n in itertools.count(1)))
    return _claim(folder, names, f"{stem}.vdb").name


def _claim(folder: Path, names, shown: str) -> Path | None:
    """``claim_free_name``, its error saying what the user can do."""
    try:
        return claim_free_name(folder, names)
    except OSError as error:
        raise ViewselError(f"cannot write VDB ({error.strerror}); {_folder_advice()}", folder / shown) from None


def import_volume(
    context, path: str, *, grid: str | None = None, written: list | None = None, **read_options
) -> bpy.types.Object:
    """Read ``path``, write it as .vdb unless it is one, and link a volume object with the TF material.

    ``path`` may be a file inside a folder store (a Zarr store, a slice folder): the store is read.
    ``read_options`` are ``formats.read_volume``'s (``max_resolution``: the copy written, made as it is read).
    Everything that can fail (the volume folder, reading, writing) happens before any datablock is
    made, so a failure leaves the file as it was. The .vdb written is appended to ``written`` when it is given.
    """
    from ..core.formats import read_volume

    path = import_source(path)
    checked = import_folder(path)
    volume = read_volume(path, grid=grid, **read_options)
    return link_imported(context, path, volume, grid, checked, written)


def import_folder(path: str):
    """``(folder, as stored)`` that importing ``path`` writes its .vdb to, checked before the read; None for a .vdb."""
    return None if path.lower().endswith(".vdb") else _checked_volume_folder()


def import_source(path) -> str:
    """What Import Volume reads of the path picked: the store it lies in, else the path itself."""
    from ..core.formats import store_root

    return str(store_root(user_path(os.fspath(path))))


def link_imported(
    context, path: str, volume, grid: str | None, checked=None, written: list | None = None
) -> bpy.types.Object:
    """Write ``volume`` read from ``path`` as a .vdb in the volume folder (``checked``: ``_checked_volume_folder()``
    found before the read; a .vdb is kept as it is) and link its object. The .vdb written (and the folder, when
    this made it) is appended to ``written`` when it is given."""
    from ..core.formats import vdb

    if not path.lower().endswith(".vdb"):
        folder, stored = checked or _checked_volume_folder()
        _made_volume_folder(folder, written)
        name = _claimed_name(folder, volume.name)
        try:
            _write_vdb(volume, folder / name)
        except BaseException:
            (folder / name).unlink(missing_ok=True)
            raise
        if written is not None:
            written.append(str(folder / name))
        vdb_path, grid_name = _stored_path(folder, stored, name), "density"
    else:
        # NOTE: the reader's own grid choice, so the material shows the grid that was read.
        vdb_path, grid_name = os.path.abspath(user_path(path)), vdb.chosen_grid(path, grid)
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


class Selection:
    """The selected objects and the active one of a view layer (None: none), to put back after a failed run.

    Kept by pointer, so a rename does not lose track and an object deleted meanwhile is passed over.
    """

    def __init__(self, view_layer):
        self.view_layer = view_layer
        objects = getattr(view_layer, "objects", None)
        self.selected = set() if objects is None else {o.as_pointer() for o in objects.selected}
        active = None if objects is None else objects.active
        self.active = None if active is None else active.as_pointer()

    def restore(self) -> None:
        try:
            objects = self.view_layer.objects
        except (AttributeError, ReferenceError):  # no view layer, or it went away with an undo
            return
        for obj in objects:
            if obj is None:  # NOTE: a view layer lists an object removed a moment ago as None until it updates
                continue
            wanted = obj.as_pointer() in self.selected
            if obj.select_get() != wanted:
                with contextlib.suppress(RuntimeError):  # one that cannot be selected (hidden in this layer)
                    obj.select_set(wanted)
        objects.active = next((o for o in objects if o is not None and o.as_pointer() == self.active), None)


def changed_range_warning(obj, volumes) -> str | None:
    """A warning when the data read now span another range than at import: the file changed on disk since.

    The material's Map Range (what renders and what is scored) still maps the range it was given.
    """
    stored = obj.get(PROP_RANGE)
    if stored is None or len(stored) != 2:
        return None
    then, now = (float(stored[0]), float(stored[1])), _value_range(volumes)
    tolerance = 1e-6 * (then[1] - then[0])
    if all(math.isclose(a, b, rel_tol=1e-5, abs_tol=tolerance) for a, b in zip(then, now, strict=True)):
        return None
    return (
        f"the data of volume {obj.name!r} now span {now[0]:.4g}..{now[1]:.4g}, not {then[0]:.4g}..{then[1]:.4g} as "
        "at import (its file changed on disk since): the material still maps the old range; import it again"
    )


# ----------------------------------------------------------------------------- volume sequences

# Blender's rule for a sequence's files (BLI_path_frame_get): the digits just before the extension.
_SEQUENCE_NAME = re.compile(r"^(.*?)(\d+)(\.[^.]*)$")


def sequence_numbers(frames) -> list[int]:
    """The file number of each step of a volume sequence, from the steps' frame numbers (None: none).

    Steps numbered one by one (0..7, 1..8, 7..14) keep their numbers, so a step lands on the frame that
    shows its file; any other numbering (none, a gap, one 4D file) cannot name a sequence's files,
    which ``import_series`` then writes numbered 1..n.
    """
    frames = list(frames)
    if frames and None not in frames and frames == list(range(frames[0], frames[0] + len(frames))):
        return [int(f) for f in frames]
    return list(range(1, len(frames) + 1))


def sequence_file(first: Path, number: int) -> Path | None:
    """The file Blender loads for file number ``number`` of the sequence ``first`` is in (None: no number)."""
    match = _SEQUENCE_NAME.match(first.name)
    if match is None:
        return None
    prefix, digits, extension = match.groups()
    return first.with_name(f"{prefix}{number:0{len(digits)}d}{extension}")


def _is_blender_sequence(files: list[Path], numbers: list[int]) -> bool:
    """Whether a volume sequence of ``files[0]`` loads exactly ``files`` as file numbers ``numbers``."""
    pairs = zip(files, numbers, strict=True)
    return all(f.suffix.lower() == ".vdb" and sequence_file(files[0], n) == f for f, n in pairs)


def _claimed_stem(folder: Path, stem: str, numbers: list[int]) -> str:
    """A stem no sequence in ``folder`` uses, its files ``STEM_NNNN.vdb`` made there empty so that no other run
    takes them (two runs into one folder get two stems)."""
    for n in itertools.count(1):
        candidate = stem if n == 1 else f"{stem}.{n:03d}"
        if any(folder.glob(f"{glob.escape(candidate)}_[0-9]*.vdb")):
            continue
        claimed = [_claim(folder, [f"{candidate}_{n:04d}.vdb"], f"{candidate}_{n:04d}.vdb") for n in numbers]
        if None not in claimed:
            return candidate
        for path in claimed:  # another run took one of them first
            if path is not None:
                path.unlink(missing_ok=True)
    raise AssertionError  # itertools.count never ends


def _write_sequence(steps, numbers: list[int], folder: Path, stored: str, written) -> tuple[list[Path], str]:
    """Write ``steps`` as the .vdb files numbered ``numbers`` of a new sequence: (the files, the first as stored).

    A failure removes the files written so far.
    """
    _made_volume_folder(folder, written)
    stem = _claimed_stem(folder, steps[0].name.rstrip("0123456789_-.") or "series", numbers)
    targets = [folder / f"{stem}_{number:04d}.vdb" for number in numbers]
    try:
        files = [_write_vdb(step, target) for step, target in zip(steps, targets, strict=True)]
    except BaseException:
        for target in targets:
            target.unlink(missing_ok=True)
        raise
    return files, _stored_path(folder, stored, files[0].name)


def import_series(context, source, grid: str | None, written: list | None = None, **read_options):
    """Read a series (``read_options``: ``series.read_series``'s) and link it as a volume sequence object
    with the transfer-function material.

    A VDB series that Blender can show as a sequence is used as it is; any other is written as
    numbered .vdb files first (their paths appended to ``written`` when it is given; none are left
    behind when writing fails). Returns (object, steps). Each step shows at the frame that
    ``sequence_numbers`` gives its file: the first step at ``scene.frame_start``, whatever its number.
    """
    from ..core import series
    from ..core.formats import vdb

    steps = series.read_series(source, grid=grid, **read_options)
    files = [Path(s.source) for s in steps]
    numbers = sequence_numbers([series.frame_number(f) for f in files])
    if _is_blender_sequence(files, numbers):
        first, grid_name = os.path.abspath(files[0]), vdb.chosen_grid(files[0], grid)
    else:
        folder, stored = _checked_volume_folder()
        files, first = _write_sequence(steps, numbers, folder, stored, written)
        if written is not None:
            written.extend(str(f) for f in files)
        grid_name = "density"
    data = bpy.data.volumes.new(Path(steps[0].source).stem)
    data.filepath = first
    data.is_sequence = True
    data.frame_duration = len(files)
    data.frame_start = context.scene.frame_start
    # Blender shows file number n at scene frame n - 1 - frame_offset + frame_start: the first at frame_start.
    data.frame_offset = numbers[0] - 1
    return _link_volume_object(context, data.name, data, steps, grid_name, source), steps


def active_volume(context) -> bpy.types.Object:
    """The active volume object, or a clear error."""
    obj = context.active_object
    if obj is None or obj.type != "VOLUME":
        raise ViewselError("select a volume object first (ViewSel > Import Volume makes one)")
    return obj


def vdb_path(obj) -> str:
    return bpy.path.abspath(obj.data.filepath, library=obj.data.library)


def _check_on_disk(path: Path, what: str) -> None:
    """Refuse ``path`` unless it is a regular file (``what``: which file, for the message)."""
    problem = not_a_file(path)
    if problem is None:
        return
    if problem == "no such file":
        problem = "is missing on disk (moved or deleted since the import?)"
    raise ViewselError(f"{what} is {problem[3:] if problem.startswith('is ') else 'a ' + problem}", path)


def read_object_volume(obj):
    """The VolumeData scored for a volume object: the grid its material renders, read from its .vdb, in its
    scoring frame (``in_scoring_frame``); refused when a modifier changes the grid (``check_modifiers``)."""
    volume, grid = object_space_volume(obj)
    return in_scoring_frame(volume, obj, grid)


def object_space_volume(obj):
    """(the grid ``obj``'s material renders, as its .vdb holds it in object space; that grid's name)."""
    from ..core.formats import read_volume

    check_modifiers(obj)  # first: a volume made by geometry nodes may have no file at all
    path = _object_file(obj)
    grid = scored_grid(obj, path)
    key = (str(path), _stamp(path), grid)
    if _LAST_READ.get("key") != key:
        _LAST_READ.clear()  # one volume held: the transfer function and the scoring read the same file in turn
        _LAST_READ.update(key=key, volume=read_volume(path, grid=grid))
    return _LAST_READ["volume"], grid


_LAST_READ: dict = {}


def _stamp(path: Path):
    status = file_status(path)
    return None if status is None else (status.st_mtime_ns, status.st_size)


def _object_file(obj) -> Path:
    if not obj.data.filepath:
        raise ViewselError(f"volume {obj.name!r} has no .vdb file set")
    path = Path(vdb_path(obj))
    _check_on_disk(path, f"the .vdb file of volume {obj.name!r}")
    return path


def scored_grid(obj, path: Path) -> str:
    """The grid scored: the one the add-on's import chose for its own material, else the one the material reads.

    A material that cannot be read (scored with the Transfer Function override) leaves the file's own choice:
    its "density" grid, or its only float grid; without the override, reading its transfer function says why.
    """
    from ..core.formats import vdb
    from . import material, shader_tree

    own = obj.get(PROP_GRID)
    if own and material.is_own(obj):
        return own
    try:
        return shader_tree.grid_read(obj, vdb.list_grids(path))
    except ViewselError:
        return vdb.chosen_grid(path, None)


# ----------------------------------------------------------------------------- the object as it sits in the scene


def world_scale(obj) -> np.ndarray:
    """How long one object unit along each of the object's axes is in the world (the matrix' column lengths)."""
    return np.linalg.norm(np.array(obj.matrix_world)[:3, :3], axis=0)


def scaled_as_made(obj) -> bool:
    """Whether ``obj`` is at the scale the add-on gave it: 1, or the real size it set with its material's density
    made up for (``units.show_at_real_size``): its voxels are then as opaque as its ramp says."""
    from .units import PROP_METRES

    made = float(obj.get(PROP_METRES, 1.0))
    return bool(np.allclose(world_scale(obj), made, rtol=1e-6, atol=1e-9))


FRAME_SETTING = "object_frame"  # in a Result's settings: its frame's axes in object space (absent: object space)


def _grid_matrix(obj, grid: str | None):
    """The grid's index-to-object matrix as Blender renders it (``VolumeGrid.matrix_object``), None unknown."""
    grids = obj.data.grids
    if grid is None or not grids.load() or grids.get(grid) is None:
        return None
    return np.array(grids[grid].matrix_object)


def _frame(obj, grid_matrix) -> tuple[np.ndarray, np.ndarray]:
    """(the scoring frame's axes in object space (3x3, columns): the grid's index axes at world lengths; the world
    length of one step along each: a voxel's edges, or without the grid's matrix one object unit's).

    Scoring happens in this frame, so a non-uniformly scaled object, or a grid rotated by its own transform,
    is swept along its voxels with the path lengths the renderer integrates.
    """
    axes = np.eye(3) if grid_matrix is None else grid_matrix[:3, :3]
    lengths = np.linalg.norm(np.array(obj.matrix_world)[:3, :3] @ axes, axis=0)
    if not np.all(lengths > 0):
        raise ViewselError(f"volume {obj.name!r} is scaled to nothing along an axis: no view sees it")
    return axes / lengths, lengths


def _is_object_space(frame) -> bool:
    return bool(np.allclose(frame, np.eye(3), rtol=0.0, atol=1e-6))


def in_scoring_frame(volume, obj, grid: str | None = None):
    """``volume`` (grid ``grid`` of ``obj``, read in object space) in its scoring frame (``_frame``)."""
    from ..core.formats.common import ORIENTATION_NOTE

    grid_matrix = _grid_matrix(obj, grid)
    frame, lengths = _frame(obj, grid_matrix)
    notes = tuple(n for n in volume.notes if grid_matrix is None or n != ORIENTATION_NOTE)  # applied here
    if _is_object_space(frame):
        return volume if notes == volume.notes else volume.with_data(volume.data, notes=notes)
    world = np.array(obj.matrix_world)[:3, :3] @ frame
    if not np.allclose(world.T @ world, np.eye(3), atol=1e-4):
        notes += (f"the transform of {obj.name!r} shears its grid (a rotated child of a non-uniformly scaled parent): "
                  "scored with the lengths of its axes only",)  # fmt: skip
    spacing = lengths if grid_matrix is not None else lengths * np.asarray(volume.spacing)
    origin = np.linalg.solve(frame, np.asarray(volume.origin))
    return volume.with_data(volume.data, spacing=tuple(spacing.tolist()), origin=tuple(origin.tolist()), notes=notes)


def current_frame(obj) -> np.ndarray:
    """The scoring frame ``obj`` is scored in now (``_frame`` of the grid its material reads)."""
    path = Path(vdb_path(obj))
    grid = scored_grid(obj, path) if file_status(path) is not None else None
    return _frame(obj, _grid_matrix(obj, grid))[0]


def scoring_matrix(obj, result=None) -> np.ndarray:
    """World from the scoring frame of ``result`` (None: the one ``obj`` is scored in now): the object's matrix
    times the frame's axes, so a result is placed as it was scored, where the object sits now."""
    matrix = np.array(obj.matrix_world)
    if result is None:
        frame = current_frame(obj)
    else:
        frame = np.asarray(result.settings.get(FRAME_SETTING, np.eye(3)), dtype=np.float64)
    if not _is_object_space(frame):
        matrix[:3, :3] = matrix[:3, :3] @ frame
    return matrix


def note_frame(result, frame) -> None:
    """Note in ``result`` the scoring frame it was scored in, unless that is object space."""
    if not _is_object_space(frame):
        result.settings[FRAME_SETTING] = [[float(v) for v in row] for row in frame]


def noting_frame(generator, obj):
    """``generator`` (a pipeline run on ``obj``), its Result noting the frame it is scored in (``note_frame``).

    The frame is read now, while the object is there: the run may outlive it (deleted, undone)."""
    return _noted(generator, current_frame(obj))


def _noted(generator, frame):
    result = yield from generator
    note_frame(result, frame)
    return result


def density_scale(obj) -> float:
    """What Blender multiplies a volume's shader density by: in its Object render space (the default), one over
    the length the object's matrix gives (1, 1, 1) / sqrt(3) (``BKE_volume_density_scale``); 1 in World space."""
    if obj.data.render.space != "OBJECT":
        return 1.0
    return float(1.0 / np.linalg.norm(np.array(obj.matrix_world)[:3, :3] @ (np.ones(3) / math.sqrt(3.0))))


# Geometry-node trees made only of these pass the grid through as the file has it.
_PASSING_NODES = ("NodeGroupInput", "NodeGroupOutput", "NodeReroute", "NodeFrame")


def check_modifiers(obj) -> None:
    """Refuse a volume whose render modifiers change its grid: what renders is then not what the files hold."""
    for modifier in obj.modifiers:
        if not modifier.show_render:
            continue
        if modifier.type == "NODES" and _passes_grid(modifier.node_group):
            continue
        raise ViewselError(
            f"volume {obj.name!r}: its modifier {modifier.name!r} ({modifier.type.replace('_', ' ').title()}) changes "
            "the grid it renders, so its .vdb files are not what is seen. Turn the modifier off for renders (its "
            "camera icon) to score the files, or bake the result to .vdb files and score a volume of those"
        )


def _passes_grid(tree) -> bool:
    """Whether a geometry-nodes tree hands its input geometry to its output untouched."""
    if tree is None or any(node.bl_idname not in _PASSING_NODES for node in tree.nodes):
        return False
    output = next((n for n in tree.nodes if n.bl_idname == "NodeGroupOutput" and n.is_active_output), None)
    socket = None if output is None or not len(output.inputs) else output.inputs[0]
    while socket is not None and socket.is_linked:
        node = socket.links[0].from_node
        if node.bl_idname == "NodeGroupInput":
            return True
        socket = node.inputs[0] if node.bl_idname == "NodeReroute" else None
    return False


def is_sequence(obj) -> bool:
    """Whether ``obj`` is a volume sequence object."""
    return obj is not None and obj.type == "VOLUME" and obj.data.is_sequence


def sequence_steps(obj):
    """The steps a volume sequence object shows, in frame order: every file it shows must be on disk.

    Blender shows file number ``1 + frame_offset + i`` at frame ``frame_start + i``, for the sequence's
    ``frame_duration`` frames (none when that is 0).
    """
    from ..core import series

    volume = obj.data
    first = Path(vdb_path(obj))
    check_modifiers(obj)
    if volume.frame_duration < 1:
        raise ViewselError(f"the volume sequence {obj.name!r} shows no frame: set its Frames", first)
    files = []
    for i in range(volume.frame_duration):
        path = sequence_file(first, 1 + volume.frame_offset + i)
        if path is None:
            raise ViewselError(f"volume {obj.name!r} is a sequence, but its file name has no frame number", first)
        _check_on_disk(path, f"the file that volume {obj.name!r} shows at frame {volume.frame_start + i}")
        files.append(path)
    grid = scored_grid(obj, files[0])
    return [in_scoring_frame(step, obj, grid) for step in series.read_series(files, grid=grid)]
