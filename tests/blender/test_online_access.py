# SPDX-License-Identifier: GPL-3.0-or-later
"""A Dask scheduler on another machine is reached from inside Blender only with Blender's online access on;
local:N, the loopback and plain Python need no such switch. The scheduler is real: on this machine's own
network address, which is not the loopback, so reaching it goes through the network as another machine's
would."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")
distributed = pytest.importorskip("distributed")

from blender_viewsel import api, cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TOOTH = str(ROOT / "data" / "tooth.nrrd")
SMALL = {"views": "octahedron:1", "settings": api.Settings(partitions=2, max_resolution=16)}
CLI_SMALL = ["--sphere", "octahedron:1", "--partitions", "2", "--max-resolution", "16"]


def _ran_on(notes: list[str], address: str) -> bool:
    return any(note.startswith(f"evaluated on the Dask cluster {address} (") for note in notes)


def _network_address() -> str:
    """This machine's address on its network (not the loopback), or skip."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("192.0.2.1", 9))  # a UDP "connect" sends nothing: it picks the outgoing address
            address = probe.getsockname()[0]
        except OSError:
            address = ""
    if not address or address.startswith("127."):
        pytest.skip("this machine has no network address besides the loopback")
    return address


def _cluster(host: str):
    return distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",  # in one process Dask would take its own in-process transport
        host=host,
        dashboard_address="127.0.0.1:0",
        silence_logs=50,
    )


@pytest.fixture(scope="module")
def remote():
    """(a real scheduler's address on this machine's network address, the scheduler)."""
    with _cluster(_network_address()) as local:
        yield local.scheduler_address, local.scheduler


@pytest.fixture
def online_access():
    """``online_access(True)`` turns Blender's online access on for the test; it is off after it."""
    system = bpy.context.preferences.system

    def turn(on: bool) -> None:
        system.use_online_access = on
        assert bpy.app.online_access == on

    yield turn
    system.use_online_access = False


def test_off_a_remote_scheduler_is_refused_before_any_connection(remote, online_access, tmp_path, capsys):
    address, scheduler = remote
    online_access(False)
    clients = len(scheduler.clients)
    with pytest.raises(api.ViewselError) as refused:
        api.evaluate(TOOTH, cluster=address, **SMALL)
    message = str(refused.value)
    assert message.startswith(f"not connecting to the Dask scheduler at {address}: Blender's online access is off")
    assert "Allow Online Access in Preferences > System > Network" in message and "local:N" in message
    with pytest.raises(api.ViewselError, match="online access is off"):
        api.evaluate_series([TOOTH, TOOTH], cluster=api.ClusterOptions(scheduler=address), **SMALL)
    out = tmp_path / "result.json"
    assert cli.main(["evaluate", TOOTH, *CLI_SMALL, "--scheduler", address, "--json", str(out)]) == 2
    assert "Blender's online access is off" in capsys.readouterr().err and not out.exists()
    assert len(scheduler.clients) == clients  # nobody connected


def test_on_a_remote_scheduler_runs_the_evaluation(remote, online_access):
    address, _ = remote
    online_access(True)
    result = api.evaluate(TOOTH, cluster=address, **SMALL)
    assert _ran_on(result.notes, address) and len(result.representatives) == 2


def test_off_the_loopback_and_local_workers_run(online_access):
    online_access(False)
    with _cluster("127.0.0.1") as local:
        result = api.evaluate(TOOTH, cluster=local.scheduler_address, **SMALL)
        assert _ran_on(result.notes, local.scheduler_address)
    assert _ran_on(api.evaluate(TOOTH, cluster="local:1", **SMALL).notes, "local:1")


def test_plain_python_reaches_a_remote_scheduler_without_the_switch(remote, tmp_path):
    """No bpy loaded: nothing to ask (the CLI in a plain Python process)."""
    address, _ = remote
    code = (
        "import sys; from blender_viewsel import cli; c = cli.main(sys.argv[1:]); sys.exit(c or 'bpy' in sys.modules)"
    )
    out = tmp_path / "result.json"
    done = subprocess.run(
        [sys.executable, "-c", code, "evaluate", TOOTH, *CLI_SMALL, "--scheduler", address, "--json", str(out),
         "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert _ran_on(json.loads(out.read_text())["notes"], address)
