# SPDX-License-Identifier: GPL-3.0-or-later
"""The built extension end to end, where only Blender is installed: its own wheels, not the venv, make it work.

Builds the real zip for this platform (wheels for both Python lines, cached in build/wheels), makes an
environment that holds bpy and what bpy itself needs (numpy among them) and nothing else, and runs
installed_session.py there, in a fresh Blender user folder, beside another extension that bundles a wheel.
Runs on whichever Blender this suite runs on: bpy 5.3.1 on the 3.13 line, bpy 4.5.17 on the 3.11 line.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import platform
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy wheel (pip install bpy)"),
]

ROOT = Path(__file__).resolve().parents[2]
SESSION = Path(__file__).with_name("installed_session.py")
SESSION_TIMEOUT = 600  # seconds; the session itself takes about 20 s here
OTHER_WHEEL = "viewsel_probe_dependency-1.0-py3-none-any.whl"


def _this_platform() -> str:
    """This machine as a Blender platform name (``linux-x64``), as Blender's builder spells it."""
    system = {"darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(platform.machine().lower(), platform.machine())
    return f"{system}-{machine}"


def _bpy_and_what_it_needs() -> list[importlib.metadata.Distribution]:
    """bpy and the distributions its requirements pull in (markers evaluated here), nothing else."""
    from packaging.requirements import Requirement

    found: dict[str, importlib.metadata.Distribution] = {}
    pending = ["bpy"]
    while pending:
        dist = importlib.metadata.distribution(pending.pop())
        name = dist.metadata["Name"].lower()
        if name in found:
            continue
        found[name] = dist
        for text in dist.requires or []:
            requirement = Requirement(text)
            if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
                pending.append(requirement.name)
    return list(found.values())


@pytest.fixture(scope="module")
def bare_python(tmp_path_factory) -> Path:
    """A venv of the base interpreter whose site-packages links only bpy and bpy's own requirements."""
    env = tmp_path_factory.mktemp("bpy_only")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    python = env / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    for dist in _bpy_and_what_it_needs():
        tops = {Path(str(f)).parts[0] for f in dist.files or () if not str(f).startswith("..")} - {"__pycache__"}
        for top in tops:
            Path(site, top).symlink_to(dist.locate_file(top))
    return python


@pytest.fixture(scope="module")
def extension_zip(build_addon, tmp_path_factory) -> Path:
    """The real zip for this platform, built by build_addon.py with every wheel it bundles."""
    if _this_platform() not in build_addon.PLATFORMS:
        pytest.skip(f"build_addon.py builds no zip for {_this_platform()}")
    out = tmp_path_factory.mktemp("dist")
    built = subprocess.run(
        [sys.executable, str(ROOT / "build_addon.py"), "--platforms", _this_platform(), "--output-dir", str(out)],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-4000:]
    (zip_path,) = out.glob("blender_viewsel-*.zip")
    return zip_path


def _other_extension(folder: Path) -> Path:
    """Another extension of the user's, bundling one small wheel of its own, whose wheel must survive us."""
    wheel = folder / OTHER_WHEEL
    dist_info = "viewsel_probe_dependency-1.0.dist-info"
    with zipfile.ZipFile(wheel, "w") as archive:
        archive.writestr("viewsel_probe_dependency/__init__.py", "VALUE = 42\n")
        archive.writestr(
            f"{dist_info}/METADATA", "Metadata-Version: 2.1\nName: viewsel-probe-dependency\nVersion: 1.0\n"
        )
        archive.writestr(f"{dist_info}/WHEEL", "Wheel-Version: 1.0\nRoot-Is-Purelib: true\nTag: py3-none-any\n")
        archive.writestr(f"{dist_info}/RECORD", f"viewsel_probe_dependency/__init__.py,,\n{dist_info}/RECORD,,\n")
    manifest = "\n".join([
        'schema_version = "1.0.0"', 'id = "viewsel_probe"', 'version = "1.0.0"', 'name = "Probe"',
        'tagline = "Another extension with a wheel"', 'maintainer = "tests"', 'type = "add-on"',
        'blender_version_min = "4.2.0"', 'license = ["SPDX:GPL-3.0-or-later"]', f'wheels = ["./wheels/{OTHER_WHEEL}"]',
    ])  # fmt: skip
    extension = folder / "viewsel_probe-1.0.0.zip"
    with zipfile.ZipFile(extension, "w") as archive:
        archive.writestr("blender_manifest.toml", manifest + "\n")
        archive.writestr("__init__.py", "def register():\n    pass\n\n\ndef unregister():\n    pass\n")
        archive.write(wheel, f"wheels/{OTHER_WHEEL}")
    return extension


def _small_nifti(folder: Path) -> Path:
    nibabel = pytest.importorskip("nibabel")
    path = folder / "ball.nii.gz"
    g = np.indices((12, 12, 12)).astype(np.float32) - 5.5
    nibabel.save(nibabel.Nifti1Image(np.clip(1 - np.sqrt((g**2).sum(axis=0)) / 5, 0, 1), np.eye(4)), str(path))
    return path


def _run_session(bare_python: Path, extension_zip: Path, tmp_path: Path) -> tuple[dict, Path]:
    user_folder = tmp_path / "blender_user"
    workdir = tmp_path / "work"
    user_folder.mkdir()
    workdir.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("BLENDER_USER_", "PYTHON"))}
    env["BLENDER_USER_RESOURCES"] = str(user_folder)
    report = tmp_path / "report.json"
    arguments = [report, extension_zip, _other_extension(tmp_path), ROOT / "data" / "tooth.nrrd",
                 _small_nifti(tmp_path), workdir]  # fmt: skip
    run = subprocess.run(
        [str(bare_python), "-I", str(SESSION), *map(str, arguments)],
        cwd=workdir, env=env, capture_output=True, text=True, timeout=SESSION_TIMEOUT,
    )  # fmt: skip
    assert run.returncode == 0 and report.is_file(), run.stdout[-3000:] + run.stderr[-5000:]
    return json.loads(report.read_text()), user_folder


def _expected_wheels(build_addon) -> set[str]:
    """The dist-info folders Blender should extract here: this Python line's compiled wheels and the pure ones."""
    line = f"{sys.version_info[0]}.{sys.version_info[1]}"
    requirements = build_addon.compiled_requirements(_this_platform(), line) + list(build_addon.PURE_WHEELS)
    names = {r.partition("==")[0].lower().replace("-", "_") + "-" + r.partition("==")[2] for r in requirements}
    return {f"{name}.dist-info" for name in names} | {"viewsel_probe_dependency-1.0.dist-info"}


def test_installed_zip_works_with_its_own_wheels_and_uninstalls_cleanly(
    bare_python, extension_zip, build_addon, tmp_path
):
    report, user_folder = _run_session(bare_python, extension_zip, tmp_path)

    assert not any(report["before_bpy"].values()), report["before_bpy"]  # only bpy and its own needs are there
    assert Path(report["user_folder"]).resolve() == user_folder.resolve()
    assert report["install_other"] == ["FINISHED"] and report["install"] == ["FINISHED"]
    # Only this Python line's wheels are extracted, one version of each, numpy not among them (Blender's own).
    assert {name.lower() for name in report["wheels_installed"]} == _expected_wheels(build_addon)
    assert all(not Path(origin).is_absolute() for origin in report["imported_from"].values()), report["imported_from"]

    module = "bl_ext.user_default.blender_viewsel"
    assert report["registered"]["addons"] == [module]
    assert report["registered"]["scene_property"] and "VIEWSEL_OT_evaluate_views" in report["registered"]["types"]
    session = report["session"]
    assert session["steps"] == {step: ["FINISHED"] for step in ("import", "evaluate", "cameras", "nifti")}
    assert Path(session["ran_from"]).is_relative_to(report["repo_directory"])
    assert max(session["scored_shape"]) == 32
    assert len(session["cameras"]) == len(session["representatives"]) == 3
    assert session["nifti_object"]
    # A script reaches the installed API as the README says: bl_ext.user_default.blender_viewsel, or addon_utils.
    assert session["example"]["exit"] == 0, session["example"]
    assert re.search(r"^rank 1 of 33: ", session["example"]["said"], re.MULTILINE), session["example"]
    assert session["addon_utils"] == [module]
    # The CPU backend runs the compiled kernels from the zip's own numba, compiled and cached in the extension.
    assert session["cpu"].startswith("compiled kernels, numba "), session["cpu"]
    assert {".nbi", ".nbc"} <= set(session["kernel_cache"]), session["kernel_cache"]

    assert report["uninstall"] == ["FINISHED"]
    assert report["after"] == {"types": [], "scene_property": False, "addons": [], "package_folder": False}
    # The user's other extension keeps its wheel, and it still imports.
    assert report["wheels_after"] == ["viewsel_probe_dependency-1.0.dist-info"]
    assert report["other_wheel_value"] == 42
