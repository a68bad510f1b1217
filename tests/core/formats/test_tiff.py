# SPDX-License-Identifier: GPL-3.0-or-later
"""TIFF: a multi-page stack, OME-TIFF and ImageJ axes and pixel sizes, a folder of numbered slices, broken stacks."""

from __future__ import annotations

import numpy as np
import pytest
import tifffile
from ramps import assert_ramp, expect_error, ramp
from stores import write_slices

from blender_viewsel.core import series
from blender_viewsel.core.formats import count_steps, is_store, read_volume
from blender_viewsel.core.options import OptionError

ZYX = ramp().transpose(2, 1, 0)  # pages are z slices of y rows, x columns
GREY = {"photometric": "minisblack"}  # 4 columns would pass for RGBA samples otherwise


@pytest.mark.parametrize("name", ["stack.tif", "stack.TIFF"])
def test_every_page_is_a_z_slice(tmp_path, name):
    tifffile.imwrite(tmp_path / name, ZYX, **GREY)
    volume = read_volume(tmp_path / name)
    assert_ramp(volume)
    assert volume.spacing == (1.0, 1.0, 1.0) and volume.name == "stack"


def test_ome_tiff_physical_sizes_channel_and_time(tmp_path):
    data = np.stack([np.stack([ZYX + 1000 * t, ZYX + 1000 * t + 500], axis=1) for t in range(2)])  # T Z C Y X
    path = tmp_path / "cells.ome.tif"
    tifffile.imwrite(path, data, metadata={"axes": "TZCYX", "PhysicalSizeX": 0.25, "PhysicalSizeY": 0.25,
                                           "PhysicalSizeZ": 1.5, "PhysicalSizeZUnit": "nm"}, **GREY)  # fmt: skip
    assert series.is_series(path) and count_steps(path) == 2
    first = read_volume(path)
    assert_ramp(first)
    assert first.name == "cells"
    np.testing.assert_allclose(first.spacing, (0.25, 0.25, 1.5e-3))  # z's nm in x's µm
    assert any("channel 0 of 2" in n for n in first.notes)
    assert_ramp(read_volume(path, step=1, channel=1), offset=1500)
    assert_ramp(series.read_series(path)[1], offset=1000)
    with pytest.raises(OptionError, match="--channel 5 is out of range"):
        read_volume(path, channel=5)


def test_imagej_hyperstack_spacing(tmp_path):
    path = tmp_path / "ij.tif"
    meta = {"spacing": 2.0, "unit": "um", "axes": "ZYX"}
    tifffile.imwrite(path, ZYX, imagej=True, resolution=(4.0, 4.0), metadata=meta, **GREY)
    volume = read_volume(path)
    assert_ramp(volume)
    np.testing.assert_allclose(volume.spacing, (0.25, 0.25, 2.0))


def test_mixed_page_sizes_are_refused(tmp_path):
    path = tmp_path / "mixed.tif"
    with tifffile.TiffWriter(path) as tif:
        for plane in ZYX[:3]:
            tif.write(plane, **GREY)
        tif.write(ZYX[3, :4, :3], **GREY)
    expect_error(path, r"page 3 is 4x3 float32, but page 0 is 5x4 float32: every page of a stack must be one size")


def test_one_image_is_not_a_volume(tmp_path):
    tifffile.imwrite(tmp_path / "flat.tif", ZYX[0])
    expect_error(tmp_path / "flat.tif", "one 5x4 image, not a stack of slices")


def test_damaged_tiff(tmp_path):
    path = tmp_path / "bad.tif"
    tifffile.imwrite(path, ZYX, **GREY)
    path.write_bytes(path.read_bytes()[:300])
    expect_error(path, "cannot read|but the file holds 1 pages")


# ----------------------------------------------------------------------------- a folder of slices


def test_a_slice_folder_is_one_volume_not_a_series(tmp_path):
    folder = tmp_path / "scan"
    write_slices(folder, ZYX.astype(np.uint16), start=1)
    (folder / "notes.txt").write_text("not a slice")  # other files are left alone
    assert is_store(folder) and not series.is_series(folder)
    volume = read_volume(folder)
    assert_ramp(volume)
    assert volume.name == "scan"
    small = read_volume(folder, max_resolution=3)
    assert small.full.shape == (4, 5, 6) and max(small.shape) == 3


def test_a_gap_in_the_slices(tmp_path):
    files = write_slices(tmp_path / "gap", ZYX)
    files[2].unlink()
    expect_error(tmp_path / "gap", r"slice 2 of the slices 0..5 is missing: a gap in the stack")


def test_an_odd_one_out(tmp_path):
    write_slices(tmp_path / "odd", ZYX)
    tifffile.imwrite(tmp_path / "odd" / "preview.tif", ZYX[0])
    expect_error(tmp_path / "odd", r"preview.tif is the odd one out: the slices are named slice_<number>.tif")


def test_a_slice_of_another_size(tmp_path):
    files = write_slices(tmp_path / "size", ZYX)
    tifffile.imwrite(files[4], ZYX[4, :3])
    expect_error(tmp_path / "size", r"slice slice_0004.tif is 3x4 float32, but slice_0000.tif is one 5x4 float32 image")


def test_page_data_past_the_end_are_refused_before_they_are_read(tmp_path):
    import struct

    path = tmp_path / "claims.tif"
    tifffile.imwrite(path, ZYX, **GREY)
    with tifffile.TiffFile(path) as tif:
        where = tif.pages[2].tags["StripByteCounts"].valueoffset
    data = bytearray(path.read_bytes())
    struct.pack_into("<I", data, where, 10**9)  # page 2 claims a gigabyte of pixel data
    path.write_bytes(bytes(data))
    expect_error(path, r"page 2's data lie past the end of the file \(\d+ bytes\): truncated or damaged")
