# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume file readers: every supported format becomes one ``VolumeData``.

All readers return float32 arrays indexed ``data[x, y, z]`` (C-contiguous),
with x the fastest-varying axis on disk. A 4D file is a time series; ``step``
picks one frame. Every bad input raises ``ViewselError`` naming the file.

The file's orientation (axis flips, rotations in a NIfTI affine, NRRD space
directions, VDB transform) is not applied: object space is the index grid
scaled by the voxel spacing and shifted by the origin. A note says so when a
file had such an orientation.
"""

from __future__ import annotations

import contextlib
import glob
import importlib.util
import math
import os
import struct
import sys
from pathlib import Path

import numpy as np

from .errors import ViewselError
from .volume import VolumeData

SUPPORTED_EXTENSIONS = (".vdb", ".npy", ".nrrd", ".nhdr", ".nii", ".nii.gz", ".raw")

# Grid types whose values are one number per voxel; copyToArray fills a float32 array from them.
_SCALAR_GRID_TYPES = ("FloatGrid", "DoubleGrid", "Int32Grid", "Int64Grid", "BoolGrid")
_FLOAT_GRID_TYPES = ("FloatGrid", "DoubleGrid")
# A dense copy bigger than this (4 GiB of float32) is almost surely a mistake, not a volume to score.
_MAX_DENSE_VOXELS = 1 << 30
# write_vdb records the dense index box here, so a round trip restores zero borders that VDB leaves inactive.
_META_INDEX_MIN = "viewsel_index_min"
_META_INDEX_MAX = "viewsel_index_max"
_VDB_MAGIC = 0x56444220  # "VDB " as an int64, the first 8 bytes of every .vdb file
_VDB_NAME_LIMIT = 1 << 16  # grid, type and metadata names are short; a huge length is corruption
_VDB_META_SIZES = {"bool": 1, "int32": 4, "int64": 8, "float": 4, "double": 8, "vec2i": 8, "vec2s": 8, "vec2d": 16}
_VDB_META_SIZES.update({"vec3i": 12, "vec3s": 12, "vec3d": 24, "vec4i": 16, "vec4s": 16, "vec4d": 32})
_VDB_META_SIZES.update({"mat4s": 64, "mat4d": 128})
_VDB_MAP_TYPES = ("AffineMap", "UnitaryMap", "ScaleMap", "UniformScaleMap", "TranslationMap", "ScaleTranslateMap")
_VDB_MAP_TYPES += ("UniformScaleTranslateMap", "NonlinearFrustumMap")
_NRRD_SPATIAL_KINDS = ("domain", "space", "none", "???", "")

_openvdb = None


# ----------------------------------------------------------------------------- dispatch


def volume_extension(path: Path) -> str:
    name = path.name.lower()
    # Longest first, so ".nii.gz" wins over any shorter match.
    for ext in sorted(SUPPORTED_EXTENSIONS, key=len, reverse=True):
        if name.endswith(ext):
            return ext
    return path.suffix.lower()


def _stem(path: Path) -> str:
    ext = volume_extension(path)
    return path.name[: -len(ext)] if ext and path.name.lower().endswith(ext) else path.stem


def check_file(path: Path) -> None:
    if not path.exists():
        raise ViewselError("no such file", path)
    if path.is_dir():
        raise ViewselError("is a directory, not a volume file", path)


def read_volume(
    path,
    *,
    grid: str | None = None,
    step: int | None = None,
    shape=None,
    dtype=None,
    nan_as_zero: bool = False,
) -> VolumeData:
    """Read one volume (or one step of a 4D time series) from ``path``.

    ``grid`` picks a VDB grid, ``step`` a frame of a 4D file, ``shape``/``dtype`` describe a .raw file.
    NaN/Inf voxels are an error unless ``nan_as_zero``, which sets them to the lowest finite value.
    """
    path = Path(os.fspath(path)).expanduser()
    check_file(path)
    ext = volume_extension(path)
    if step is not None and (not isinstance(step, (int, np.integer)) or isinstance(step, bool) or step < 0):
        raise ViewselError(f"--step must be a non-negative integer, got {step!r}", path)
    notes: list[str] = []
    origin = (0.0, 0.0, 0.0)
    if ext == ".vdb":
        data, spacing, origin = _read_vdb(path, grid, notes)
        data, step_used = _pick_step(data, step, path, axis=None)
    elif ext == ".npy":
        data, step_used = _read_npy(path, step)
        spacing = (1.0, 1.0, 1.0)
    elif ext in (".nrrd", ".nhdr"):
        data, spacing, origin, step_used = _read_nrrd(path, step, notes)
    elif ext in (".nii", ".nii.gz"):
        data, spacing, origin, step_used = _read_nifti(path, step, notes)
    elif ext == ".raw":
        data = _read_raw(path, shape, dtype)
        data, step_used = _pick_step(data, step, path, axis=None)
        spacing = (1.0, 1.0, 1.0)
    else:
        supported = ", ".join(SUPPORTED_EXTENSIONS)
        raise ViewselError(f"unknown volume format {ext or '(no extension)'!r}; supported: {supported}", path)

    data, empty = finish_volume(data, path, nan_as_zero, notes)
    return VolumeData(
        empty=empty,
        data=data,
        spacing=spacing,
        name=_stem(path),
        source=str(path),
        step=step_used,
        origin=tuple(float(o) for o in origin),
        notes=tuple(notes),
    )


def _as_numeric(data: np.ndarray, path: Path) -> np.ndarray:
    # Only bool/int/float convert to float32 without losing meaning (complex would drop its imaginary part).
    if data.dtype.kind not in "biuf":
        raise ViewselError(f"voxel type {data.dtype} is not a real number type", path)
    return data


def _pick_step(data: np.ndarray, step: int | None, path: Path, axis: int | None) -> tuple[np.ndarray, int | None]:
    """Return (3D frame, step) for a 3D or 4D array; ``axis`` is the time axis of a 4D one (default last)."""
    if data.ndim == 3:
        if step not in (None, 0):
            raise ViewselError(f"--step {step} given, but the file holds one 3D volume, not a time series", path)
        return data, None
    if data.ndim == 4:
        axis = data.ndim - 1 if axis is None else axis
        count = data.shape[axis]
        index = 0 if step is None else int(step)
        if count == 0:
            raise ViewselError(f"empty time series (shape {tuple(data.shape)})", path)
        if index >= count:
            raise ViewselError(f"--step {index} is out of range: the file has {count} steps (0..{count - 1})", path)
        return np.take(data, index, axis=axis), index
    raise ViewselError(f"expected a 3D volume or a 4D time series, got shape {tuple(data.shape)}", path)


def finish_volume(
    data: np.ndarray, path: Path, nan_as_zero: bool, notes: list[str]
) -> tuple[np.ndarray, np.ndarray | None]:
    """Check size and finiteness; return C-contiguous float32 and the mask of empty (NaN/Inf) voxels or None."""
    if data.ndim != 3:
        raise ViewselError(f"expected a 3D volume, got shape {tuple(data.shape)}", path)
    if data.size == 0:
        raise ViewselError(f"empty volume (shape {tuple(data.shape)})", path)
    data = np.ascontiguousarray(_as_numeric(data, path), dtype=np.float32)
    finite = np.isfinite(data)
    bad = int(data.size - np.count_nonzero(finite))
    if bad:
        if not nan_as_zero:
            raise ViewselError(f"{bad} voxels are NaN or Inf; pass --nan-as-zero to treat them as empty", path)
        if bad == data.size:
            raise ViewselError("every voxel is NaN or Inf", path)
        # The lowest finite value keeps the transfer function's range intact; 0 could lie outside the data's
        # range. The returned mask gives these voxels zero opacity and keeps them out of the histogram.
        low = float(data[finite].min())
        if not data.flags.writeable or not data.flags.owndata:
            data = data.copy()
        data[~finite] = low
        notes.append(f"{bad} NaN/Inf voxels treated as 0 opacity")
        return data, ~finite
    return data, None


def _clean_spacing(values, path: Path, notes: list[str]) -> tuple[float, float, float]:
    out = []
    for v in values:
        v = float(v)
        out.append(v if math.isfinite(v) and v > 0 else None)
    if any(v is None for v in out):
        notes.append(f"voxel spacing missing or invalid in {path.name}; using 1 on those axes")
    return tuple(1.0 if v is None else v for v in out)


def _is_axis_aligned(matrix: np.ndarray) -> bool:
    """True when the 3x3 direction matrix (rows = axes) is diagonal with positive entries."""
    diag = np.diag(matrix)
    off = matrix - np.diag(diag)
    scale = max(float(np.abs(diag).max()), 1e-30)
    return bool(np.all(diag > 0) and np.abs(off).max() <= 1e-6 * scale)


_ORIENTATION_NOTE = "the file's orientation (axis flips or rotation) is not applied; axes follow the voxel index order"


# ----------------------------------------------------------------------------- .npy


def _read_npy(path: Path, step: int | None) -> tuple[np.ndarray, int | None]:
    try:
        # mmap, so picking one step of a big 4D file reads only that step.
        data = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as .npy ({describe_error(e)})", path) from None
    if not isinstance(data, np.ndarray):
        raise ViewselError("expected one array, not an archive", path)
    _as_numeric(data, path)
    frame, step_used = _pick_step(data, step, path, axis=None)
    try:
        return np.array(frame, dtype=np.float32), step_used
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as .npy ({describe_error(e)})", path) from None


# ----------------------------------------------------------------------------- .nrrd / .nhdr


def _nrrd_axes(header, ndim: int, path: Path):
    """(kinds, space directions, time axis or None) of an NRRD header; a non-spatial axis in 3D is an error."""
    kinds = [str(k).lower() for k in header.get("kinds", [])] or ["domain"] * ndim
    directions = header.get("space directions")

    def non_spatial(axis: int) -> bool:
        if axis < len(kinds) and kinds[axis] not in _NRRD_SPATIAL_KINDS:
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


def _read_nrrd(path: Path, step: int | None, notes: list[str]):
    import nrrd

    try:
        # index_order="F" (pynrrd's default) gives data[x, y, z] with x the fastest axis on disk.
        data, header = nrrd.read(str(path), index_order="F")
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NRRD ({describe_error(e)})", path) from None
    _as_numeric(data, path)
    ndim = data.ndim
    _kinds, directions, time_axis = _nrrd_axes(header, ndim, path)
    spacings = header.get("spacings")
    frame, step_used = _pick_step(data, step, path, axis=time_axis)
    axes = [a for a in range(ndim) if a != time_axis]

    spacing = (1.0, 1.0, 1.0)
    origin = (0.0, 0.0, 0.0)
    if directions is not None:
        matrix = np.asarray([directions[a] for a in axes], dtype=float)
        if matrix.shape[1] == 3 and not np.isnan(matrix).any():
            spacing = _clean_spacing(np.linalg.norm(matrix, axis=1), path, notes)
            if not _is_axis_aligned(matrix):
                notes.append(_ORIENTATION_NOTE)
        else:
            notes.append(f"unusual 'space directions' in {path.name}; using spacing 1")
    elif spacings is not None:
        spacing = _clean_spacing([spacings[a] for a in axes], path, notes)
    space_origin = header.get("space origin")
    if space_origin is not None:
        o = np.asarray(space_origin, dtype=float).ravel()
        if o.size == 3 and np.all(np.isfinite(o)):
            origin = tuple(o)
    return frame, spacing, origin, step_used


# ----------------------------------------------------------------------------- .nii / .nii.gz


def _read_nifti(path: Path, step: int | None, notes: list[str]):
    import nibabel

    try:
        img = nibabel.load(str(path))
        shape = tuple(int(n) for n in img.shape)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None
    # Trailing singleton axes (a 5D header with t = 1, say) carry nothing.
    while len(shape) > 4 and shape[-1] == 1:
        shape = shape[:-1]
    if len(shape) not in (3, 4):
        raise ViewselError(f"expected a 3D volume or a 4D time series, got shape {shape}", path)
    step_used = None
    try:
        if len(shape) == 4:
            count = shape[3]
            index = 0 if step is None else int(step)
            if count == 0:
                raise ViewselError(f"empty time series (shape {shape})", path)
            if index >= count:
                raise ViewselError(f"--step {index} is out of range: the file has {count} steps (0..{count - 1})", path)
            # Slicing the proxy reads (and scales) one frame only, not the whole series.
            frame = np.asarray(img.dataobj[(slice(None),) * 3 + (index,) + (0,) * (len(img.shape) - 4)])
            step_used = index
        else:
            if step not in (None, 0):
                raise ViewselError(f"--step {step} given, but the file holds one 3D volume, not a time series", path)
            frame = img.get_fdata(dtype=np.float32).reshape(shape)
    except ViewselError:
        raise
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as NIfTI ({describe_error(e)})", path) from None
    zooms = tuple(img.header.get_zooms()[:3]) + (1.0,) * max(0, 3 - len(img.header.get_zooms()))
    spacing = _clean_spacing(zooms, path, notes)
    affine = np.asarray(img.affine, dtype=float)
    origin = tuple(affine[:3, 3]) if np.all(np.isfinite(affine[:3, 3])) else (0.0, 0.0, 0.0)
    # The affine's columns are the voxel axes in world space.
    if not _is_axis_aligned(affine[:3, :3].T):
        notes.append(_ORIENTATION_NOTE)
    return frame, spacing, origin, step_used


# ----------------------------------------------------------------------------- .raw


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
    except TypeError:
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
    try:
        flat = np.fromfile(path, dtype=dt)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read ({describe_error(e)})", path) from None
    # x fastest on disk: Fortran order gives data[x, y, z].
    return flat.reshape(dims, order="F")


# ----------------------------------------------------------------------------- OpenVDB


def import_openvdb(path=None):
    """Return the ``openvdb`` module, from the environment or from inside the bpy wheel, without importing bpy."""
    global _openvdb
    if _openvdb is not None:
        return _openvdb
    try:
        import openvdb

        _openvdb = openvdb
        return openvdb
    except ImportError:
        pass
    module = _load_bundled_openvdb()
    if module is None:
        raise ViewselError("reading .vdb needs the openvdb module that ships with Blender (pip install bpy)", path)
    _openvdb = module
    return module


def _load_bundled_openvdb():
    try:
        spec = importlib.util.find_spec("bpy")
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    roots = list(spec.submodule_search_locations or [])
    if not roots and spec.origin and os.path.isabs(spec.origin):  # inside Blender bpy is "built-in": no folder
        roots = [os.path.dirname(spec.origin)]
    this = f"python{sys.version_info.major}.{sys.version_info.minor}"
    for root in roots:
        # <bpy>/<blender version>/python/lib/python3.X/site-packages, the same path bpy itself adds.
        found = sorted(glob.glob(os.path.join(root, "*", "python", "lib", "python3.*", "site-packages")))
        found.sort(key=lambda d: this not in d)  # this interpreter's version first
        for site in found:
            if not glob.glob(os.path.join(site, "openvdb*")):
                continue
            if site not in sys.path:
                sys.path.append(site)
            try:
                import openvdb

                return openvdb
            except ImportError:
                continue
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
    _check_vdb_layout(path)
    try:
        return vdb.readAllGridMetadata(str(path))
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as OpenVDB ({describe_error(e)})", path) from None


def list_grids(path) -> list[str]:
    """Names of the grids in a .vdb file, in file order."""
    path = Path(os.fspath(path)).expanduser()
    check_file(path)
    if volume_extension(path) != ".vdb":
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
    raise ViewselError(f"no 'density' grid; pick one with --grid (grids: {listing})", path)


def _read_vdb(path: Path, grid: str | None, notes: list[str]):
    vdb = import_openvdb(path)
    meta = _choose_grid(_read_metadata(path), grid, path)
    name = meta.name
    kind = _grid_type(meta)
    if kind not in _SCALAR_GRID_TYPES:
        raise ViewselError(f"grid {name!r} is a {kind}; only scalar grids hold a volume", path)
    try:
        g = vdb.read(str(path), name)
        lo, hi = g.evalActiveVoxelBoundingBox()
        empty = g.activeVoxelCount() == 0
        md = g.metadata
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read grid {name!r} as OpenVDB ({describe_error(e)})", path) from None
    if empty:
        raise ViewselError(f"grid {name!r} has no active voxels", path)
    lo, hi = np.asarray(lo, dtype=np.int64), np.asarray(hi, dtype=np.int64)
    # Restore the dense box write_vdb saved: zero borders are inactive in VDB and would shrink the volume.
    if _META_INDEX_MIN in md and _META_INDEX_MAX in md:
        try:
            lo = np.minimum(lo, np.rint(np.asarray(md[_META_INDEX_MIN], dtype=float)).astype(np.int64))
            hi = np.maximum(hi, np.rint(np.asarray(md[_META_INDEX_MAX], dtype=float)).astype(np.int64))
        except (TypeError, ValueError):
            pass
    dims = tuple(int(n) for n in hi - lo + 1)
    if math.prod(dims) > _MAX_DENSE_VOXELS:
        raise ViewselError(f"grid {name!r} spans {dims[0]}x{dims[1]}x{dims[2]} voxels, too many to read densely", path)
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
    elif not _is_axis_aligned(axes):
        notes.append(_ORIENTATION_NOTE)
    return data, _clean_spacing(spacing, path, notes), tuple(origin)


def write_vdb(volume: VolumeData, path, grid_name: str = "density") -> Path:
    """Write ``volume`` as a fog-volume FloatGrid whose transform carries its spacing and origin."""
    path = Path(os.fspath(path)).expanduser()
    vdb = import_openvdb(path)
    data = np.ascontiguousarray(volume.data, dtype=np.float32)  # copyFromArray misreads strided arrays
    if not np.all(np.isfinite(data)):
        raise ViewselError("cannot write NaN or Inf voxels to a VDB grid", path)
    sx, sy, sz = volume.spacing
    ox, oy, oz = volume.origin
    # A 4x4 matrix (row vectors, translation in the last row) allows a different spacing per axis.
    matrix = [[sx, 0.0, 0.0, 0.0], [0.0, sy, 0.0, 0.0], [0.0, 0.0, sz, 0.0], [ox, oy, oz, 1.0]]
    tmp = path.with_name(path.name + ".tmp")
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
        os.replace(tmp, path)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise ViewselError(f"cannot write VDB ({describe_error(e)})", path) from None
    return path


# ----------------------------------------------------------------------------- time series


def count_steps(path) -> int:
    """How many steps ``read_volume(path, step=...)`` accepts: the 4th axis of a 4D file, else 1.

    Reads headers only (a memory map for .npy), so it is cheap on big series.
    """
    path = Path(os.fspath(path)).expanduser()
    check_file(path)
    ext = volume_extension(path)
    shape: tuple[int, ...] = ()
    try:
        if ext == ".npy":
            shape = tuple(np.load(path, allow_pickle=False, mmap_mode="r").shape)
            return shape[-1] if len(shape) == 4 else 1
        if ext in (".nrrd", ".nhdr"):
            import nrrd

            header = nrrd.read_header(str(path))
            sizes = [int(n) for n in header.get("sizes", [])]
            _kinds, _dirs, axis = _nrrd_axes(header, len(sizes), path)
            return sizes[axis] if axis is not None else 1
        if ext in (".nii", ".nii.gz"):
            import nibabel

            shape = tuple(int(n) for n in nibabel.load(str(path)).shape)
            while len(shape) > 4 and shape[-1] == 1:
                shape = shape[:-1]
            return shape[3] if len(shape) == 4 else 1
    except ViewselError:
        raise
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read the header ({describe_error(e)})", path) from None
    if ext in SUPPORTED_EXTENSIONS:
        return 1  # .vdb and .raw hold one volume
    raise ViewselError(
        f"unknown volume format {ext or '(no extension)'!r}; supported: {', '.join(SUPPORTED_EXTENSIONS)}", path
    )


# ----------------------------------------------------------------------------- importance


def read_importance(path, like: VolumeData, **kw) -> VolumeData:
    """Read a per-voxel importance volume matching ``like``'s shape; values must be >= 0."""
    volume = read_volume(path, **kw)
    if volume.shape != like.shape:
        raise ViewselError(f"importance volume has shape {volume.shape}, but the volume has shape {like.shape}", path)
    negative = int(np.count_nonzero(volume.data < 0))
    if negative:
        raise ViewselError(f"importance must be >= 0, but {negative} voxels are negative", path)
    return volume


def describe_error(e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {text}" if text else type(e).__name__
