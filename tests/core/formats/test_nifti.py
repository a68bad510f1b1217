# SPDX-License-Identifier: GPL-3.0-or-later
""".nii / .nii.gz: round trips, scaling, 4D steps, orientation note, bad files."""

from __future__ import annotations

import gzip
import time
import warnings

import nibabel
import numpy as np
import pytest
from ramps import assert_ramp, expect_error, peak_allocation, ramp, ramp4

from blender_viewsel.core import series
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import read_volume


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
        expect_error(p, "cannot read as NIfTI|header says 20x20x20 int16 voxels .*truncated")


def test_nifti_gzip_of_garbage(tmp_path):
    p = tmp_path / "zipped.nii.gz"
    p.write_bytes(gzip.compress(b"not a nifti header" * 50))
    expect_error(p, "cannot read as NIfTI")


@pytest.mark.parametrize("name", ["complex.nii", "complex4d.nii.gz"])
def test_nifti_complex_refused(tmp_path, name):
    # As for .npy: taking the real part would silently score something else.
    p = tmp_path / name
    data = ramp().astype(np.complex64) + 1j
    nibabel.save(nibabel.Nifti1Image(data if "4d" not in name else np.stack([data, data], -1), np.eye(4)), str(p))
    expect_error(p, "complex64 is not a real number type")
    if "4d" in name:
        with pytest.raises(ViewselError, match="not a real number type"):
            series.read_series(p)


def _lying_header(path, dims=(1024, 1024, 1024)) -> None:
    """A small float32 NIfTI whose header then claims ``dims``."""
    nibabel.save(nibabel.Nifti1Image(ramp(), np.eye(4)), str(path))
    raw = bytearray(gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes())
    raw[42:48] = np.asarray(dims, dtype="<i2").tobytes()  # dim[1..3] of the NIfTI-1 header
    path.write_bytes(gzip.compress(bytes(raw)) if path.suffix == ".gz" else bytes(raw))


@pytest.mark.parametrize("name", ["lying.nii", "lying.nii.gz"])
def test_nifti_header_larger_than_the_file_is_refused_before_allocating(tmp_path, name):
    p = tmp_path / name
    _lying_header(p)
    assert p.stat().st_size < 5000
    start = time.perf_counter()
    error, peak = peak_allocation(lambda: read_volume(p))
    assert isinstance(error, ViewselError), error
    assert name in str(error) and "1024x1024x1024" in str(error) and "bytes" in str(error)
    assert peak < 16 << 20 and time.perf_counter() - start < 2


def test_nifti_scale_beyond_float32_is_named(tmp_path):
    p = tmp_path / "slope.nii"
    img = nibabel.Nifti1Image(np.full((4, 5, 6), 30000, np.int16), np.eye(4))
    img.header.set_slope_inter(1e38, 0.0)
    nibabel.save(img, str(p))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        expect_error(p, "120 voxels are beyond float32's range")


def test_nifti_library_messages_become_notes(tmp_path, capfd):
    # nibabel logs "pixdim[1,2,3] should be non-zero" on its own stderr handler when it loads this file.
    p = tmp_path / "zero_pixdim.nii"
    img = nibabel.Nifti1Image(ramp(), None)
    img.header["pixdim"][1:4] = 0
    nibabel.save(img, str(p))
    capfd.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v = read_volume(p)
    assert capfd.readouterr().err == ""
    assert any(n.startswith("nibabel: pixdim[1,2,3] should be non-zero") for n in v.notes), v.notes
    assert_ramp(v)
