# SPDX-License-Identifier: GPL-3.0-or-later
""".nrrd / .nhdr: on-disk order, spacing and origin, time axes, bad files."""

from __future__ import annotations

import gzip
import os

import nrrd
import numpy as np
import pytest
from ramps import TOOTH, assert_ramp, expect_error, finishes, peak_allocation, ramp, ramp4

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import count_steps, read_volume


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
        expect_error(p, "cannot read as NRRD" if encoding == "gzip" else "480 bytes.*holds 440: truncated")


def test_nrrd_garbage(tmp_path):
    p = tmp_path / "garbage.nrrd"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    expect_error(p, "cannot read as NRRD")


def test_nrrd_fifo_and_detached_fifo_are_refused(tmp_path):
    fifo = tmp_path / "pipe.nrrd"
    os.mkfifo(fifo)
    with pytest.raises(ViewselError, match="pipe.nrrd: is a FIFO"):
        finishes(lambda: read_volume(fifo), [fifo])
    header = tmp_path / "detached.nhdr"
    header.write_text(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 5 6\nendian: little\nencoding: raw\ndata file: data.raw\n\n"
    )
    data = tmp_path / "data.raw"
    os.mkfifo(data)
    with pytest.raises(ViewselError, match=r"detached.nhdr: its data file .*data.raw: is a FIFO"):
        finishes(lambda: read_volume(header), [data])


def test_nhdr_missing_data_file_is_named(tmp_path):
    header = tmp_path / "lonely.nhdr"
    header.write_text(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 4 5 6\nendian: little\nencoding: raw\ndata file: gone.raw\n\n"
    )
    expect_error(header, r"its data file .*gone.raw: no such file")


@pytest.mark.parametrize("encoding", ["raw", "gzip", "ascii"])
def test_nrrd_header_larger_than_its_data_is_refused_before_allocating(tmp_path, encoding):
    p = tmp_path / f"lying_{encoding}.nrrd"
    payload = {"raw": bytes(480), "gzip": gzip.compress(bytes(480)), "ascii": b"1 2 3\n" * 20}[encoding]
    head = f"NRRD0004\ntype: double\ndimension: 3\nsizes: 1024 1024 1024\nendian: little\nencoding: {encoding}\n\n"
    p.write_bytes(head.encode() + payload)
    error, peak = peak_allocation(lambda: read_volume(p))
    assert isinstance(error, ViewselError), error
    assert p.name in str(error) and "1024x1024x1024" in str(error)
    assert peak < 16 << 20
    assert count_steps(p) == 1  # the header alone is still readable
