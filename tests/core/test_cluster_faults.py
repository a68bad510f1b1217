# SPDX-License-Identifier: GPL-3.0-or-later
"""A cluster run that loses its last worker, and Ctrl-C to a run with its own workers: real processes on
127.0.0.1 (a scheduler, a worker killed with SIGKILL, ``python -m blender_viewsel`` sent SIGINT)."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from blender_viewsel.core.errors import ViewselError  # noqa: E402
from blender_viewsel.runs import cluster  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")


def blob_series(folder: Path, steps: int = 4, n: int = 40) -> Path:
    folder.mkdir()
    g = np.indices((n, n, n)).astype(np.float32) / n - 0.5
    for i in range(steps):
        np.save(folder / f"t_{i:02d}.npy", np.exp(-(((g - 0.05 * i) ** 2).sum(axis=0)) / 0.02).astype(np.float32))
    return folder


def cli(*args, **kwargs) -> subprocess.Popen:
    command = [sys.executable, "-m", "blender_viewsel", "evaluate", *map(str, args)]
    return subprocess.Popen(command, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def wait_for_line(proc: subprocess.Popen, text: str, seconds: float = 120) -> list[str]:
    lines, deadline = [], time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stderr], [], [], 0.5)[0]:
            lines.append(proc.stderr.readline())
            if text in lines[-1]:
                return lines
    raise AssertionError(f"no {text!r} in {lines}")


def group_alive(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_last_worker_killed_ends_the_run_after_the_timeout(tmp_path):
    folder = blob_series(tmp_path / "series")
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                  silence_logs=50) as local:  # fmt: skip
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", local.scheduler_address,
                                   "--no-nanny", "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
                                  env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            out = tmp_path / "r.json"
            run = cli(folder, "--sphere", "octahedron:3", "--scheduler", local.scheduler_address,
                      "--scheduler-timeout", "3", "--quiet", "--json", out)  # fmt: skip
            wait_for_line(run, "scheduler:")
            time.sleep(1.0)  # the tasks under way
            worker.send_signal(signal.SIGKILL)
            started = time.monotonic()
            _, err = run.communicate(timeout=60)
        finally:
            worker.kill()
            worker.wait()
    assert run.returncode == 2, err
    assert err.strip().splitlines()[-1] == (
        f"error: no Dask worker is left on {local.scheduler_address}: gave up after 3 s (--scheduler-timeout)"
    )
    assert time.monotonic() - started < 30
    assert "Traceback" not in err and "WARNING" not in err
    assert not out.exists()


def test_ctrl_c_stops_a_run_and_its_own_workers_quietly(tmp_path):
    folder = blob_series(tmp_path / "series", steps=6)
    out = tmp_path / "r.json"
    # Its own session, so that the SIGINT goes to the whole process group, as a terminal's Ctrl-C does.
    run = cli(folder, "--sphere", "octahedron:3", "--scheduler", "local:2", "--json", out, start_new_session=True)
    wait_for_line(run, "scheduler:")
    time.sleep(1.0)
    os.killpg(run.pid, signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    assert err.rstrip().endswith("cancelled")
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert not out.exists()
    deadline = time.monotonic() + 15  # the workers stopped (and reaped) soon after, none left behind
    while time.monotonic() < deadline and group_alive(run.pid):
        time.sleep(0.2)
    assert not group_alive(run.pid)


@pytest.mark.parametrize("text", ["local:²", "local:0", "local:-1", "local:x"])
def test_local_n_needs_a_plain_number(text):
    with pytest.raises(ViewselError, match="needs a number of workers N >= 1"), cluster.connect(text):
        pass


def test_local_n_beyond_the_cores_is_refused_at_once():
    started = time.monotonic()
    with pytest.raises(ViewselError, match="at most .* worker processes here"), cluster.connect("local:100000"):
        pass
    assert time.monotonic() - started < 5
