# SPDX-License-Identifier: GPL-3.0-or-later
"""Shared by the format tests: a ramp volume whose values spell out their index, and error helpers."""

from __future__ import annotations

import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import read_volume
from blender_viewsel.core.volume import VolumeData

TOOTH = Path(__file__).resolve().parents[3] / "data" / "tooth.nrrd"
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


def saved(path: Path, data: np.ndarray) -> Path:
    np.save(path, data)
    return path


# Opens the FIFOs for writing after a delay, again and again: any reader still waiting on one is let go.
_WATCHDOG = """
import os, sys, time
time.sleep(float(sys.argv[1]))
for _ in range(600):
    for fifo in sys.argv[2:]:
        try:
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
    time.sleep(0.05)
"""


def finishes(call, fifos=(), seconds: float = 10.0):
    """``call()``'s value, or its exception; fails the test if it blocked (a FIFO opened for reading waits
    for a writer forever).

    NOTE: a reader blocked inside a C++ library (openvdb) holds the GIL, so no thread of this process
    could free it: a watchdog process opens the FIFOs for writing after ``seconds``, ending the wait.
    """
    watchdog = subprocess.Popen([sys.executable, "-c", _WATCHDOG, str(seconds), *map(str, fifos)])
    start = time.monotonic()
    try:
        value, error = call(), None
    except Exception as caught:  # noqa: BLE001 -- handed back to the test once the time is checked
        value, error = None, caught
    finally:
        watchdog.kill()
        watchdog.wait()
    if time.monotonic() - start >= seconds:
        pytest.fail(f"blocked for over {seconds} s")
    if error is not None:
        raise error
    return value


def peak_allocation(call) -> tuple[object, int]:
    """(value or exception, peak bytes numpy and Python allocated while ``call()`` ran)."""
    tracemalloc.start()
    try:
        try:
            value = call()
        except Exception as error:  # noqa: BLE001 -- handed back to the test
            value = error
        return value, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
