# SPDX-License-Identifier: GPL-3.0-or-later
"""OpenVDB ``.vdb``, read and written with the openvdb module that ships with Blender.

One scalar grid becomes one volume: ``--grid`` names it, else ``density`` or the only float grid.
The file's layout is checked before openvdb reads it (see ``_check_vdb_layout``).
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.util
import os
import struct
import sys
from pathlib import Path

import numpy as np

from ..errors import ViewselError
from ..paths import os_error, temporary_name
from ..volume import VolumeData
from .common import (
    OPTION_MARK,
    ORIENTATION_NOTE,
    Format,
    Frame,
    ReadOptions,
    check_dense_read,
    check_file,
    clean_spacing,
    describe_error,
    is_axis_aligned,
    option_error,
    pick_step,
    user_path,
)

EXTENSION = ".vdb"
# Grid types whose values are one number per voxel; copyToArray fills a float32 array from them.
_SCALAR_GRID_TYPES = ("FloatGrid", "DoubleGrid", "Int32Grid", "Int64Grid", "BoolGrid")
_FLOAT_GRID_TYPES = ("FloatGrid", "DoubleGrid")
# write_vdb records the dense index box here, so a round trip restores zero borders that VDB leaves inactive.
_META_INDEX_MIN = "viewsel_index_min"
_META_INDEX_MAX = "viewsel_index_max"
_VDB_MAGIC = 0x56444220  # "VDB " as an int64, the first 8 bytes of every .vdb file
_BLOSC_PAD_BYTES = 128  # openvdb packs arrays shorter than this padded to this size
_VDB_NAME_LIMIT = 1 << 16  # grid, type and metadata names are short; a huge length is corruption
_VDB_META_SIZES = {"bool": 1, "int32": 4, "int64": 8, "float": 4, "double": 8, "vec2i": 8, "vec2s": 8, "vec2d": 16}
_VDB_META_SIZES.update({"vec3i": 12, "vec3s": 12, "vec3d": 24, "vec4i": 16, "vec4s": 16, "vec4d": 32})
_VDB_META_SIZES.update({"mat4s": 64, "mat4d": 128})
_VDB_MAP_TYPES = ("AffineMap", "UnitaryMap", "ScaleMap", "UniformScaleMap", "TranslationMap", "ScaleTranslateMap")
_VDB_MAP_TYPES += ("UniformScaleTranslateMap", "NonlinearFrustumMap")


def import_openvdb(path=None):
    """Return the ``openvdb`` module: importable as it is inside Blender, else the one the pip bpy module carries."""
    try:
        import openvdb

        return openvdb
    except ImportError:
        pass
    bundled = _bundled_openvdb()
    if bundled is None:
        raise ViewselError("reading .vdb needs the openvdb module that ships with Blender (pip install bpy)", path)
    return bundled


def _bundled_openvdb():
    """The openvdb bindings in the pip bpy module's folder (``bpy/<version>/python/lib/[pythonX.Y/]site-packages``),
    loaded from their file; None where there are none.

    NOTE: not through ``bpy.utils.expose_bundled_modules()``: the core never loads bpy (a .vdb read in a plain
    process or on a cluster worker then costs no Blender start), and that call puts the folder on sys.path, which
    the extension rules forbid us to do. The bindings find their libraries beside them by themselves.
    """
    spec = importlib.util.find_spec("bpy")  # where bpy is, without importing it
    if spec is None or spec.origin is None:
        return None
    root = Path(spec.origin).parent
    line = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    folders = [*root.glob(f"*/python/lib/{line}/site-packages"), *root.glob("*/python/lib/site-packages")]  # Windows
    for file in sorted(f for folder in folders for f in folder.glob("openvdb*")):
        if not file.name.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)):
            continue
        module_spec = importlib.util.spec_from_file_location("openvdb", file)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules["openvdb"] = module  # as an import would: one module, whoever imports it next
        try:
            module_spec.loader.exec_module(module)
        except ImportError:
            del sys.modules["openvdb"]
            return None
        return module
    return None


def _grid_type(grid) -> str:
    return type(grid).__name__


class _VdbWalker:
    """Bounds-checked little-endian reads over a .vdb file; any overrun or bad field is a ViewselError."""

    def __init__(self, f, size: int, path: Path):
        self.f, self.size, self.path = f, size, path

    def fail(self, why: str):
        raise ViewselError(f"corrupt or truncated OpenVDB file ({why})", self.path)

    def take(self, n: int) -> bytes:
        out = self.f.read(n) if 0 <= n <= self.size else b""
        if len(out) != n:
            self.fail(f"it ends at byte {self.size}, inside a field")
        return out

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))

    def blob(self, limit: int) -> bytes:
        (n,) = self.unpack("I")
        if n > limit:
            self.fail(f"a {n}-byte field at byte {self.f.tell() - 4}")
        return self.take(n)

    def text(self) -> str:
        # Names reach Python as str; invalid UTF-8 there aborts the whole process inside nanobind.
        try:
            return self.blob(_VDB_NAME_LIMIT).decode("utf-8")
        except UnicodeDecodeError:
            self.fail(f"a name that is not text near byte {self.f.tell()}")

    def meta_map(self, end: int) -> None:
        (count,) = self.unpack("I")
        if count > _VDB_NAME_LIMIT:
            self.fail(f"{count} metadata entries")
        for _ in range(count):
            self.text()
            kind = self.text()
            value = self.blob(max(0, end - self.f.tell() - 4))
            if kind in _VDB_META_SIZES and len(value) != _VDB_META_SIZES[kind]:
                self.fail(f"a {kind} metadata value of {len(value)} bytes")
            if kind == "string":
                try:
                    value.decode("utf-8")
                except UnicodeDecodeError:
                    self.fail("a string metadata value that is not text")
            if kind == "__delayedload":
                self.delayed_load(value)

    def delayed_load(self, value: bytes) -> None:
        """Check a ``__delayedload`` value, whose count sizes two arrays openvdb makes before reading them.

        NOTE: its layout (openvdb/io/DelayedLoadMetadata.cc, readValue): a count; the leaves' masks, count
        bytes or blosc-packed; their sizes, count x 8 bytes, blosc-packed, or none (0xFFFFFFFF). A damaged
        count made openvdb allocate gigabytes and misread the rest of the file for over a minute.
        """
        if not value:
            return
        if len(value) < 12:
            self.fail("a delayed-load metadata value too short for its header")
        count, packed = struct.unpack_from("<II", value)
        if count > self.size:  # every leaf takes at least a byte of the file
            self.fail(f"a delayed-load count of {count} leaves in a file of {self.size} bytes")
        end = self._delayed_part(value, 8, packed, count)
        if end + 4 > len(value):
            self.fail("a delayed-load metadata value cut short")
        (packed,) = struct.unpack_from("<I", value, end)
        if packed != 0xFFFFFFFF:
            self._delayed_part(value, end + 4, packed, count * 8)

    def _delayed_part(self, value: bytes, start: int, packed: int, raw_size: int) -> int:
        """The end of one array of a delayed-load value: ``raw_size`` bytes as they are, or ``packed`` by blosc."""
        if packed == 0:
            end = start + raw_size
        else:
            end = start + packed
            # A blosc buffer's 16-byte header holds its unpacked size at bytes 4..8.
            unpacked = struct.unpack_from("<I", value, start + 4)[0] if packed >= 16 and end <= len(value) else None
            # NOTE: openvdb pads an array shorter than 128 bytes to 128 before packing it
            # (points/StreamCompression.cc, BLOSC_PAD_BYTES), and its reader accepts that.
            if unpacked != raw_size and not (unpacked == _BLOSC_PAD_BYTES and raw_size <= _BLOSC_PAD_BYTES):
                self.fail("a delayed-load array whose packed size does not match its count")
        if end > len(value):
            self.fail("a delayed-load metadata value cut short")
        return end


def _check_vdb_layout(path: Path) -> None:
    """Walk the header, grid descriptors, grid metadata and transforms before openvdb reads the file.

    The openvdb module does not check its reads: a file cut short or with a damaged header can make it
    loop, allocate without bound or abort the process (all seen with Blender's bundled module), so the
    parts that hold lengths and names are checked here first. Damage inside a grid's tree is left to
    openvdb, which mostly raises there.
    """
    size = path.stat().st_size
    with open(path, "rb") as f:
        w = _VdbWalker(f, size, path)
        if f.read(8) != struct.pack("<q", _VDB_MAGIC):
            return  # not a VDB at all: openvdb says so cleanly ("not a VDB file")
        (version,) = w.unpack("I")
        newest = int(getattr(import_openvdb(path), "FILE_FORMAT_VERSION", 1 << 30))
        if version > newest:
            # openvdb only warns here, then misreads the rest; a damaged version field looks just like this.
            w.fail(f"format version {version}; this openvdb reads up to {newest}")
        if version < 222:
            return  # an older layout this walk does not know; leave it to openvdb
        w.take(8)  # library major, minor
        has_offsets = w.take(1) != b"\0"
        w.take(36)  # uuid
        w.meta_map(size)  # file metadata
        if not has_offsets:
            return  # a streamed file has no offsets to check
        (count,) = w.unpack("i")
        if count < 0:
            w.fail(f"grid count {count}")
        # Each descriptor is followed by its grid; the next descriptor starts at this grid's end.
        for _ in range(count):
            name = w.text().split("\x1e")[0]  # duplicate names carry a "\x1e<n>" suffix
            grid_type = w.text()
            w.text()  # instance parent
            grid_pos, block_pos, end_pos = w.unpack("qqq")
            if end_pos > size:
                raise ViewselError(
                    f"truncated OpenVDB file: grid {name!r} ends at byte {end_pos}, file has {size}", path
                )
            if not grid_type.startswith("Tree_") or not f.tell() <= grid_pos <= block_pos <= end_pos:
                w.fail(f"bad descriptor for grid {name!r}")
            f.seek(grid_pos)
            w.take(4)  # compression flags
            w.meta_map(block_pos)
            if w.text() not in _VDB_MAP_TYPES:
                w.fail(f"unknown transform in grid {name!r}")
            if f.tell() > block_pos:
                w.fail(f"grid {name!r} header runs into its data")
            f.seek(end_pos)


def _read_metadata(path: Path):
    vdb = import_openvdb(path)
    check_file(path)
    try:
        _check_vdb_layout(path)
    except OSError as error:
        raise os_error(error, path, "cannot read") from None
    try:
        return vdb.readAllGridMetadata(str(path))
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as OpenVDB ({describe_error(e)})", path) from None


def list_grids(path) -> list[str]:
    """Names of the grids in a .vdb file, in file order."""
    path = user_path(path)
    check_file(path)
    if not path.name.lower().endswith(EXTENSION):
        raise ViewselError("only .vdb files have grids", path)
    return [g.name for g in _read_metadata(path)]


def chosen_grid(path, grid: str | None = None) -> str:
    """The name of the grid ``read_volume`` reads from a .vdb for ``--grid`` (None: the default choice)."""
    path = Path(os.fspath(path))
    return _choose_grid(_read_metadata(path), grid, path).name


def _choose_grid(metas, grid: str | None, path: Path):
    names = [g.name for g in metas]
    listing = ", ".join(f"{g.name or '(unnamed)'}" for g in metas) or "none"
    if grid is not None:
        for g in metas:
            if g.name == grid:
                return g
        raise ViewselError(f"no grid {grid!r} (grids: {listing})", path)
    if "density" in names:
        return metas[names.index("density")]
    floats = [g for g in metas if _grid_type(g) in _FLOAT_GRID_TYPES]
    if len(floats) == 1:
        return floats[0]
    if not metas:
        raise ViewselError("the file holds no grids (is it truncated?)", path)
    raise option_error("grid", f"no 'density' grid; pick one with {OPTION_MARK} (grids: {listing})", path)


def _index_box(metadata, lo_key: str, hi_key: str):
    """The (lo, hi) index box that two metadata entries give, or None where they are absent or unusable."""
    try:
        lo, hi = (np.rint(np.asarray(metadata[key], dtype=float)).astype(np.int64) for key in (lo_key, hi_key))
    except (KeyError, TypeError, ValueError, OverflowError):
        return None
    return (lo, hi) if lo.shape == hi.shape == (3,) else None


def _dense_box(metadata, lo, hi):
    """The active box (lo, hi) grown to the dense box write_vdb saved: VDB leaves zero borders inactive."""
    saved = _index_box(metadata, _META_INDEX_MIN, _META_INDEX_MAX)
    return (lo, hi) if saved is None else (np.minimum(lo, saved[0]), np.maximum(hi, saved[1]))


def _check_grid_size(meta, name: str, path: Path) -> None:
    """Refuse, from the file's metadata alone, a grid whose dense copy cannot be made.

    NOTE: OpenVDB records each grid's active bounding box when it writes it (``file_bbox_min/max``): a
    sparse file of a few KB can span a grid that needs gigabytes as an array. Files without it are
    checked once the grid is read, before its array is made.
    """
    box = _index_box(meta.metadata, "file_bbox_min", "file_bbox_max")
    if box is None or np.any(box[1] < box[0]):  # no box, or an empty grid: the read says which
        return
    lo, hi = _dense_box(meta.metadata, *box)
    check_dense_read(tuple(int(n) for n in hi - lo + 1), 0, path, f"grid {name!r}")


def _read_vdb(path: Path, grid: str | None, notes: list[str]):
    vdb = import_openvdb(path)
    meta = _choose_grid(_read_metadata(path), grid, path)
    name = meta.name
    kind = _grid_type(meta)
    if kind not in _SCALAR_GRID_TYPES:
        raise ViewselError(f"grid {name!r} is a {kind}; only scalar grids hold a volume", path)
    _check_grid_size(meta, name, path)
    try:
        g = vdb.read(str(path), name)
        lo, hi = g.evalActiveVoxelBoundingBox()
        empty = g.activeVoxelCount() == 0
        md = g.metadata
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read grid {name!r} as OpenVDB ({describe_error(e)})", path) from None
    if empty:
        raise ViewselError(f"grid {name!r} has no active voxels", path)
    lo, hi = _dense_box(md, np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64))
    dims = tuple(int(n) for n in hi - lo + 1)
    check_dense_read(dims, 0, path, f"grid {name!r}")
    data = np.zeros(dims, dtype=np.float32)
    try:
        g.copyToArray(data, ijk=tuple(int(i) for i in lo))
        t = g.transform
        spacing = tuple(float(s) for s in t.voxelSize())
        origin = np.asarray(t.indexToWorld(tuple(float(i) for i in lo)), dtype=float)
        # Object-space axes from the transform; off-diagonal parts mean a rotation we do not apply.
        axes = np.asarray([t.indexToWorld(tuple(float(i) for i in lo + e)) for e in np.eye(3, dtype=np.int64)]) - origin
        linear = bool(t.isLinear)  # a property in the nanobind bindings, not a method
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read grid {name!r} as OpenVDB ({describe_error(e)})", path) from None
    if str(getattr(meta, "gridClass", "")).lower().replace("_", " ") == "level set":
        notes.append(f"grid {name!r} is a level set (signed distance), not a density")
    if not linear:
        notes.append(f"grid {name!r} has a non-linear (frustum) transform; using its voxel size at the origin")
    elif not is_axis_aligned(axes):
        notes.append(ORIENTATION_NOTE)
    return data, clean_spacing(spacing, path, notes), tuple(origin)


def write_vdb(volume: VolumeData, path, grid_name: str = "density") -> Path:
    """Write ``volume`` as a fog-volume FloatGrid whose transform carries its spacing and origin."""
    path = user_path(path)
    vdb = import_openvdb(path)
    data = np.ascontiguousarray(volume.data, dtype=np.float32)  # copyFromArray misreads strided arrays
    if not np.all(np.isfinite(data)):
        raise ViewselError("cannot write NaN or Inf voxels to a VDB grid", path)
    sx, sy, sz = volume.spacing
    ox, oy, oz = volume.origin
    # A 4x4 matrix (row vectors, translation in the last row) allows a different spacing per axis.
    matrix = [[sx, 0.0, 0.0, 0.0], [0.0, sy, 0.0, 0.0], [0.0, 0.0, sz, 0.0], [ox, oy, oz, 1.0]]
    tmp = temporary_name(path)  # its own name: two runs writing one name do not share a temporary file
    try:
        grid = vdb.FloatGrid()
        grid.copyFromArray(data, ijk=(0, 0, 0), tolerance=0.0)
        grid.transform = vdb.createLinearTransform(matrix)
        grid.name = grid_name
        grid.gridClass = getattr(getattr(vdb, "GridClass", None), "FOG_VOLUME", "fog volume")
        grid[_META_INDEX_MIN] = (0, 0, 0)
        grid[_META_INDEX_MAX] = tuple(int(n) - 1 for n in data.shape)
        # Write beside the target and rename, so a reader never sees half a file.
        vdb.write(str(tmp), [grid])
        _check_written(tmp, path)
        os.replace(tmp, path)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        with contextlib.suppress(OSError):
            tmp.unlink()
        why = e.message if isinstance(e, ViewselError) else describe_error(e)
        raise ViewselError(f"cannot write VDB ({why})", path) from None
    return path


def _check_written(written: Path, path: Path) -> None:
    """Check the file openvdb wrote: it reports no failed write (a full disk, a file size limit)."""
    with open(written, "rb") as f:
        whole = f.read(8) == struct.pack("<q", _VDB_MAGIC)
    try:
        if whole:
            _check_vdb_layout(written)
    except ViewselError:
        whole = False
    if not whole:
        raise ViewselError("the file written is incomplete: is the disk full, or a file size limit reached?", path)


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    data, spacing, origin = _read_vdb(path, options.grid, notes)
    data, step_used = pick_step(data, step, path, axis=None)
    return Frame(data, spacing, origin, step_used)


# One volume per file: a VDB series is a numbered sequence of files, as Blender writes them.
FORMAT = Format(name="OpenVDB", extensions=(EXTENSION,), library="openvdb", read=read)
