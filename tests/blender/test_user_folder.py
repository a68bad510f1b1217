# SPDX-License-Identifier: GPL-3.0-or-later
"""Every run of the suite has its own Blender user folder (tests/conftest.py): never the real ~/.config/blender."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"
# A short bpy session that writes to its user folder (preferences, the extensions' wheel folder);
# "private" runs the suite's conftest.py first, as pytest does.
SESSION = """
import runpy, sys
if sys.argv[1] == "private":
    runpy.run_path(sys.argv[2])
import bpy
bpy.utils.user_resource("EXTENSIONS", path=".local", create=True)
bpy.ops.wm.save_userpref()
print("USER_FOLDER=" + bpy.utils.resource_path("USER"))
"""


def test_bpy_uses_this_runs_private_user_folder():
    folder = Path(os.environ["BLENDER_USER_RESOURCES"])
    assert folder.is_relative_to(tempfile.gettempdir()) and folder.name.startswith("viewsel-blender-user-")
    assert Path(bpy.utils.resource_path("USER")) == folder
    for kind in ("CONFIG", "SCRIPTS", "EXTENSIONS", "DATAFILES"):
        assert Path(bpy.utils.user_resource(kind)).is_relative_to(folder), kind
    real = Path.home() / ".config" / "blender"
    assert not [p for p in sys.path if p and Path(p).is_relative_to(real)]


def _session(mode: str, home: Path) -> subprocess.Popen:
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("BLENDER_USER_") and k != "XDG_CONFIG_HOME"}
    env["HOME"] = str(home)
    return subprocess.Popen(
        [sys.executable, "-c", SESSION, mode, str(CONFTEST)],
        env=env, cwd=home, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _user_folder(run: subprocess.Popen) -> Path:
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err[-3000:]
    return Path(next(line for line in out.splitlines() if line.startswith("USER_FOLDER=")).partition("=")[2])


def test_two_runs_at_once_each_use_and_remove_their_own_folder(tmp_path):
    homes = [tmp_path / name for name in ("first", "second", "unprotected")]
    runs = [_session("private", homes[0]), _session("private", homes[1]), _session("plain", homes[2])]
    folders = [_user_folder(run) for run in runs]

    assert folders[0] != folders[1]
    for home, folder in zip(homes[:2], folders[:2], strict=True):
        assert folder.is_relative_to(tempfile.gettempdir()) and not folder.exists()  # removed at exit
        assert not (home / ".config" / "blender").exists()
    # Without it, the same session writes into the user's real folder: what the private one prevents.
    assert folders[2].is_relative_to(homes[2] / ".config" / "blender")
    assert (folders[2] / "config" / "userpref.blend").is_file()
