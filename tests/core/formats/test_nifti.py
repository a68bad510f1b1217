# SPDX-License-Identifier: GPL-3.0-or-later
""".nii / .nii.gz: round trips, scaling, 4D steps, orientation note, bad files."""

from __future__ import annotations

import gzip

import nibabel
import numpy as np
import pytest
from ramps import assert_ramp, expect_error, ramp, ramp4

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
        expect_error(p, "cannot read as NIfTI")


def test_nifti_gzip_of_garbage(tmp_path):
    p = tmp_path / "zipped.nii.gz"
    p.write_bytes(gzip.compress(b"not a nifti header" * 50))
    expect_error(p, "cannot read as NIfTI")
