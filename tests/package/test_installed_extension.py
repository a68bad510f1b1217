# SPDX-License-Identifier: GPL-3.0-or-later
"""The built extension end to end, where only Blender is installed: its own wheels, not the venv, make it work.

Builds the real zips for this platform, one per Python line (wheels cached in build/wheels), makes an
environment that holds bpy and what bpy itself needs (numpy among them) and nothing else, and runs
installed_session.py there, in a fresh Blender user folder, beside another extension that bundles a wheel:
Blender must refuse the other line's zip and run this line's. readonly_session.py runs the zip installed
read-only, by a user who cannot write to it nor to $HOME. Runs on whichever Blender this suite runs on:
bpy 5.3.1 on the 3.13 line, bpy 4.5.17 on the 3.11 line.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import platform
import re
import shutil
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


LINE = f"{sys.version_info[0]}.{sys.version_info[1]}"


@pytest.fixture(scope="module")
def zips(build_addon, tmp_path_factory) -> dict[str, Path]:
    """The real zips for this platform, one per Python line, built by build_addon.py with every wheel they
    bundle: ``{"3.11": path, "3.13": path}``."""
    if _this_platform() not in build_addon.PLATFORMS:
        pytest.skip(f"build_addon.py builds no zip for {_this_platform()}")
    out = tmp_path_factory.mktemp("dist")
    built = subprocess.run(
        [sys.executable, str(ROOT / "build_addon.py"), "--platforms", _this_platform(), "--output-dir", str(out)],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-4000:]
    platform = _this_platform().replace("-", "_")  # as Blender's builder names it
    found = {line: sorted(out.glob(f"blender_viewsel-*-{platform}-{build_addon.line_tag(line)}.zip"))
             for line in build_addon.PYTHON_LINES}  # fmt: skip
    assert all(len(paths) == 1 for paths in found.values()) and len(list(out.glob("*.zip"))) == 2, built.stdout
    return {line: paths[0] for line, paths in found.items()}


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


def _session_environment(tmp_path: Path) -> dict[str, str]:
    """The environment of a session: a fresh Blender user folder and $HOME (the cache must not land there),
    numba's cache variable unset."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("BLENDER_USER_", "PYTHON", "NUMBA_", "XDG_"))}
    for name in ("blender_user", "home", "work"):
        (tmp_path / name).mkdir()
    return env | {"BLENDER_USER_RESOURCES": str(tmp_path / "blender_user"), "HOME": str(tmp_path / "home")}


def _run_session(bare_python: Path, zips: dict[str, Path], tmp_path: Path) -> tuple[dict, Path, str]:
    """installed_session.py: (its report, the Blender user folder, what Blender said of the other line's zip)."""
    env = _session_environment(tmp_path)
    report = tmp_path / "report.json"
    (wrong,) = (path for line, path in zips.items() if line != LINE)
    arguments = [report, zips[LINE], _other_extension(tmp_path), ROOT / "data" / "tooth.nrrd",
                 _small_nifti(tmp_path), tmp_path / "work", wrong]  # fmt: skip
    run = subprocess.run(
        [str(bare_python), "-I", str(SESSION), *map(str, arguments)],
        cwd=tmp_path / "work", env=env, capture_output=True, text=True, timeout=SESSION_TIMEOUT,
    )  # fmt: skip
    assert run.returncode == 0 and report.is_file(), run.stdout[-3000:] + run.stderr[-5000:]
    refusal = run.stdout.partition("viewsel-session: the other line's zip\n")[2].partition("viewsel-session: done")[0]
    return json.loads(report.read_text()), tmp_path / "blender_user", refusal


def _expected_wheels(build_addon) -> set[str]:
    """The dist-info folders Blender should extract here: this Python line's compiled wheels and the pure ones."""
    requirements = build_addon.compiled_requirements(_this_platform(), LINE) + build_addon.pure_requirements(LINE)
    names = {r.partition("==")[0].lower().replace("-", "_") + "-" + r.partition("==")[2] for r in requirements}
    return {f"{name}.dist-info" for name in names} | {"viewsel_probe_dependency-1.0.dist-info"}


def test_each_zip_carries_its_lines_wheels_only(zips, build_addon):
    for line, path in zips.items():
        with zipfile.ZipFile(path) as archive:
            wheels = [Path(name).name for name in archive.namelist() if name.startswith("wheels/")]
        wanted = build_addon.compiled_requirements(_this_platform(), line) + build_addon.pure_requirements(line)
        assert sorted(w.split("-")[0] + "==" + w.split("-")[1] for w in wheels) == sorted(wanted), path.name
        tag = "cp" + line.replace(".", "")
        assert all(f"-{tag}-" in w or w.endswith("-py3-none-any.whl") for w in wheels), wheels


def test_installed_zip_works_with_its_own_wheels_and_uninstalls_cleanly(bare_python, zips, build_addon, tmp_path):
    report, user_folder, refusal = _run_session(bare_python, zips, tmp_path)

    assert not any(report["before_bpy"].values()), report["before_bpy"]  # only bpy and its own needs are there
    assert Path(report["user_folder"]).resolve() == user_folder.resolve()
    # The other line's zip: Blender says why it will not install it, and installs nothing of it.
    version = ".".join(map(str, report["blender_version"]))
    why = {"3.13": "must be less than the maximum version (5.1.0)",
           "3.11": "doesn't meet the minimum supported version (5.1.0)"}[LINE]  # fmt: skip
    assert f"ERROR blender_viewsel: This Blender version ({version}) {why}" in refusal.splitlines(), refusal
    assert report["after_wrong"] == {"types": [], "scene_property": False, "addons": [], "package_folder": False}
    assert report["wheels_after_wrong"] == ["viewsel_probe_dependency-1.0.dist-info"]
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
    # The CPU backend runs the compiled kernels from the zip's own numba, cached in the extension's user folder
    # (bpy.utils.extension_path_user), never in the extension itself nor in $HOME.
    assert session["cpu"].startswith("compiled kernels, numba "), session["cpu"]
    assert not [note for note in session["notes"] if "compiled kernels" in note]
    assert {Path(p).suffix for p in session["kernel_cache"]} == {".nbi", ".nbc"}, session["kernel_cache"]
    assert all(p.startswith("numba/") for p in session["kernel_cache"]), session["kernel_cache"]
    assert session["kernel_cache_in_package"] == []
    assert not list((tmp_path / "home").rglob("*.nb[ic]")), list((tmp_path / "home").rglob("*"))

    assert report["uninstall"] == ["FINISHED"]
    # The uninstall took the cache with the user folder: no compiled kernel is left anywhere.
    after = {"types": [], "scene_property": False, "addons": [], "package_folder": False, "user_folder": False}
    assert report["after"] == after
    assert not [p for p in tmp_path.rglob("cpu_kernels.*") if p.suffix in (".nbi", ".nbc")]
    # The user's other extension keeps its wheel, and it still imports.
    assert report["wheels_after"] == ["viewsel_probe_dependency-1.0.dist-info"]
    assert report["other_wheel_value"] == 42


def _as_a_user_who_cannot_write_there() -> list[str]:
    """The command prefix that runs a process without the rights to write where write bits say no: root
    without the capabilities that pass over them (setpriv); any other user as it is."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root, and no setpriv to run the session without CAP_DAC_OVERRIDE")
    return [setpriv, "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search", "--"]


@pytest.mark.parametrize("writable", ["user-folder", "nothing"])
def test_read_only_install_with_an_unwritable_home(bare_python, zips, tmp_path, writable):
    """Installed read-only, as a system repository is, with $HOME not writable: the kernels are cached in the
    extension's user folder while it can be written, else numpy's passes run, with one note, and no traceback."""
    env = _session_environment(tmp_path)
    (tmp_path / "home").chmod(0o555)
    report = tmp_path / "report.json"
    arguments = [report, zips[LINE], ROOT / "data" / "tooth.nrrd", tmp_path / "work", writable]
    try:
        run = subprocess.run(
            [*_as_a_user_who_cannot_write_there(), str(bare_python), "-I", str(SESSION), "--read-only",
             *map(str, arguments)],
            cwd=tmp_path / "work", env=env, capture_output=True, text=True, timeout=SESSION_TIMEOUT,
        )  # fmt: skip
    finally:  # so that pytest can remove it all
        for path in [tmp_path, *tmp_path.rglob("*")]:
            if path.is_dir() and not path.is_symlink():
                path.chmod(0o755)
    assert run.returncode == 0 and report.is_file(), run.stdout[-3000:] + run.stderr[-5000:]
    said = json.loads(report.read_text())
    assert said["install"] == ["FINISHED"]
    assert not any(said["writable"].values()), said["writable"]  # the test itself: nothing there can be written
    assert said["steps"] == {"import": ["FINISHED"], "evaluate": ["FINISHED"]}
    assert len(said["representatives"]) == 3
    kernel_notes = [note for note in said["notes"] if "compiled kernels" in note]
    if writable == "user-folder":
        assert said["cpu"].startswith("compiled kernels, numba ") and not kernel_notes, said
        assert {Path(p).suffix for p in said["kernel_cache"]} == {".nbi", ".nbc"}, said["kernel_cache"]
    else:
        assert said["cpu"].startswith("numpy's passes (the compiled kernels did not load: no writable cache folder")
        (note,) = kernel_notes
        assert f"no writable cache folder for them ({said['user_folder']}/numba: Permission denied)" in note, note
        assert said["kernel_cache"] == []
    assert said["kernel_cache_in_package"] == []
    assert "Traceback" not in run.stdout + run.stderr, run.stdout[-3000:] + run.stderr[-3000:]
