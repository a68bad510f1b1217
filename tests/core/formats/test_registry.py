# SPDX-License-Identifier: GPL-3.0-or-later
"""The registry: shared errors and checks, step counting, importance volumes."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import nibabel
import nrrd
import numpy as np
import pytest
from ramps import SHAPE, TOOTH, expect_error, finishes, ramp, ramp4, saved

from blender_viewsel.core import formats
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import SUPPORTED_EXTENSIONS, count_steps, read_importance, read_volume

# ----------------------------------------------------------------------------- common errors


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nowhere.npy", "no such file")


def test_directory(tmp_path):
    d = tmp_path / "volume.nrrd"
    d.mkdir()
    expect_error(d, "directory")


def test_unknown_extension_lists_supported(tmp_path):
    p = tmp_path / "volume.xyz"
    p.write_bytes(b"\0" * 10)
    err = expect_error(p, "unknown volume format")
    for ext in SUPPORTED_EXTENSIONS:
        assert ext in str(err)


def test_bad_step_value(tmp_path):
    p = tmp_path / "v.npy"
    np.save(p, ramp())
    expect_error(p, "non-negative", step=-1)


def test_only_regular_files_are_read(tmp_path):
    # A FIFO would block the reader forever, waiting for a writer.
    fifo = tmp_path / "pipe.npy"
    os.mkfifo(fifo)
    with pytest.raises(ViewselError, match="pipe.npy: is a FIFO .*only regular files are read"):
        finishes(lambda: read_volume(fifo), [fifo])
    with pytest.raises(ViewselError, match="only regular files"):
        finishes(lambda: count_steps(fifo), [fifo])
    with pytest.raises(ViewselError, match="only regular files"):
        finishes(lambda: read_importance(fifo, read_volume(saved(tmp_path / "v.npy", ramp()))), [fifo])


def test_path_errors_are_named(tmp_path):
    loop = tmp_path / "loop.npy"
    loop.symlink_to(loop)
    expect_error(loop, "symbolic link")
    dangling = tmp_path / "dangling.npy"
    dangling.symlink_to(tmp_path / "gone.npy")
    expect_error(dangling, "broken symbolic link")
    expect_error(tmp_path / ("x" * 300 + ".npy"), "name too long")
    with pytest.raises(ViewselError, match="~nouser_viewsel.*no such user"):
        read_volume("~nouser_viewsel/x.npy")


def test_unreadable_file_is_one_line(tmp_path, monkeypatch):
    # NOTE: tests may run as root, for whom no permission bit denies anything: the refusal is simulated
    # where the operating system gives it, at os.stat (a file in a folder without search permission).
    locked = saved(tmp_path / "locked.npy", ramp())
    real_stat = os.stat

    def stat(path, *args, **kw):
        if os.fspath(path) == str(locked):
            raise PermissionError(13, "Permission denied", str(path))
        return real_stat(path, *args, **kw)

    monkeypatch.setattr(os, "stat", stat)
    expect_error(locked, "permission denied")


def test_finite_values_beyond_float32_are_named_not_nan(tmp_path):
    data = ramp(dtype=np.float64)
    data[1, 1, 1] = 1e300
    data[2, 2, 2] = -3e39
    p = saved(tmp_path / "huge.npy", data)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning from the cast either
        error = expect_error(p, "2 voxels are beyond float32's range")
    assert "NaN" not in str(error) and "1e+300" in str(error)


# ----------------------------------------------------------------------------- NaN / Inf


def test_nonfinite_voxels_refused_with_count(tmp_path):
    p = tmp_path / "holes.npy"
    data = ramp()
    data[0, 0, 0] = np.nan
    data[1, 2, 3] = np.inf
    data[3, 4, 5] = -np.inf
    np.save(p, data)
    expect_error(p, "3 voxels are NaN or Inf; --nan-as-zero treats them as empty")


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


# ----------------------------------------------------------------------------- count_steps


def test_count_steps(tmp_path):
    assert count_steps(saved(tmp_path / "v.npy", ramp())) == 1
    assert count_steps(saved(tmp_path / "s.npy", ramp4(5))) == 5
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
        count_steps(saved(tmp_path / "v.npy", ramp()).rename(tmp_path / "v.dat"))


# ----------------------------------------------------------------------------- importance


def test_read_importance(tmp_path):
    like = read_volume(saved(tmp_path / "v.npy", ramp()))
    good = read_importance(saved(tmp_path / "imp.npy", ramp() / 10), like)
    assert good.data.dtype == np.float32 and good.shape == SHAPE
    with pytest.raises(ViewselError, match=r"shape \(4, 5, 7\).*shape \(4, 5, 6\)") as info:
        read_importance(saved(tmp_path / "small.npy", np.ones((4, 5, 7))), like)
    assert "small.npy" in str(info.value)
    negative = ramp() - 3  # voxels 0, 1, 2 along x at y = z = 0
    with pytest.raises(ViewselError, match="3 voxels are negative") as info:
        read_importance(saved(tmp_path / "neg.npy", negative), like)
    assert "neg.npy" in str(info.value)


# ----------------------------------------------------------------------------- the registry itself

README = Path(__file__).resolve().parents[3] / "README.md"


@pytest.mark.parametrize(
    "name, expected",
    [("a.nii.gz", "NIfTI"), ("A.NII.GZ", "NIfTI"), ("a.nii", "NIfTI"), ("b.nhdr", "NRRD"), ("c.vdb", "OpenVDB")],
)
def test_format_of_takes_the_longest_extension(name, expected):
    assert formats.format_of(name).name == expected


def test_format_of_unknown_and_volume_extension():
    assert formats.format_of("scan.gz") is None and formats.format_of("noext") is None
    assert formats.volume_extension(Path("x.NII.GZ")) == ".nii.gz"
    assert formats.volume_extension(Path("x.tar.GZ")) == ".gz"
    assert formats.volume_extension(Path("smoke_0001.cdf")) == ".cdf"


def test_every_format_declares_itself():
    seen: list[str] = []
    for fmt in formats.FORMATS:
        assert fmt.name and fmt.extensions
        assert all(ext.startswith(".") and ext == ext.lower() for ext in fmt.extensions)
        assert (fmt.read is None) != (fmt.read_series is None)  # one volume at a time, or a whole series
        assert fmt.time_steps is None or fmt.read is not None  # a 4D file is read a step at a time
        seen += fmt.extensions
    assert len(seen) == len(set(seen))  # no extension claimed twice


def test_derived_lists_and_strings():
    assert SUPPORTED_EXTENSIONS == (
        ".vdb", ".npy", ".nrrd", ".nhdr", ".nii", ".nii.gz", ".raw", ".zarr", ".ome.zarr", ".ome.tif", ".ome.tiff",
        ".tif", ".tiff",
    )  # fmt: skip
    assert formats.FILE_FILTER.startswith("*.vdb;*.npy;*.nrrd;*.nhdr;*.nii;*.nii.gz;*.raw;*.zarr;")
    assert formats.is_series_file("t.nc") and formats.is_series_file("T.NETCDF")
    assert not formats.is_series_file("t.npy")
    text = formats.volume_help()
    for fmt in formats.FORMATS:
        assert fmt.name in text and all(ext in text for ext in fmt.extensions)
    assert "4D NumPy, NRRD, NIfTI, OME-Zarr or TIFF file" in text
    assert "a folder: an OME-Zarr store or numbered TIFF slices (one volume)" in text


def test_the_command_line_help_and_readme_name_every_format(capsys):
    from blender_viewsel.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["evaluate", "--help"])
    # Compared without white space: argparse wraps the help where it likes.
    assert "".join(formats.volume_help().split()) in "".join(capsys.readouterr().out.split())
    readme = README.read_text(encoding="utf-8")
    missing = [ext for fmt in formats.FORMATS for ext in fmt.extensions if f"`{ext}`" not in readme]
    assert missing == []


def test_series_file_is_not_one_volume(tmp_path):
    # A NetCDF file is read whole, as a series; read_volume and count_steps refuse it as before.
    p = tmp_path / "t.nc"
    p.write_bytes(b"CDF\x01")
    expect_error(p, r"unknown volume format '\.nc'; supported: \.vdb, \.npy")
    with pytest.raises(ViewselError, match="unknown volume format"):
        count_steps(p)


def test_time_steps_tells_4d_from_3d(tmp_path):
    assert formats.time_steps(saved(tmp_path / "v.npy", ramp())) is None
    assert formats.time_steps(saved(tmp_path / "one.npy", ramp4(1))) == 1
    assert count_steps(tmp_path / "one.npy") == 1
