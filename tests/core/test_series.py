# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading time series: folders, lists, numbered sequences, 4D files, NetCDF; and their errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from blender_viewsel.core import series
from blender_viewsel.core.errors import ViewselError


def _frames(count: int, shape=(4, 5, 6)) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.random(shape).astype(np.float32) for _ in range(count)]


def _save(folder: Path, names: list[str], arrays: list[np.ndarray]) -> list[Path]:
    paths = []
    for name, array in zip(names, arrays, strict=True):
        np.save(folder / name, array)
        paths.append(folder / name)
    return paths


def test_folder_is_read_in_natural_order(tmp_path):
    arrays = _frames(3)
    _save(tmp_path, ["t10.npy", "t2.npy", "t1.npy"], [arrays[2], arrays[1], arrays[0]])
    assert series.is_series(tmp_path)
    steps = series.read_series(str(tmp_path))
    assert [Path(s.source).name for s in steps] == ["t1.npy", "t2.npy", "t10.npy"]
    assert [s.step for s in steps] == [0, 1, 2]
    for step, array in zip(steps, arrays, strict=True):
        np.testing.assert_array_equal(step.data, array)


def test_list_of_files_is_sorted_naturally(tmp_path):
    paths = _save(tmp_path, ["a_10.npy", "a_9.npy"], _frames(2))
    steps = series.read_series([str(p) for p in paths])
    assert [Path(s.source).name for s in steps] == ["a_9.npy", "a_10.npy"]


def test_folder_mixing_formats_is_an_error(tmp_path):
    _save(tmp_path, ["a.npy"], _frames(1))
    (tmp_path / "b.nrrd").write_bytes(b"NRRD0004\n")
    with pytest.raises(ViewselError, match="mixes volume formats"):
        series.read_series(tmp_path)


def test_numbered_sequence_from_its_first_file_and_patterns(tmp_path):
    arrays = _frames(3)
    _save(tmp_path, ["smoke_0001.npy", "smoke_0002.npy", "smoke_0003.npy"], arrays)
    first = tmp_path / "smoke_0001.npy"
    assert series.is_series(first)
    for spec in (first, tmp_path / "smoke_####.npy", tmp_path / "smoke_%04d.npy"):
        assert series.is_series(spec)
        steps = series.read_series(spec)
        assert len(steps) == 3
        np.testing.assert_array_equal(steps[2].data, arrays[2])
    assert series.frame_number(first) == 1


def test_lone_numbered_file_is_not_a_series(tmp_path):
    _save(tmp_path, ["smoke_0001.npy"], _frames(1))
    assert not series.is_series(tmp_path / "smoke_0001.npy")


def test_missing_frame_is_an_error_naming_it(tmp_path):
    _save(tmp_path, ["smoke_0001.npy", "smoke_0002.npy", "smoke_0004.npy"], _frames(3))
    # The message names the file given (not only its folder) and the missing frame's file.
    given = tmp_path / "smoke_0002.npy"
    with pytest.raises(ViewselError, match=r"frame 3 .* missing: no smoke_0003\.npy") as info:
        series.read_series(given)
    assert str(info.value).startswith(f"{given}: ")


def test_shape_mismatch_names_the_step(tmp_path):
    _save(tmp_path, ["s1.npy", "s2.npy"], _frames(1) + _frames(1, shape=(4, 5, 7)))
    with pytest.raises(ViewselError, match=r"s2\.npy: step 1 has grid shape 4x5x7.*4x5x6"):
        series.read_series(tmp_path)


def test_single_step_is_an_error(tmp_path):
    _save(tmp_path, ["only.npy"], _frames(1))
    with pytest.raises(ViewselError, match="at least 2 steps"):
        series.read_series(tmp_path)
    np.save(tmp_path / "one4d.npy", np.zeros((3, 3, 3, 1), dtype=np.float32))
    with pytest.raises(ViewselError, match="at least 2 steps"):
        series.read_series(tmp_path / "one4d.npy")


def test_one_3d_file_is_not_a_series(tmp_path):
    _save(tmp_path, ["vol.npy"], _frames(1))
    assert not series.is_series(tmp_path / "vol.npy")
    with pytest.raises(ViewselError, match="not a time series"):
        series.read_series(tmp_path / "vol.npy")


def test_4d_npy_and_nifti(tmp_path):
    import nibabel

    array = np.stack(_frames(3), axis=-1)
    np.save(tmp_path / "four.npy", array)
    nibabel.save(nibabel.Nifti1Image(array, np.diag([2.0, 2.0, 3.0, 1.0])), tmp_path / "four.nii.gz")
    for name in ("four.npy", "four.nii.gz"):
        assert series.is_series(tmp_path / name)
        steps = series.read_series(tmp_path / name)
        assert [s.step for s in steps] == [0, 1, 2]
        np.testing.assert_allclose(steps[1].data, array[..., 1], rtol=1e-6)
    assert steps[0].spacing == (2.0, 2.0, 3.0)


def test_vdb_sequence(tmp_path):
    from blender_viewsel.core.formats import vdb
    from blender_viewsel.core.volume import VolumeData

    try:
        vdb.import_openvdb()
    except ViewselError as error:
        pytest.skip(str(error))
    arrays = _frames(3, shape=(6, 6, 6))
    for number, array in zip((3, 4, 5), arrays, strict=True):
        array[0, 0, 0] = array[-1, -1, -1] = 0.5  # keep the active box the full grid
        vdb.write_vdb(VolumeData(array), tmp_path / f"smoke_{number:04d}.vdb")
    steps = series.read_series(tmp_path / "smoke_0003.vdb")
    assert len(steps) == 3 and steps[0].shape == (6, 6, 6)
    np.testing.assert_array_equal(steps[1].data, arrays[1])
    (tmp_path / "smoke_0004.vdb").unlink()
    with pytest.raises(ViewselError, match="smoke_0004.vdb"):
        series.read_series(tmp_path / "smoke_0003.vdb")


# ----------------------------------------------------------------------------- implicit sequences


def test_a_numbered_file_with_siblings_says_what_it_stands_for(tmp_path):
    _save(tmp_path, ["scan1.npy", "scan2.npy"], _frames(2))
    note = series.sequence_note(tmp_path / "scan1.npy")
    assert note is not None
    assert "scan1.npy" in note and "2 steps" in note and "scan1.npy..scan2.npy" in note and str(tmp_path) in note
    assert "--no-series" in note
    assert series.sequence_note(tmp_path) is None  # a folder is a series by choice, not by a guess
    assert series.sequence_note(tmp_path / "scan_#.npy") is None
    _save(tmp_path, ["lone7.npy"], _frames(1))
    assert series.sequence_note(tmp_path / "lone7.npy") is None


# ----------------------------------------------------------------------------- path errors


def test_path_errors_in_series_detection_are_one_line(tmp_path):
    long_name = tmp_path / ("s" * 300 + "_0001.npy")
    for call in (series.is_series, series.read_series):
        with pytest.raises(ViewselError, match="name too long"):
            call(long_name)
        with pytest.raises(ViewselError, match="no such user"):
            call("~nouser_viewsel/x_0001.npy")


def test_an_unreadable_folder_as_a_series(tmp_path, monkeypatch):
    # NOTE: root reads any folder: the refusal is simulated where the OS gives it, at os.listdir and
    # os.scandir.
    _save(tmp_path, ["t1.npy", "t2.npy"], _frames(2))

    def refuse(path="."):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(os, "listdir", refuse)
    monkeypatch.setattr(os, "scandir", refuse)
    for spec in (tmp_path, tmp_path / "t1.npy", tmp_path / "t_#.npy"):
        with pytest.raises(ViewselError, match="cannot list the folder: permission denied") as info:
            series.read_series(spec)
        assert str(tmp_path) in str(info.value)


def test_a_file_in_an_unreadable_folder(tmp_path, monkeypatch):
    # A folder without search permission: stat of anything in it fails (simulated, as above).
    locked = tmp_path / "locked"
    locked.mkdir()
    _save(locked, ["t1.npy", "t2.npy"], _frames(2))
    real_stat = os.stat

    def stat(path, *args, **kw):
        if os.fspath(path).startswith(str(locked) + os.sep):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_stat(path, *args, **kw)

    monkeypatch.setattr(os, "stat", stat)
    with pytest.raises(ViewselError, match="t1.npy: permission denied"):
        series.is_series(locked / "t1.npy")
    with pytest.raises(ViewselError, match="t1.npy: permission denied"):
        series.read_series([locked / "t1.npy", locked / "t2.npy"])
