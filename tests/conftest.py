# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures every tier shares, and a private Blender user folder for the whole run.

pytest imports this file before any test module, so the folder is set before anything imports bpy.
"""

from __future__ import annotations

import atexit
import builtins
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Variables that would send part of Blender's user folder elsewhere (the real one, say).
BLENDER_USER_OVERRIDES = (
    "BLENDER_USER_CONFIG",
    "BLENDER_USER_SCRIPTS",
    "BLENDER_USER_EXTENSIONS",
    "BLENDER_USER_DATAFILES",
)


def private_blender_user_folder() -> Path:
    """A fresh, empty Blender user folder for this run (BLENDER_USER_RESOURCES), removed when the run ends.

    Blender then never reads or writes ~/.config/blender: no wheels of the user's extensions on sys.path,
    none of them re-synced or deleted when a test installs an extension, and two runs cannot meet.
    """
    for name in BLENDER_USER_OVERRIDES:
        os.environ.pop(name, None)
    folder = Path(tempfile.mkdtemp(prefix="viewsel-blender-user-"))
    os.environ["BLENDER_USER_RESOURCES"] = str(folder)
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


BLENDER_USER_FOLDER = private_blender_user_folder()


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[EXIT_STATUS] = int(exitstatus)


EXIT_STATUS = pytest.StashKey[int]()


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """End a run that imported bpy 4.x here, once pytest has said everything, with the run's exit status.

    WORKAROUND: the bpy 4.5 module can hang at interpreter exit when one process has done much (the whole
    suite): a static destructor in bpy (``GlobalState``) destroys a condition variable that its own
    ``delayed_close_thread_run`` thread still waits on, so exit never returns (seen in CI and here, bpy
    4.5.17; the tiers alone exit). Nothing is left to do by then: the user folder is removed first.
    """
    bpy = sys.modules.get("bpy")
    if bpy is None or EXIT_STATUS not in config.stash or bpy.app.version >= (5, 0, 0):
        return
    shutil.rmtree(BLENDER_USER_FOLDER, ignore_errors=True)
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    os._exit(config.stash[EXIT_STATUS])


@pytest.fixture(scope="session")
def build_addon():
    """build_addon.py, the extension build script at the top of the repository, as a module."""
    spec = importlib.util.spec_from_file_location("build_addon", ROOT / "build_addon.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def hide_module(monkeypatch):
    """``hide_module("nrrd")``: importing that module raises ModuleNotFoundError, as if not installed."""
    real_import = builtins.__import__

    def hide(name: str) -> None:
        def fake_import(wanted, *args, **kwargs):
            if wanted == name:
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return real_import(wanted, *args, **kwargs)

        monkeypatch.setattr(builtins, "__import__", fake_import)

    return hide
