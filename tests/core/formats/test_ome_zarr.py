# SPDX-License-Identifier: GPL-3.0-or-later
"""OME-Zarr (NGFF 0.4 on Zarr v2, 0.5 on Zarr v3): axes, channel, time, pyramid level, spacing, broken stores."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from ramps import SHAPE, assert_ramp, expect_error, ramp
from stores import pyramid, write_ome_zarr

from blender_viewsel.core import series
from blender_viewsel.core.formats import count_steps, is_store, ome_zarr, read_volume
from blender_viewsel.core.options import OptionError

VERSIONS = ["0.4", "0.5"]
ZYX = ramp().transpose(2, 1, 0)  # as NGFF stores it: z, y, x


@pytest.mark.parametrize("version", VERSIONS)
def test_reads_the_finest_level_as_x_y_z_with_its_physical_spacing(tmp_path, version):
    store = write_ome_zarr(tmp_path / "cells.ome.zarr", [ZYX], version=version, chunks=(2, 2, 3),
                           translation=(10.0, 20.0, 30.0))  # fmt: skip
    assert is_store(store) and not series.is_series(store)
    volume = read_volume(store)
    assert_ramp(volume)
    assert volume.spacing == (0.5, 0.5, 2.0)  # x, y, z from the scale's z, y, x
    assert volume.origin == (30.0, 20.0, 10.0)
    assert volume.name == "cells" and any("micrometer" in n for n in volume.notes)


@pytest.mark.parametrize("version", VERSIONS)
def test_channel_picks_one_and_the_first_is_said(tmp_path, version):
    store = write_ome_zarr(tmp_path / "c.zarr", [np.stack([ZYX, ZYX + 1000])], version=version, channel=True)
    first = read_volume(store)
    assert_ramp(first)
    assert any("channel 0 of 2" in n for n in first.notes)
    assert_ramp(read_volume(store, channel=1), offset=1000)
    with pytest.raises(OptionError, match=r"--channel 2 is out of range: the file has 2 channels"):
        read_volume(store, channel=2)


@pytest.mark.parametrize("version", VERSIONS)
def test_the_time_axis_is_a_series(tmp_path, version):
    store = write_ome_zarr(tmp_path / "t.zarr", [np.stack([ZYX + 1000 * t for t in range(3)])], version=version,
                           time=True)  # fmt: skip
    assert series.is_series(store) and count_steps(store) == 3
    steps = series.read_series(store)
    assert [s.step for s in steps] == [0, 1, 2]
    assert_ramp(steps[2], offset=2000)
    assert_ramp(read_volume(store, step=1), offset=1000)


def test_max_resolution_picks_the_coarsest_level_at_least_that_large(tmp_path):
    big = np.arange(16 * 32 * 24, dtype=np.float32).reshape(16, 32, 24)  # z, y, x
    store = write_ome_zarr(tmp_path / "p.zarr", pyramid(big, 3))  # x longest axis: 24 at level 0, 12, 6
    # Longest axes 32, 16, 8: at 10, level 1 is the coarsest long enough, and is block-averaged down to 10.
    coarse = read_volume(store, max_resolution=10)
    assert coarse.shape == (8, 10, 5) and coarse.full is not None
    assert coarse.full.shape == (12, 16, 8) and coarse.full.spacing == (1.0, 1.0, 4.0)
    assert any("pyramid level 1 of 3" in n and "coarsest at least 10" in n for n in coarse.notes)
    np.testing.assert_allclose(coarse.spacing, (1.5, 1.6, 6.4))
    level = read_volume(store, max_resolution=16)
    assert level.shape == (12, 16, 8) and level.full is None  # level 1 as it is
    assert level.spacing == (1.0, 1.0, 4.0)
    np.testing.assert_array_equal(level.data, pyramid(big, 3)[1].transpose(2, 1, 0))
    assert read_volume(store, level=2).shape == (6, 8, 4)
    with pytest.raises(OptionError, match=r"--level 3 is out of range: levels 0..2"):
        read_volume(store, level=3)


def test_units_are_converted_to_the_x_axis_unit(tmp_path):
    store = write_ome_zarr(tmp_path / "u.zarr", [ZYX], scale=(1.0, 500.0, 500.0),
                           units=("micrometer", "nanometer", "nanometer"))  # fmt: skip
    volume = read_volume(store)
    np.testing.assert_allclose(volume.spacing, (500.0, 500.0, 1000.0))
    assert any("spacing in nanometer" in n for n in volume.notes)


def test_a_plain_zarr_array_is_z_y_x(tmp_path):
    import zarr

    array = zarr.create_array(str(tmp_path / "plain.zarr"), shape=ZYX.shape, chunks=(3, 3, 3), dtype="float32",
                              zarr_format=2, config={"write_empty_chunks": True})  # fmt: skip
    array[...] = ZYX
    assert_ramp(read_volume(tmp_path / "plain.zarr"))


# ----------------------------------------------------------------------------- broken stores


def _chunk_files(store):
    return sorted(os.path.join(r, n) for r, _, names in os.walk(store / "0") for n in names
                  if not n.startswith(".") and n != "zarr.json")  # fmt: skip


@pytest.mark.parametrize("version", VERSIONS)
def test_missing_chunks_are_refused_before_any_is_read(tmp_path, version):
    store = write_ome_zarr(tmp_path / "m.zarr", [ZYX], version=version, chunks=(2, 2, 2))
    os.remove(_chunk_files(store)[3])
    err = expect_error(store, r"level 0 \(6x5x4\) holds 17 of its 18 chunks on disk: chunks are missing")
    assert "\n" not in str(err)
    root = Path(__file__).resolve().parents[3]
    for requirements in ("requirements.txt", "requirements-py311.txt"):  # the pin said is the one tested
        assert ome_zarr.ZARR_PIN in (root / requirements).read_text().splitlines()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_corrupt_chunk_names_where_it_is(tmp_path, version):
    store = write_ome_zarr(tmp_path / "c.zarr", [ZYX], version=version, chunks=(2, 2, 2))
    with open(_chunk_files(store)[0], "r+b") as handle:
        handle.write(b"\xff" * 8)
    expect_error(store, r"the chunks of level 0 at z 0..\d+, y 0..\d+, x 0..\d+ cannot be decoded: damaged")
    expect_error(store, "cannot be decoded", max_resolution=2)


def test_metadata_claiming_sizes_the_chunks_do_not_hold(tmp_path):
    store = write_ome_zarr(tmp_path / "huge.zarr", [ZYX], chunks=(2, 2, 2))
    meta = json.loads((store / "0" / ".zarray").read_text())
    meta["shape"] = [10**6, 10**6, 10**6]  # 1.25e17 chunks claimed, 18 on disk
    (store / "0" / ".zarray").write_text(json.dumps(meta))
    expect_error(store, r"holds 18 of its 125000000000000000 chunks on disk", max_resolution=64)


def test_not_a_volume(tmp_path):
    store = write_ome_zarr(tmp_path / "flat.zarr", [ZYX[0:1]])
    attrs = json.loads((store / ".zattrs").read_text())
    attrs["multiscales"][0]["axes"][0] = {"name": "c", "type": "channel"}
    (store / ".zattrs").write_text(json.dumps(attrs))
    expect_error(store, "the last three must be space axes")
    (store / ".zattrs").write_text("{}")
    expect_error(store, "without OME 'multiscales' metadata")
    (store / ".zattrs").write_text("{not json")
    expect_error(store, "cannot open as a Zarr store")
    assert SHAPE == (4, 5, 6)


def test_without_zarr_one_line_says_what_to_install(tmp_path, hide_module):
    store = write_ome_zarr(tmp_path / "v.zarr", [ZYX])
    hide_module("zarr")
    err = expect_error(store, r"reading OME-Zarr needs the Python package zarr, which is not installed: .* -m pip "
                              r"install zarr==3\.1\.3")  # fmt: skip
    assert "\n" not in str(err)
    root = Path(__file__).resolve().parents[3]
    for requirements in ("requirements.txt", "requirements-py311.txt"):  # the pin said is the one tested
        assert ome_zarr.ZARR_PIN in (root / requirements).read_text().splitlines()
