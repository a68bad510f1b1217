# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume readers: round trips per format, axis order, spacing, and every bad input as a ViewselError."""

from __future__ import annotations

import gzip
from pathlib import Path

import nibabel
import nrrd
import numpy as np
import pytest

from blender_viewsel.core import readers
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.readers import SUPPORTED_EXTENSIONS, count_steps, list_grids, read_importance, read_volume
from blender_viewsel.core.volume import VolumeData

TOOTH = Path(__file__).resolve().parents[2] / "data" / "tooth.nrrd"
SHAPE = (4, 5, 6)


def ramp(shape=SHAPE, dtype=np.float32) -> np.ndarray:
    """data[x, y, z] = x + 10 y + 100 z: every voxel distinct, and the axis order readable from the value."""
    x, y, z = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    return (x + 10 * y + 100 * z).astype(dtype)


def ramp4(steps=3, dtype=np.float32) -> np.ndarray:
    return np.stack([ramp(dtype=np.float64) + 1000 * t for t in range(steps)], axis=-1).astype(dtype)


def expect_error(path, match: str, **kw) -> ViewselError:
    with pytest.raises(ViewselError, match=match) as info:
        read_volume(path, **kw)
    assert Path(path).name in str(info.value)
    return info.value


def assert_ramp(volume: VolumeData, offset: float = 0.0):
    assert volume.data.dtype == np.float32
    assert volume.shape == SHAPE
    assert volume.data.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(volume.data, ramp() + offset)
    # Spelled out, so a transposed reader cannot pass by symmetry.
    assert volume.data[1, 0, 0] == 1 + offset and volume.data[0, 1, 0] == 10 + offset
    assert volume.data[0, 0, 1] == 100 + offset


# ----------------------------------------------------------------------------- common errors


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nowhere.npy", "no such file")


def test_directory(tmp_path):
    d = tmp_path / "volume.nrrd"
    d.mkdir()
    expect_error(d, "directory")


def test_unknown_extension_lists_supported(tmp_path):
    p = tmp_path / "volume.tif"
    p.write_bytes(b"\0" * 10)
    err = expect_error(p, "unknown volume format")
    for ext in SUPPORTED_EXTENSIONS:
        assert ext in str(err)


def test_bad_step_value(tmp_path):
    p = tmp_path / "v.npy"
    np.save(p, ramp())
    expect_error(p, "non-negative", step=-1)


# ----------------------------------------------------------------------------- .npy


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint16, np.int8, bool])
def test_npy_round_trip(tmp_path, dtype):
    p = tmp_path / "ramp.npy"
    data = ramp(dtype=np.float64)
    if dtype is np.int8:
        data = data % 100
    elif dtype is bool:
        data = data % 2
    np.save(p, data.astype(dtype))
    v = read_volume(p)
    np.testing.assert_array_equal(v.data, data.astype(dtype).astype(np.float32))
    assert v.spacing == (1.0, 1.0, 1.0) and v.name == "ramp" and v.source == str(p) and v.step is None


def test_npy_fortran_order_and_upper_case_extension(tmp_path):
    p = tmp_path / "RAMP.NPY"
    with open(p, "wb") as f:  # np.save(path) would append ".npy" to a name ending in ".NPY"
        np.save(f, np.asfortranarray(ramp()))
    v = read_volume(p)
    assert_ramp(v)
    assert v.name == "RAMP"


def test_npy_time_series(tmp_path):
    p = tmp_path / "series.npy"
    np.save(p, ramp4())
    assert read_volume(p).step == 0
    assert_ramp(read_volume(p), 0)
    v = read_volume(p, step=2)
    assert_ramp(v, 2000)
    assert v.step == 2
    expect_error(p, r"--step 3 is out of range.*3 steps \(0\.\.2\)", step=3)


def test_npy_step_on_3d_file(tmp_path):
    p = tmp_path / "v.npy"
    np.save(p, ramp())
    assert read_volume(p, step=0).step is None
    expect_error(p, "not a time series", step=1)


@pytest.mark.parametrize(
    "array, match",
    [
        (np.zeros((4, 5)), "3D"),
        (np.zeros((2, 2, 2, 2, 2)), "3D"),
        (np.zeros((0, 5, 6)), "empty"),
        (np.zeros((2, 3, 4), dtype=np.complex64), "real number"),
        (np.zeros((2, 3, 4), dtype="U3"), "real number"),
    ],
)
def test_npy_bad_arrays(tmp_path, array, match):
    p = tmp_path / "bad.npy"
    np.save(p, array)
    expect_error(p, match)


def test_npy_pickled_objects_refused(tmp_path):
    p = tmp_path / "objects.npy"
    np.save(p, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    expect_error(p, "cannot read as .npy")


def test_npy_truncated_and_garbage(tmp_path):
    p = tmp_path / "cut.npy"
    np.save(p, ramp())
    p.write_bytes(p.read_bytes()[:-7])
    expect_error(p, "cannot read as .npy")
    g = tmp_path / "garbage.npy"
    g.write_bytes(b"this is not numpy" * 20)
    expect_error(g, "cannot read as .npy")


# ----------------------------------------------------------------------------- NaN / Inf


def test_nonfinite_voxels_refused_with_count(tmp_path):
    p = tmp_path / "holes.npy"
    data = ramp()
    data[0, 0, 0] = np.nan
    data[1, 2, 3] = np.inf
    data[3, 4, 5] = -np.inf
    np.save(p, data)
    expect_error(p, "3 voxels are NaN or Inf; pass --nan-as-zero")


def test_nan_as_zero_uses_finite_minimum_and_notes(tmp_path):
    p = tmp_path / "holes.npy"
    data = ramp() + 5
    data[2, 2, 2] = np.nan
    data[3, 3, 3] = np.inf
    np.save(p, data)
    v = read_volume(p, nan_as_zero=True)
    assert np.isfinite(v.data).all()
    assert v.data[2, 2, 2] == 5 and v.data[3, 3, 3] == 5
    assert v.data[1, 0, 0] == 6
    assert any(n.startswith("2 NaN/Inf voxels treated as 0 opacity") for n in v.notes)


def test_all_nan_is_an_error(tmp_path):
    p = tmp_path / "void.npy"
    np.save(p, np.full(SHAPE, np.nan, dtype=np.float32))
    expect_error(p, "every voxel", nan_as_zero=True)


# ----------------------------------------------------------------------------- .nrrd / .nhdr


def test_tooth_loads():
    v = read_volume(TOOTH)
    assert v.shape == (103, 94, 161)
    assert v.name == "tooth" and v.spacing == (1.0, 1.0, 1.0)
    assert v.data.min() >= 0 and v.data.max() <= 255 and v.data.max() > 100


def test_nrrd_handwritten_raw_is_x_fastest(tmp_path):
    # Written by hand, not by pynrrd, so the test pins the on-disk order rather than pynrrd's own round trip.
    p = tmp_path / "hand.nrrd"
    header = "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 5 6\nendian: little\nencoding: raw\nspacings: 0.5 1 2\n\n"
    flat = ramp().transpose(2, 1, 0).astype("<f4").tobytes()  # z slowest, x fastest
    p.write_bytes(header.encode() + flat)
    v = read_volume(p)
    assert_ramp(v)
    assert v.spacing == (0.5, 1.0, 2.0)


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_nrrd_round_trip_space_directions(tmp_path, encoding):
    p = tmp_path / "ramp.nrrd"
    header = {
        "encoding": encoding,
        "space": "left-posterior-superior",
        "space directions": np.diag([0.5, 1.5, 3.0]),
        "space origin": np.array([1.0, -2.0, 3.5]),
    }
    nrrd.write(str(p), ramp(dtype=np.int16), header)
    v = read_volume(p)
    assert_ramp(v)
    assert v.spacing == (0.5, 1.5, 3.0)
    assert v.origin == (1.0, -2.0, 3.5)
    assert v.notes == ()


def test_nrrd_rotated_directions_give_norms_and_a_note(tmp_path):
    p = tmp_path / "tilted.nrrd"
    c, s = np.cos(0.3), np.sin(0.3)
    directions = np.array([[2 * c, 2 * s, 0], [-s, c, 0], [0, 0, 4]])
    nrrd.write(str(p), ramp(), {"space dimension": 3, "space directions": directions})
    v = read_volume(p)
    np.testing.assert_allclose(v.spacing, (2.0, 1.0, 4.0))
    assert any("orientation" in n for n in v.notes)


def test_nhdr_detached(tmp_path):
    p = tmp_path / "detached.nhdr"
    nrrd.write(str(p), ramp(), {"spacings": [1, 2, 3]}, detached_header=True)
    v = read_volume(p)
    assert_ramp(v)
    assert v.spacing == (1.0, 2.0, 3.0) and v.name == "detached"


def test_nrrd_time_series_last_axis(tmp_path):
    p = tmp_path / "series.nrrd"
    header = {
        "space dimension": 3,
        "space directions": [[1, 0, 0], [0, 2, 0], [0, 0, 3], [np.nan] * 3],
        "kinds": ["domain", "domain", "domain", "time"],
    }
    nrrd.write(str(p), ramp4(), header)
    v = read_volume(p, step=1)
    assert_ramp(v, 1000)
    assert v.step == 1 and v.spacing == (1.0, 2.0, 3.0)
    expect_error(p, "out of range", step=5)


def test_nrrd_time_series_first_axis(tmp_path):
    # A 'list' axis first (the way some tools store frames): the flagged axis is the step axis.
    p = tmp_path / "first.nrrd"
    data = np.moveaxis(ramp4(), -1, 0)
    nrrd.write(str(p), data, {"kinds": ["list", "domain", "domain", "domain"], "spacings": [np.nan, 2, 3, 4]})
    v = read_volume(p, step=2)
    assert_ramp(v, 2000)
    assert v.spacing == (2.0, 3.0, 4.0)


def test_nrrd_2d_and_color_image_refused(tmp_path):
    p = tmp_path / "flat.nrrd"
    nrrd.write(str(p), np.zeros((4, 5), np.uint8))
    expect_error(p, "3D")
    q = tmp_path / "rgb.nrrd"
    nrrd.write(str(q), np.zeros((3, 4, 5), np.uint8), {"kinds": ["RGB-color", "domain", "domain"]})
    expect_error(q, "not a 3D scalar volume")


def test_nrrd_truncated_gzip_and_raw(tmp_path):
    for encoding in ("gzip", "raw"):
        p = tmp_path / f"cut_{encoding}.nrrd"
        nrrd.write(str(p), ramp(), {"encoding": encoding})
        p.write_bytes(p.read_bytes()[:-40])
        expect_error(p, "cannot read as NRRD")


def test_nrrd_garbage(tmp_path):
    p = tmp_path / "garbage.nrrd"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    expect_error(p, "cannot read as NRRD")


# ----------------------------------------------------------------------------- .nii / .nii.gz


@pytest.mark.parametrize("ext", [".nii", ".nii.gz", ".NII.GZ"])
def test_nifti_round_trip(tmp_path, ext):
    p = tmp_path / f"brain{ext}"
    affine = np.diag([0.8, 1.2, 2.5, 1.0])
    affine[:3, 3] = [10, 20, 30]
    nibabel.save(nibabel.Nifti1Image(ramp(dtype=np.int16), affine), str(p))
    v = read_volume(p)
    assert_ramp(v)
    np.testing.assert_allclose(v.spacing, (0.8, 1.2, 2.5), rtol=1e-6)
    assert v.origin == (10.0, 20.0, 30.0)
    assert v.name == "brain" and v.step is None and v.notes == ()


def test_nifti_time_series(tmp_path):
    p = tmp_path / "fmri.nii.gz"
    nibabel.save(nibabel.Nifti1Image(ramp4(dtype=np.int16), np.eye(4)), str(p))
    v = read_volume(p)
    assert_ramp(v)
    assert v.step == 0
    assert_ramp(read_volume(p, step=2), 2000)
    expect_error(p, r"--step 3 is out of range: the file has 3 steps \(0\.\.2\)", step=3)


def test_nifti_scaling_and_flip_note(tmp_path):
    p = tmp_path / "scaled.nii"
    img = nibabel.Nifti1Image(ramp(dtype=np.int16), np.diag([-2.0, 2.0, 2.0, 1.0]))
    img.header.set_slope_inter(0.5, 1.0)
    nibabel.save(img, str(p))
    v = read_volume(p)
    np.testing.assert_array_equal(v.data, ramp() * 0.5 + 1.0)
    assert v.spacing == (2.0, 2.0, 2.0)
    assert any("orientation" in n for n in v.notes)


def test_nifti_2d_refused(tmp_path):
    p = tmp_path / "slice.nii"
    nibabel.save(nibabel.Nifti1Image(np.zeros((4, 5), np.int16), np.eye(4)), str(p))
    expect_error(p, "3D")


def test_nifti_garbage_and_truncated(tmp_path):
    rng = np.random.default_rng(0)
    g = tmp_path / "garbage.nii"
    g.write_bytes(rng.integers(0, 256, 2000, dtype=np.uint8).tobytes())
    expect_error(g, "cannot read as NIfTI")
    gz = tmp_path / "garbage.nii.gz"
    gz.write_bytes(rng.integers(0, 256, 2000, dtype=np.uint8).tobytes())
    expect_error(gz, "cannot read as NIfTI")
    data = rng.integers(0, 1000, (20, 20, 20), dtype=np.int16)
    for name in ("cut.nii", "cut.nii.gz"):
        p = tmp_path / name
        nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(p))
        raw = p.read_bytes()
        p.write_bytes(raw[: len(raw) * 2 // 3])
        expect_error(p, "cannot read as NIfTI")


def test_nifti_gzip_of_garbage(tmp_path):
    p = tmp_path / "zipped.nii.gz"
    p.write_bytes(gzip.compress(b"not a nifti header" * 50))
    expect_error(p, "cannot read as NIfTI")


# ----------------------------------------------------------------------------- .raw


@pytest.mark.parametrize("dtype", ["uint8", "<u2", "float32", ">f4"])
def test_raw_round_trip(tmp_path, dtype):
    p = tmp_path / "ramp.raw"
    expected = ramp() % 256 if dtype == "uint8" else ramp()
    # x fastest on disk: write the [z, y, x] C-order array.
    expected.astype(dtype).transpose(2, 1, 0).tofile(p)
    v = read_volume(p, shape=SHAPE, dtype=dtype)
    np.testing.assert_array_equal(v.data, expected)
    assert v.data[1, 0, 0] == 1 and v.data[0, 1, 0] == 10 and v.data[0, 0, 1] == 100
    assert v.spacing == (1.0, 1.0, 1.0) and v.name == "ramp"


def test_raw_shape_as_string(tmp_path):
    p = tmp_path / "ramp.raw"
    ramp().transpose(2, 1, 0).tofile(p)
    assert_ramp(read_volume(p, shape="4,5,6", dtype="float32"))
    assert_ramp(read_volume(p, shape="4x5x6", dtype="float32"))


def test_raw_errors(tmp_path):
    p = tmp_path / "ramp.raw"
    ramp().transpose(2, 1, 0).tofile(p)
    expect_error(p, "--shape X,Y,Z --dtype")
    expect_error(p, "--shape X,Y,Z --dtype", shape=SHAPE)
    expect_error(p, "--shape X,Y,Z --dtype", dtype="float32")
    expect_error(p, "is 480 bytes, but .* needs 240 bytes", shape=SHAPE, dtype="<u2")
    expect_error(p, "is 480 bytes, but .* needs 960 bytes", shape=SHAPE, dtype="float64")
    expect_error(p, "unknown --dtype", shape=SHAPE, dtype="floaty")
    expect_error(p, "not a real number", shape=SHAPE, dtype="complex64")
    expect_error(p, "three positive integers", shape=(4, 5), dtype="float32")
    expect_error(p, "three positive integers", shape="4,0,120", dtype="float32")
    expect_error(p, "three positive integers", shape="a,b,c", dtype="float32")


# ----------------------------------------------------------------------------- count_steps


def test_count_steps(tmp_path):
    assert count_steps(_saved(tmp_path / "v.npy", ramp())) == 1
    assert count_steps(_saved(tmp_path / "s.npy", ramp4(5))) == 5
    n = tmp_path / "s.nrrd"
    nrrd.write(str(n), ramp4(4), {"kinds": ["domain", "domain", "domain", "time"]})
    assert count_steps(n) == 4
    f = tmp_path / "first.nrrd"
    nrrd.write(str(f), np.moveaxis(ramp4(2), -1, 0), {"kinds": ["list", "domain", "domain", "domain"]})
    assert count_steps(f) == 2
    assert count_steps(TOOTH) == 1
    i = tmp_path / "s.nii.gz"
    nibabel.save(nibabel.Nifti1Image(ramp4(3), np.eye(4)), str(i))
    assert count_steps(i) == 3
    r = tmp_path / "v.raw"
    r.write_bytes(b"\0" * 8)
    assert count_steps(r) == 1
    g = tmp_path / "garbage.nii"
    g.write_bytes(b"\1" * 400)
    with pytest.raises(ViewselError, match="garbage.nii"):
        count_steps(g)
    with pytest.raises(ViewselError, match="unknown volume format"):
        count_steps(_saved(tmp_path / "v.npy", ramp()).rename(tmp_path / "v.dat"))


# ----------------------------------------------------------------------------- importance


def test_read_importance(tmp_path):
    like = read_volume(_saved(tmp_path / "v.npy", ramp()))
    good = read_importance(_saved(tmp_path / "imp.npy", ramp() / 10), like)
    assert good.data.dtype == np.float32 and good.shape == SHAPE
    with pytest.raises(ViewselError, match=r"shape \(4, 5, 7\).*shape \(4, 5, 6\)") as info:
        read_importance(_saved(tmp_path / "small.npy", np.ones((4, 5, 7))), like)
    assert "small.npy" in str(info.value)
    negative = ramp() - 3  # voxels 0, 1, 2 along x at y = z = 0
    with pytest.raises(ViewselError, match="3 voxels are negative") as info:
        read_importance(_saved(tmp_path / "neg.npy", negative), like)
    assert "neg.npy" in str(info.value)


def _saved(path: Path, data: np.ndarray) -> Path:
    np.save(path, data)
    return path


# ----------------------------------------------------------------------------- OpenVDB


@pytest.fixture(scope="module")
def vdb():
    try:
        return readers.import_openvdb()
    except ViewselError as e:
        pytest.skip(f"openvdb module not available ({e}); install the bpy wheel to run VDB tests")


def test_vdb_round_trip_anisotropic_with_origin(tmp_path, vdb):
    p = tmp_path / "ramp.vdb"
    volume = VolumeData(ramp() + 1, spacing=(0.5, 2.0, 3.0), origin=(1.0, -2.0, 4.0), name="ramp")
    readers.write_vdb(volume, p)
    v = read_volume(p)
    assert_ramp(v, 1)
    assert v.spacing == (0.5, 2.0, 3.0)
    assert v.origin == (1.0, -2.0, 4.0)
    assert v.name == "ramp" and v.step is None and v.notes == ()
    assert list_grids(p) == ["density"]
    meta = vdb.readAllGridMetadata(str(p))[0]
    assert type(meta).__name__ == "FloatGrid" and meta.gridClass == "fog volume"


def test_vdb_round_trip_keeps_zero_borders(tmp_path, vdb):
    # VDB leaves zero (background) voxels inactive; write_vdb records the dense box so the shape survives.
    p = tmp_path / "blob.vdb"
    data = np.zeros(SHAPE, np.float32)
    data[1:3, 2:4, 2:5] = ramp()[1:3, 2:4, 2:5] + 1
    readers.write_vdb(VolumeData(data, spacing=(1.0, 1.0, 2.0), origin=(5.0, 5.0, 5.0)), p)
    v = read_volume(p)
    np.testing.assert_array_equal(v.data, data)
    assert v.origin == (5.0, 5.0, 5.0)


def test_vdb_foreign_file_uses_active_bounding_box(tmp_path, vdb):
    # A grid written without write_vdb's metadata, offset to negative indices, as Houdini files are.
    p = tmp_path / "foreign.vdb"
    g = vdb.FloatGrid()
    g.copyFromArray(ramp() + 1, ijk=(-3, 2, -10))
    g.transform = vdb.createLinearTransform(0.25)
    g.name = "density"
    vdb.write(str(p), [g])
    v = read_volume(p)
    assert_ramp(v, 1)
    assert v.spacing == (0.25, 0.25, 0.25)
    assert v.origin == (-0.75, 0.5, -2.5)


def _multi_grid_file(vdb, path: Path, names_and_kinds) -> Path:
    grids = []
    for i, (name, kind) in enumerate(names_and_kinds):
        g = getattr(vdb, kind)()
        if kind == "Vec3SGrid":
            g.copyFromArray(np.ones(SHAPE + (3,), np.float32))
        else:
            g.copyFromArray((ramp() + 1 + 1000 * i).astype(np.float64 if kind == "DoubleGrid" else np.float32))
        g.name = name
        grids.append(g)
    vdb.write(str(path), grids)
    return path


def test_vdb_grid_selection(tmp_path, vdb):
    p = _multi_grid_file(vdb, tmp_path / "multi.vdb", [("temperature", "FloatGrid"), ("density", "FloatGrid")])
    assert sorted(list_grids(p)) == ["density", "temperature"]
    assert_ramp(read_volume(p), 1001)  # density by default
    assert_ramp(read_volume(p, grid="temperature"), 1)
    err = expect_error(p, r"no grid 'foo' \(grids: ", grid="foo")
    assert "temperature" in str(err) and "density" in str(err)


def test_vdb_default_is_the_only_float_grid(tmp_path, vdb):
    p = _multi_grid_file(vdb, tmp_path / "one.vdb", [("velocity", "Vec3SGrid"), ("heat", "DoubleGrid")])
    assert_ramp(read_volume(p), 1001)
    expect_error(p, "only scalar grids", grid="velocity")
    q = _multi_grid_file(vdb, tmp_path / "two.vdb", [("heat", "FloatGrid"), ("fuel", "FloatGrid")])
    err = expect_error(q, r"pick one with --grid \(grids: ")
    assert "heat" in str(err) and "fuel" in str(err)


def test_vdb_empty_grid(tmp_path, vdb):
    p = tmp_path / "empty.vdb"
    readers.write_vdb(VolumeData(np.zeros(SHAPE, np.float32)), p)
    expect_error(p, "no active voxels")


def test_vdb_step_refused(tmp_path, vdb):
    p = readers.write_vdb(VolumeData(ramp() + 1), tmp_path / "v.vdb")
    expect_error(p, "not a time series", step=1)


def test_vdb_truncated_and_garbage(tmp_path, vdb):
    rng = np.random.default_rng(1)
    p = readers.write_vdb(VolumeData(rng.random((24, 24, 24), dtype=np.float32) + 0.5), tmp_path / "cut.vdb")
    raw = p.read_bytes()
    # Cuts in the header, the descriptors, a grid's metadata and its tree (the last once made openvdb hang).
    for n in (0, 8, 40, 100, 130, 300, len(raw) // 2, len(raw) - 1):
        p.write_bytes(raw[:n])
        expect_error(p, "OpenVDB|no grids")
    g = tmp_path / "garbage.vdb"
    g.write_bytes(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes())
    expect_error(g, "cannot read as OpenVDB")
    with pytest.raises(ViewselError, match="cannot read as OpenVDB") as info:
        list_grids(g)
    assert "garbage.vdb" in str(info.value)


def test_list_grids_needs_vdb(tmp_path):
    p = _saved(tmp_path / "v.npy", ramp())
    with pytest.raises(ViewselError, match="only .vdb") as info:
        list_grids(p)
    assert "v.npy" in str(info.value)


def test_write_vdb_unwritable(tmp_path, vdb):
    target = tmp_path / "no" / "such" / "dir" / "out.vdb"
    with pytest.raises(ViewselError, match="cannot write VDB") as info:
        readers.write_vdb(VolumeData(ramp() + 1), target)
    assert "out.vdb" in str(info.value)


def test_import_openvdb_without_bpy(monkeypatch, tmp_path):
    import sys

    monkeypatch.setattr(readers, "_openvdb", None)
    monkeypatch.setitem(sys.modules, "openvdb", None)  # makes "import openvdb" raise ImportError
    monkeypatch.setattr(readers.importlib.util, "find_spec", lambda name: None)
    p = tmp_path / "any.vdb"
    p.write_bytes(b"x")
    err = expect_error(p, r"needs the openvdb module that ships with Blender \(pip install bpy\)")
    assert "any.vdb" in str(err)
