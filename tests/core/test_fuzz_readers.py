# SPDX-License-Identifier: GPL-3.0-or-later
"""Fuzzing the volume readers with hypothesis: whatever header and bytes a file holds, reading it gives a
volume or a one-line ViewselError naming the file; never another exception, never more than a bounded
amount of memory, never more than a bounded time.

Each format starts from files hypothesis builds field by field (headers with sizes, types, encodings and
offsets drawn from what the format allows and from what it does not) and from valid files it then
damages (bytes changed, the file cut short). The examples are derandomised, so CI runs the same ones
every time; together they take well under a minute.
"""

from __future__ import annotations

import gzip
import os
import struct
import tempfile
import tracemalloc
from datetime import timedelta
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blender_viewsel.core import series
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import count_steps, read_volume

# Peak bytes (Python and numpy) one read may take: the files are at most a few KB, so a reader that
# trusts a header's sizes is caught long before it could hurt the machine.
MEMORY_LIMIT = 64 << 20

FUZZ = settings(
    # VIEWSEL_FUZZ_EXAMPLES=5000 searches deeper by hand; CI keeps the default.
    max_examples=int(os.environ.get("VIEWSEL_FUZZ_EXAMPLES", "100")),
    derandomize=True,  # the same examples on every run: CI is deterministic
    database=None,
    deadline=timedelta(seconds=3),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)


def read_cleanly(name: str, content: bytes, read=read_volume, **kw) -> None:
    """Write ``content`` as ``name``, read it, and check the outcome: a volume or a ViewselError, in bounds."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(content)
        tracemalloc.start()
        try:
            read(path, **kw)
        except ViewselError as error:
            assert "\n" not in str(error)
            assert path.name in str(error) or (error.path and Path(error.path).name == path.name), str(error)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < MEMORY_LIMIT, f"{peak / 2**20:.0f} MiB for a file of {len(content)} bytes"


@st.composite
def damaged(draw, valid: bytes, head: int | None = None) -> bytes:
    """``valid`` with a few bytes changed (within its first ``head`` bytes) and perhaps cut short."""
    data = bytearray(valid)
    reach = min(len(data), head or len(data))
    for _ in range(draw(st.integers(0, 4))):
        data[draw(st.integers(0, reach - 1))] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        del data[draw(st.integers(0, len(data))) :]
    return bytes(data)


def sizes() -> st.SearchStrategy[int]:
    """Axis lengths: mostly small, sometimes zero, negative or absurd."""
    return st.one_of(st.integers(1, 6), st.sampled_from([0, -1, 2**31 - 1, 2**31, 2**40, 10**18]))


def saved_bytes(save, suffix: str) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"v{suffix}"
        save(path)
        return path.read_bytes()


def small_array(seed: int, dtype=np.float32, shape=(3, 4, 5)) -> np.ndarray:
    return (np.random.default_rng(seed).random(shape) * 100).astype(dtype)


# ----------------------------------------------------------------------------- .npy

_NPY_DESCRS = ["<f4", ">f8", "|u1", "<i2", "|b1", "<c8", "|O", "<U3", "|V4", "<f2", "<M8[s]", "[('a', '<f4')]"]


@st.composite
def npy_files(draw) -> bytes:
    descr = draw(st.sampled_from(_NPY_DESCRS) | st.text(st.characters(max_codepoint=255), max_size=8))
    shape = tuple(draw(st.lists(sizes(), max_size=5)))
    header = repr({"descr": descr, "fortran_order": draw(st.booleans()), "shape": shape}).encode("latin-1")
    header = draw(st.just(header) | damaged(header))
    major = draw(st.sampled_from([1, 2, 3, 0, 255]))
    length = struct.pack("<H" if major == 1 else "<I", len(header) + 1)
    return b"\x93NUMPY" + bytes([major, 0]) + length + header + b"\n" + draw(st.binary(max_size=1024))


@cache
def _valid_npy(seed: int) -> bytes:
    return saved_bytes(lambda p: np.save(p, small_array(seed, [np.float32, np.int16, np.uint8][seed])), ".npy")


@FUZZ
@given(st.one_of(npy_files(), st.integers(0, 2).flatmap(lambda s: damaged(_valid_npy(s))), st.binary(max_size=256)))
def test_npy(content):
    read_cleanly("fuzz.npy", content)
    read_cleanly("fuzz.npy", content, max_resolution=2)  # read slab by slab from the memory map
    read_cleanly("fuzz.npy", content, count_steps)


# ----------------------------------------------------------------------------- .nrrd and .nhdr

_NRRD_TYPES = ["uchar", "short", "ushort", "int", "float", "double", "int64", "block", "char", "bogus"]
_ENCODINGS = ["raw", "gzip", "gz", "ascii", "text", "bzip2", "hex", "bogus"]
_KINDS = ["domain", "space", "time", "list", "RGB-color"]
_DIRECTIONS = ["(1,0,0)", "(0,2,0)", "none", "(nan,nan,nan)"]


@st.composite
def nrrd_headers(draw, data_file: str | None = None) -> str:
    dims = draw(st.lists(sizes(), min_size=0, max_size=5))
    fields = {
        "type": draw(st.sampled_from(_NRRD_TYPES)),
        "dimension": str(draw(st.sampled_from([len(dims), 3, 4, 0, -1]))),
        "sizes": " ".join(map(str, dims)),
        "encoding": draw(st.sampled_from(_ENCODINGS)),
        "endian": draw(st.sampled_from(["little", "big", "middle"])),
    }
    optional = {
        "byte skip": str(draw(st.integers(-2, 4096))),
        "line skip": str(draw(st.integers(-1, 4))),
        "spacings": " ".join(draw(st.lists(st.sampled_from(["1", "0.5", "nan", "-2", "inf", "x"]), max_size=5))),
        "kinds": " ".join(draw(st.lists(st.sampled_from(_KINDS), max_size=5))),
        "space directions": " ".join(draw(st.lists(st.sampled_from(_DIRECTIONS), max_size=5))),
        "space origin": draw(st.sampled_from(["(0,0,0)", "(1,2)", "(nan,0,0)"])),
    }
    chosen = draw(st.lists(st.sampled_from(sorted(optional)), unique=True, max_size=3))
    lines = [f"{key}: {value}" for key, value in fields.items() if draw(st.integers(0, 9))]  # sometimes one missing
    lines += [f"{key}: {optional[key]}" for key in chosen]
    if data_file is not None:
        lines.append(f"data file: {data_file}")
    magic = draw(st.sampled_from(["NRRD0004", "NRRD0005", "NRRD0001", "NRRD9999", "NRRX0004"]))
    return "\n".join([magic, *lines]) + "\n\n"


def payloads() -> st.SearchStrategy[bytes]:
    raw = st.binary(max_size=2048)
    return st.one_of(raw, raw.map(gzip.compress), st.just(b"1 2 3 4\n" * 20))


@FUZZ
@given(nrrd_headers(), payloads())
def test_nrrd_attached(header, payload):
    read_cleanly("fuzz.nrrd", header.encode() + payload)
    read_cleanly("fuzz.nrrd", header.encode() + payload, max_resolution=2)  # raw or gzip: read in slabs


@FUZZ
@given(nrrd_headers(data_file="fuzz.raw"), payloads(), st.booleans())
def test_nhdr_detached(header, payload, present):
    # The detached data file sits beside the header in a folder of its own.
    with tempfile.TemporaryDirectory() as folder:
        if present:
            (Path(folder) / "fuzz.raw").write_bytes(payload)
        path = Path(folder) / "fuzz.nhdr"
        path.write_text(header)
        tracemalloc.start()
        try:
            read_volume(path)
        except ViewselError as error:
            assert "\n" not in str(error) and "fuzz.nhdr" in str(error)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < MEMORY_LIMIT


@cache
def _valid_nrrd(encoding: str) -> bytes:
    import nrrd

    return saved_bytes(lambda p: nrrd.write(str(p), small_array(1), {"encoding": encoding}), ".nrrd")


@FUZZ
@given(st.sampled_from(["raw", "gzip", "ascii"]).flatmap(lambda e: damaged(_valid_nrrd(e))))
def test_nrrd_damaged(content):
    read_cleanly("fuzz.nrrd", content)
    read_cleanly("fuzz.nrrd", content, max_resolution=2)


# ----------------------------------------------------------------------------- .nii and .nii.gz

# NIfTI-1 header fields: (offset, struct format).
_NIFTI_FIELDS = {
    "sizeof_hdr": (0, "<i"),
    "dim": (40, "<8h"),
    "datatype": (70, "<h"),
    "bitpix": (72, "<h"),
    "pixdim": (76, "<8f"),
    "vox_offset": (108, "<f"),
    "scl_slope": (112, "<f"),
    "scl_inter": (116, "<f"),
}
_FLOATS = st.sampled_from([0.0, 1.0, -1.0, 1e-30, 1e38, 3.4e38, float("nan"), float("inf"), 352.0, 1e9])
_SHORTS = st.integers(-(2**15), 2**15 - 1)
_NIFTI_TYPES = [2, 4, 8, 16, 32, 64, 128, 256, 512, 768, 1024, 1280, 1536, 1792, 2048, 2304, 0, 1, 7, 99]


@cache
def _valid_nifti(seed: int) -> bytes:
    import nibabel

    array = small_array(seed, [np.float32, np.int16, np.uint8, np.float64][seed], shape=(3, 4, 5, 2)[: 3 + seed % 2])
    return saved_bytes(lambda p: nibabel.save(nibabel.Nifti1Image(array, np.eye(4)), str(p)), ".nii")


@st.composite
def nifti_files(draw) -> bytes:
    data = bytearray(_valid_nifti(draw(st.integers(0, 3))))
    for name in draw(st.lists(st.sampled_from(sorted(_NIFTI_FIELDS)), unique=True, max_size=4)):
        offset, layout = _NIFTI_FIELDS[name]
        count = struct.calcsize(layout) // struct.calcsize(layout[-1])
        element = _FLOATS if layout.endswith("f") else st.sampled_from(_NIFTI_TYPES) if name == "datatype" else _SHORTS
        if name == "dim":
            element = st.one_of(st.integers(0, 8), st.sampled_from([-1, 1024, 32767]))
        struct.pack_into(layout, data, offset, *draw(st.lists(element, min_size=count, max_size=count)))
    content = draw(damaged(bytes(data), head=352))
    return gzip.compress(content) if draw(st.booleans()) else content


@FUZZ
@given(nifti_files())
def test_nifti(content):
    name = "fuzz.nii.gz" if content[:2] == b"\x1f\x8b" else "fuzz.nii"
    read_cleanly(name, content)
    read_cleanly(name, content, max_resolution=2)  # a memory map or the gzip stream, in slabs
    read_cleanly(name, content, count_steps)


# ----------------------------------------------------------------------------- .raw

_RAW_TYPES = ["uint8", "<u2", ">i4", "float32", "float64", "complex64", "(2,3", "(999999999999,)f4", "i4,i4", "V0"]


@FUZZ
@given(
    st.one_of(st.lists(sizes(), max_size=4).map(lambda s: ",".join(map(str, s))), st.text(max_size=12)),
    st.one_of(st.sampled_from(_RAW_TYPES), st.text(max_size=8)),
    st.integers(0, 4096),
)
def test_raw(shape, dtype, size):
    read_cleanly("fuzz.raw", bytes(size), shape=shape, dtype=dtype)
    read_cleanly("fuzz.raw", bytes(size), shape=shape, dtype=dtype, max_resolution=2)


# ----------------------------------------------------------------------------- .vdb


@cache
def _valid_vdb() -> bytes:
    from blender_viewsel.core.formats.vdb import write_vdb
    from blender_viewsel.core.volume import VolumeData

    return saved_bytes(lambda p: write_vdb(VolumeData(small_array(2) + 1), p), ".vdb")


@pytest.fixture(scope="module")
def openvdb_available():
    from blender_viewsel.core.formats.vdb import import_openvdb

    try:
        import_openvdb()
    except ViewselError as error:
        pytest.skip(f"openvdb module not available ({error})")


@st.composite
def vdb_files(draw) -> bytes:
    # NOTE: bytes are changed only in the header, descriptors, metadata and transforms, the parts the
    # reader checks before openvdb reads the file. Damage inside a grid's tree is openvdb's own business
    # (it mostly raises there, but its bundled module is not safe against every byte); cuts go anywhere.
    valid = _valid_vdb()
    return draw(damaged(valid, head=valid.index(b"ScaleMap") + 64 if b"ScaleMap" in valid else 256))


@FUZZ
@given(content=vdb_files())
def test_vdb(openvdb_available, content):
    read_cleanly("fuzz.vdb", content)


# ----------------------------------------------------------------------------- .nc (NetCDF-3)


@cache
def _valid_netcdf() -> bytes:
    from scipy.io import netcdf_file

    def save(path):
        with netcdf_file(str(path), "w") as handle:
            for name, n in (("time", 2), ("z", 3), ("y", 4), ("x", 5)):
                handle.createDimension(name, n)
            variable = handle.createVariable("T", "f4", ("time", "z", "y", "x"))
            variable[:] = small_array(3, shape=(2, 3, 4, 5))
            variable.scale_factor = 2.0

    return saved_bytes(save, ".nc")


@FUZZ
@given(st.one_of(st.builds(lambda: _valid_netcdf()).flatmap(damaged), st.binary(max_size=512)))
def test_netcdf(content):
    read_cleanly("fuzz.nc", content, series.read_series)


# ----------------------------------------------------------------------------- TIFF stacks


@cache
def _valid_tiff(kind: int) -> bytes:
    import tifffile

    data = small_array(kind, [np.uint16, np.float32, np.uint8][kind], shape=(5, 4, 6))  # z, y, x

    def save(path):
        if kind == 1:
            tifffile.imwrite(path, data, metadata={"axes": "ZYX", "PhysicalSizeX": 0.5}, photometric="minisblack")
        elif kind == 2:
            with tifffile.TiffWriter(path) as tif:  # pages of mixed sizes
                for plane in (data[0], data[1], data[2, :3]):
                    tif.write(plane, photometric="minisblack")
        else:
            tifffile.imwrite(path, data, photometric="minisblack", compression="zlib" if kind == 0 else None)

    return saved_bytes(save, ".ome.tif" if kind == 1 else ".tif")


@FUZZ
@given(st.one_of(st.integers(0, 2).flatmap(lambda k: damaged(_valid_tiff(k))), st.binary(max_size=512)))
def test_tiff(content):
    read_cleanly("fuzz.tif", content)
    read_cleanly("fuzz.tif", content, max_resolution=2)
    read_cleanly("fuzz.tif", content, count_steps)


# ----------------------------------------------------------------------------- folder stores (OME-Zarr, slices)


def read_store_cleanly(files: dict[str, bytes], name: str, **kw) -> None:
    """Write ``files`` (relative path -> bytes) as the folder ``name`` and read it as ``read_cleanly`` does."""
    with tempfile.TemporaryDirectory() as top:
        store = Path(top) / name
        for relative, content in files.items():
            (store / relative).parent.mkdir(parents=True, exist_ok=True)
            (store / relative).write_bytes(content)
        store.mkdir(exist_ok=True)
        tracemalloc.start()
        try:
            read_volume(store, **kw)
        except ViewselError as error:
            assert "\n" not in str(error)
            assert name in str(error), str(error)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < MEMORY_LIMIT, f"{peak / 2**20:.0f} MiB for a store of {sum(map(len, files.values()))} bytes"


def _folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@cache
def _valid_zarr(version: str) -> tuple[tuple[str, bytes], ...]:
    import sys

    sys.path.insert(0, str(Path(__file__).parent / "formats"))
    from stores import pyramid, write_ome_zarr

    with tempfile.TemporaryDirectory() as top:
        data = small_array(3, np.uint16, shape=(4, 6, 8))  # z, y, x
        store = write_ome_zarr(Path(top) / "v.zarr", pyramid(data, 2), version=version, chunks=(2, 3, 4))
        return tuple(_folder_bytes(store).items())


@st.composite
def zarr_stores(draw) -> dict[str, bytes]:
    files = dict(_valid_zarr(draw(st.sampled_from(["0.4", "0.5"]))))
    names = sorted(files)
    for name in draw(st.lists(st.sampled_from(names), unique=True, max_size=3)):
        action = draw(st.sampled_from(["damage", "drop", "claim"]))
        if action == "drop":
            files.pop(name)
        elif action == "claim" and name.endswith((".zarray", "zarr.json")):  # metadata claiming other sizes
            text = files[name].decode()
            for old in ("[4, 6, 8]", "[2, 3, 4]"):
                text = text.replace(old, str(draw(st.lists(sizes(), min_size=1, max_size=4))))
            files[name] = text.encode()
        else:
            files[name] = draw(damaged(files[name]))
    return files


@FUZZ
@given(zarr_stores(), st.sampled_from([None, 2, 5]))
def test_ome_zarr(files, max_resolution):
    read_store_cleanly(files, "fuzz.zarr", max_resolution=max_resolution)


@cache
def _valid_slices() -> tuple[tuple[str, bytes], ...]:
    import tifffile

    data = small_array(4, np.uint8, shape=(5, 4, 6))
    files = {}
    for k, plane in enumerate(data):
        files[f"s_{k:03d}.tif"] = saved_bytes(lambda p, plane=plane: tifffile.imwrite(p, plane), ".tif")
    return tuple(files.items())


@st.composite
def slice_folders(draw) -> dict[str, bytes]:
    files = dict(_valid_slices())
    names = sorted(files)
    for name in draw(st.lists(st.sampled_from(names), unique=True, max_size=2)):
        action = draw(st.sampled_from(["damage", "drop", "rename", "resize"]))
        if action == "drop":  # a gap, or at the ends a shorter stack
            files.pop(name)
        elif action == "rename":  # an odd one out
            files["odd_" + name] = files.pop(name)
        elif action == "resize":
            files[name] = _valid_tiff(2)
        else:
            files[name] = draw(damaged(files[name]))
    return files


@FUZZ
@given(slice_folders(), st.sampled_from([None, 2]))
def test_slice_folder(files, max_resolution):
    read_store_cleanly(files, "fuzz_slices", max_resolution=max_resolution)
