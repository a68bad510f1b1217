# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the compiled kernels are cached outside Blender, and that a kernel that cannot load, for any reason,
leaves a run on numpy's passes with one note and no traceback (the installed extension: tests/package)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")
ROOT = Path(__file__).resolve().parents[2]
GPU = ROOT / "blender_viewsel" / "gpu"
TOOTH = ROOT / "data" / "tooth.nrrd"

_EVALUATE = """
import json, sys
{before}
from blender_viewsel import api
result = api.evaluate(sys.argv[1], views="octahedron:1", backend="numpy", settings=api.Settings(max_resolution=16))
from blender_viewsel.gpu import numpy_backend
print(json.dumps({{"notes": result.notes, "renderer": numpy_backend.NumpyBackend().renderer}}))
"""
# numba failing as it did before: no cache locator for a read-only folder, at import, as a RuntimeError.
_NUMBA_FAILS = """
import importlib.abc
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "numba":
            raise RuntimeError("cannot cache function '_log2': no locator available for file 'cpu_kernels.py'")
sys.meta_path.insert(0, Refuse())
"""


def _kernel_notes(said: dict) -> list[str]:
    return [note for note in said["notes"] if "compiled kernels" in note]


def _kernel_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("cpu_kernels.*") if p.suffix in (".nbi", ".nbc"))


def _evaluate(before: str = "", **environment) -> tuple[dict, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "VIEWSEL_COMPILED")} | environment
    code = _EVALUATE.format(before=before)
    done = subprocess.run([sys.executable, "-c", code, str(TOOTH)], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1]), done.stderr


def test_the_kernels_are_cached_in_numba_cache_dir_never_beside_the_code(tmp_path):
    beside = set(_kernel_files(GPU))
    said, _ = _evaluate(NUMBA_CACHE_DIR=str(tmp_path))
    assert said["renderer"].startswith("compiled kernels") and not _kernel_notes(said)
    cached = _kernel_files(tmp_path)
    assert {p.suffix for p in cached} == {".nbi", ".nbc"}
    assert all(p.parent.parent == tmp_path for p in cached)  # numba's own layout: a folder per source folder
    assert set(_kernel_files(GPU)) == beside


@pytest.mark.skipif(sys.platform != "linux", reason="the user's cache folder is $XDG_CACHE_HOME on Linux")
def test_without_numba_cache_dir_the_kernels_are_cached_in_the_users_cache_folder(tmp_path):
    said, _ = _evaluate(XDG_CACHE_HOME=str(tmp_path))
    assert said["renderer"].startswith("compiled kernels")
    assert _kernel_files(tmp_path / "blender_viewsel" / "numba")


def test_no_writable_cache_folder_runs_numpys_passes_with_one_note(tmp_path):
    blocked = tmp_path / "a file, not a folder"
    blocked.write_text("")
    said, stderr = _evaluate(NUMBA_CACHE_DIR=str(blocked / "numba"))
    (note,) = _kernel_notes(said)
    assert note.startswith("numpy finished the run: the compiled kernels did not load: no writable cache folder")
    assert str(blocked) in note
    assert said["renderer"].startswith("numpy's passes (the compiled kernels did not load")
    assert "Traceback" not in stderr


def test_numba_failing_with_any_error_runs_numpys_passes_with_one_note(tmp_path):
    said, stderr = _evaluate(_NUMBA_FAILS, NUMBA_CACHE_DIR=str(tmp_path))
    (note,) = _kernel_notes(said)
    assert "the compiled kernels did not load: cannot cache function '_log2'" in note
    assert "Traceback" not in stderr and not _kernel_files(tmp_path)


def test_the_cli_says_the_note_and_ends_well_without_a_cache_folder(tmp_path):
    blocked = tmp_path / "blocked"
    blocked.write_text("")
    env = {k: v for k, v in os.environ.items() if k != "VIEWSEL_COMPILED"} | {"NUMBA_CACHE_DIR": str(blocked)}
    out = tmp_path / "result.json"
    done = subprocess.run(
        [sys.executable, "-m", "blender_viewsel", "evaluate", str(TOOTH), "--sphere", "octahedron:1",
         "--max-resolution", "16", "--backend", "numpy", "--json", str(out), "--quiet"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    notes = json.loads(out.read_text())["notes"]
    assert [n for n in notes if "the compiled kernels did not load" in n] == notes[-1:]
