# SPDX-License-Identifier: GPL-3.0-or-later
"""Outputs as the shell's ``>`` would treat them: devices, FIFOs, /dev/stdout and symbolic links; long names;
two outputs on one path; an unwritable stderr or a closed stdout. Real processes and real device nodes
(made in a temporary folder, never the machine's own /dev entries)."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
FAST = ["--backend", "numpy", "--quiet", "--sphere", "octahedron:0", "--partitions", "2", "--no-timings"]


def run(*args, command="evaluate", **streams) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    streams.setdefault("stdout", subprocess.PIPE)
    streams.setdefault("stderr", subprocess.PIPE)
    return subprocess.run([sys.executable, "-m", "blender_viewsel", command, *map(str, args)], env=env, timeout=120,
                          text=True, **streams)  # fmt: skip


@pytest.fixture
def volume(tmp_path) -> Path:
    path = tmp_path / "blob.npy"
    g = np.indices((12, 12, 12)).astype(np.float32) - 5.5
    np.save(path, np.exp(-(g**2).sum(axis=0) / 20).astype(np.float32))
    return path


def device(tmp_path: Path, name: str, kind: int, major: int, minor: int) -> Path:
    """A device node of our own (a copy of /dev/null's or /dev/full's numbers), or skip where none can be made."""
    path = tmp_path / name
    try:
        os.mknod(path, kind | 0o666, os.makedev(major, minor))
    except (PermissionError, OSError) as error:
        pytest.skip(f"cannot make a device node here ({error})")
    return path


def test_json_into_a_character_device_writes_into_it(tmp_path, volume):
    null = device(tmp_path, "null", stat.S_IFCHR, 1, 3)
    proc = run(volume, *FAST, "--json", null)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISCHR(os.lstat(null).st_mode)  # still the device, not a file put in its place
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_json_into_a_full_device_fails_and_keeps_it(tmp_path, volume):
    full = device(tmp_path, "full", stat.S_IFCHR, 1, 7)
    proc = run(volume, *FAST, "--json", full)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == f"error: {full}: cannot write result (No space left on device)"
    assert stat.S_ISCHR(os.lstat(full).st_mode)


def test_a_block_device_or_a_socket_is_refused_before_the_work(tmp_path, volume):
    block = device(tmp_path, "loop", stat.S_IFBLK, 7, 0)
    proc = run(volume, *FAST, "--json", block)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {block}: cannot write --json: the path is a block device"
    assert stat.S_ISBLK(os.lstat(block).st_mode)
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(str(tmp_path / "sock"))
        proc = run(volume, *FAST, "--json", tmp_path / "sock")
    assert proc.returncode == 2
    assert proc.stderr.strip().endswith("cannot write --json: the path is a socket")


def test_json_to_dev_stdout_goes_where_stdout_goes(tmp_path, volume):
    proc = run(volume, *FAST, "--json", "/dev/stdout")
    assert proc.returncode == 0, proc.stderr
    table, _, rest = proc.stdout.partition("\n{")
    assert "best view" in table
    assert json.loads("{" + rest)["schema"].startswith("blender_viewsel.result/")
    with open(tmp_path / "out.txt", "w") as out:  # stdout a file: the table and the JSON both in it, in order
        assert run(volume, *FAST, "--json", "/dev/stdout", stdout=out).returncode == 0
    text = (tmp_path / "out.txt").read_text()
    assert "best view" in text.partition("\n{")[0]
    json.loads("{" + text.partition("\n{")[2])


def test_json_into_a_fifo_is_read_by_its_reader(tmp_path, volume):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    proc = run(volume, *FAST, "--json", fifo)
    reader.join(timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(got[0])["views"]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_json_through_a_symbolic_link_replaces_its_file_and_keeps_the_link(tmp_path, volume):
    (tmp_path / "real.json").write_text("old")
    (tmp_path / "link.json").symlink_to("real.json")
    (tmp_path / "dangling.json").symlink_to("made.json")
    assert run(volume, *FAST, "--json", tmp_path / "link.json").returncode == 0
    assert (tmp_path / "link.json").is_symlink()
    assert json.loads((tmp_path / "real.json").read_text())["views"]
    assert run(volume, *FAST, "--json", tmp_path / "dangling.json").returncode == 0
    assert (tmp_path / "dangling.json").is_symlink() and json.loads((tmp_path / "made.json").read_text())


def test_a_long_legal_name_is_written_and_a_too_long_one_refused_before_the_work(tmp_path, volume):
    longest = tmp_path / ("r" * 250 + ".json")  # 255 bytes: legal, its temporary file's name shortened
    proc = run(volume, *FAST, "--json", longest)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(longest.read_text())["views"]
    proc = run(volume, *FAST, "--json", tmp_path / ("r" * 251 + ".json"))
    assert proc.returncode == 2
    assert proc.stderr.strip().endswith(".json: file name too long")
    assert "backend:" not in proc.stderr  # before the work


@pytest.mark.parametrize("second", ["--map", "--blend"])
def test_two_outputs_on_one_path_are_refused(tmp_path, volume, second):
    proc = run(volume, *FAST, "--json", tmp_path / "x", second, tmp_path / "x")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {tmp_path / 'x'}: --json and {second} name the same file: give each its own"
    assert not (tmp_path / "x").exists()


def test_a_file_output_ending_in_a_slash_is_refused(tmp_path, volume):
    proc = run(volume, *FAST, "--json", f"{tmp_path}/newdir/")
    assert proc.returncode == 2
    assert "--json names a folder (it ends in /): give a file name" in proc.stderr
    assert not (tmp_path / "newdir").exists()


def test_an_unwritable_stderr_still_writes_the_outputs(tmp_path, volume):
    with open(device(tmp_path, "full", stat.S_IFCHR, 1, 7), "w") as full:  # the progress bar on, into it
        proc = run(volume, "--backend", "numpy", "--sphere", "octahedron:0", "--json", tmp_path / "r.json", stderr=full)
    assert proc.returncode == 0
    assert json.loads((tmp_path / "r.json").read_text())["views"]


def test_a_closed_stdout_writes_the_outputs_and_fails(tmp_path, volume):
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    args = [sys.executable, "-m", "blender_viewsel", "evaluate", str(volume), *FAST, "--json", str(tmp_path / "r.json")]
    proc = subprocess.run(args, env=env, stdout=None, stderr=subprocess.PIPE, text=True, timeout=120,
                          preexec_fn=lambda: os.close(1))  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == "error: cannot write to standard output (it is closed)"
    assert json.loads((tmp_path / "r.json").read_text())["views"]


def test_a_batch_result_that_cannot_be_written_stops_no_other(tmp_path, volume):
    folder = tmp_path / "scans"
    folder.mkdir()
    long_name = "v" * 248 + ".npy"  # legal, but its result's name (+ .json) is not
    for name in ("a.npy", long_name, "b.npy"):
        (folder / name).write_bytes(volume.read_bytes())
    proc = run(folder, "--out", tmp_path / "out", *FAST, command="evaluate-batch")
    assert proc.returncode == 2
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.npy.json", "b.npy.json", "summary.tsv"]
    rows = (tmp_path / "out" / "summary.tsv").read_text().splitlines()
    assert [row.split("\t")[1] for row in rows[1:]] == ["ok", "ok", "error"]  # a, b, then the long name
    assert "file name too long" in rows[3]
