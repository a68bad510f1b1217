# SPDX-License-Identifier: GPL-3.0-or-later
"""The user's .blend and the .vdb files through a failed, a cancelled and a racing ``--blend`` run.

Real processes (``python -m blender_viewsel``), a real full disk (a small tmpfs, else a file size limit),
real SIGINTs, and two runs at once into one folder.
"""

from __future__ import annotations

import contextlib
import os
import resource
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import sphere_volume

bpy = pytest.importorskip("bpy")

REPO = Path(__file__).resolve().parents[2]
FAST = ["--backend", "numpy", "--sphere", "octahedron:0", "--partitions", "2", "--quiet"]


def command(*args) -> list[str]:
    return [sys.executable, "-m", "blender_viewsel", "evaluate", *map(str, args)]


def environment() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")


def users_blend(folder: Path) -> bytes:
    """A .blend of the user's in ``folder`` (a cube called Mine): what a run must not make worse."""
    bpy.ops.wm.read_homefile(use_empty=True)
    mesh = bpy.data.meshes.new("Mine")
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Mine", mesh))
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "scene.blend"))
    bpy.ops.wm.read_homefile(use_empty=True)
    return (folder / "scene.blend").read_bytes()


@contextlib.contextmanager
def small_disk(folder: Path, size: int):
    """``folder`` on a tmpfs of ``size`` bytes (root), else None: the caller limits the file size instead."""
    folder.mkdir()
    if os.geteuid() == 0 and subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                                            capture_output=True).returncode == 0:  # fmt: skip
        try:
            yield True
        finally:
            subprocess.run(["umount", "-l", str(folder)], check=False)
    else:
        yield False


def test_a_full_disk_during_the_vdb_conversion_leaves_the_blend_as_it_was(tmp_path):
    volume = tmp_path / "noise.npy"
    np.save(volume, np.random.default_rng(0).random((96, 96, 96), dtype=np.float32))  # a 3.5 MB .vdb
    disk = tmp_path / "disk"
    with small_disk(disk, 1536 * 1024) as mounted:
        before = users_blend(disk)

        def limited():
            if not mounted:
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (1536 * 1024, 1536 * 1024))

        proc = subprocess.run(command(volume, *FAST, "--blend", disk / "scene.blend"), env=environment(),
                              capture_output=True, text=True, timeout=300, preexec_fn=limited)  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert "cannot write VDB" in proc.stderr.strip().splitlines()[-1]
        assert "Traceback" not in proc.stderr
        assert (disk / "scene.blend").read_bytes() == before
        assert sorted(p.name for p in disk.iterdir()) == ["scene.blend"]  # no staged .blend, .vdb or folder


def test_a_finished_run_keeps_the_old_blend_as_blend1(tmp_path):
    volume = tmp_path / "ball.npy"
    np.save(volume, sphere_volume(16))
    before = users_blend(tmp_path)
    proc = subprocess.run(command(volume, *FAST, "--blend", tmp_path / "scene.blend"), env=environment(),
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "scene.blend1").read_bytes() == before
    assert (tmp_path / "viewsel_volumes" / "ball.vdb").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the staged .blend is gone


def loaded(pid: int, library: str) -> bool:
    """Whether the process has mapped a file whose path contains ``library`` (a module's shared library)."""
    with contextlib.suppress(OSError):
        return library in Path(f"/proc/{pid}/maps").read_text()
    return False


def interrupted(args, after: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run, and send SIGINT once a shared library ``maps:PATH`` is loaded (the moment a module imports), or once
    a stderr line contains ``after``.

    NOTE: not while the interpreter itself starts (before site): a SIGINT then ends Python before any code of ours.
    """
    proc = subprocess.Popen(command(*args), env=environment(), cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines = []
    if after.startswith("maps:"):
        while not loaded(proc.pid, after[5:]) and proc.poll() is None:
            time.sleep(0.001)
    else:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if select.select([proc.stderr], [], [], 1.0)[0]:
                line = proc.stderr.readline()
                lines.append(line)
                if after in line:
                    break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=240)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, "".join(lines) + err)


# The moments: the CLI's imports (numpy), scoring, import bpy, the .vdb just written (scene building), during the
# first still's render (512 samples: a few seconds).
MOMENTS = ["maps:_multiarray_umath", "backend:", "maps:site-packages/bpy/", "imported", "made 2 cameras"]


@pytest.mark.parametrize("after", MOMENTS)
def test_ctrl_c_at_any_moment_cancels_and_leaves_the_blend_as_it_was(tmp_path, after):
    volume = tmp_path / "ball.npy"
    np.save(volume, sphere_volume(32))
    before = users_blend(tmp_path)
    args = [volume, *FAST, "--blend", tmp_path / "scene.blend", "--render", tmp_path / "stills",
            "--resolution", "48", "--samples", "512", "--engine", "CYCLES"]  # fmt: skip
    proc = interrupted(args, after, tmp_path)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.rstrip().endswith("cancelled")  # a line cut short by Ctrl-C may come before it
    assert "Traceback" not in proc.stderr and "Error" not in proc.stderr
    assert (tmp_path / "scene.blend").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "stills") == ["ball.npy", "scene.blend", "test.blend"]
    for still in (tmp_path / "stills").glob("*"):  # a still rendered before Ctrl-C is whole
        assert still.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and still.suffix == ".png"


def test_two_runs_into_one_folder_keep_their_own_volumes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    np.save(a / "ball.npy", sphere_volume(40))  # same name, different data: a swap would show
    np.save(b / "ball.npy", 2 * sphere_volume(40, offset=(4, 0, 0)))
    out = tmp_path / "out"
    runs = [subprocess.Popen(command(src / "ball.npy", *FAST, "--blend", out / f"{src.name}.blend"),
                             env=environment(), stderr=subprocess.PIPE, text=True) for src in (a, b)]  # fmt: skip
    for run in runs:
        assert run.wait(timeout=300) == 0, run.stderr.read()
    vdbs = sorted(p.name for p in (out / "viewsel_volumes").iterdir())
    assert vdbs == ["ball.001.vdb", "ball.vdb"]
    from blender_viewsel.core.formats import read_volume

    for src in (a, b):
        bpy.ops.wm.open_mainfile(filepath=str(out / f"{src.name}.blend"))
        obj = bpy.context.scene.viewsel.result_object
        written = read_volume(bpy.path.abspath(obj.data.filepath))
        np.testing.assert_array_equal(written.data, np.load(src / "ball.npy"))
