# SPDX-License-Identifier: GPL-3.0-or-later
"""What build_addon.py puts in the extension zips, and what the manifest says (no downloads, no bpy)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "blender_viewsel"


def _name(requirement: str) -> str:
    return requirement.partition("==")[0].lower()


def test_compiled_wheels_follow_each_python_lines_requirements(build_addon):
    for line, requirements in build_addon.PYTHON_LINES.items():
        pins = build_addon.pinned_versions(requirements)
        wanted = build_addon.compiled_requirements("linux-x64", line)
        assert wanted == [f"{name}=={pins[name]}" for name in build_addon.COMPILED]
    assert "scipy==1.17.1" in build_addon.compiled_requirements("windows-x64", "3.11")
    assert "scipy==1.18.1" in build_addon.compiled_requirements("windows-x64", "3.13")
    # Blender 5.0 and later have no Intel macOS build: that zip carries the 3.11 line only, with older GL wheels.
    assert build_addon.PLATFORM_PYTHONS["macos-x64"] == ("3.11",)
    assert "moderngl==5.12.0" in build_addon.compiled_requirements("macos-x64", "3.11")
    # The last numba for Intel macOS; the compiled kernels' tests pass on it too.
    assert {"numba==0.62.1", "llvmlite==0.45.1"} <= set(build_addon.compiled_requirements("macos-x64", "3.11"))


def test_pure_wheels_are_one_version_for_both_lines(build_addon):
    names = [_name(r) for r in build_addon.PURE_WHEELS]
    assert len(names) == len(set(names))  # Blender would keep only the newest of two
    lines = [build_addon.pinned_versions(path) for path in build_addon.PYTHON_LINES.values()]
    for requirement in build_addon.PURE_WHEELS:
        name, _, version = requirement.partition("==")
        pinned = {pins[name.lower()] for pins in lines if name.lower() in pins}
        if len(pinned) == 1:  # where both development sets agree, the zip carries that same version
            assert pinned == {version}, requirement
    assert "nibabel==5.3.3" in build_addon.PURE_WHEELS  # 5.5 asks for numpy >= 2, which Blender 4.5 lacks


def test_numpy_and_dask_are_never_bundled(build_addon):
    bundled = set(build_addon.COMPILED) | {_name(r) for r in build_addon.PURE_WHEELS}
    assert {"scipy", "moderngl", "glcontext", "pillow", "pynrrd", "nibabel", "numba", "llvmlite"} <= bundled
    assert not bundled & {"numpy", "dask", "distributed", "bpy"}


def test_manifest_credits_the_project_and_every_bundled_package(build_addon):
    manifest = tomllib.loads((PACKAGE / "blender_manifest.toml").read_text(encoding="utf-8"))
    holders = " ".join(manifest["copyright"]).lower()
    assert manifest["copyright"][0].endswith("blender_viewsel developers")
    bundled = [*build_addon.COMPILED, *(_name(r) for r in build_addon.PURE_WHEELS)]
    uncredited = [name for name in bundled if name not in holders]
    assert not uncredited
    assert all(re.fullmatch(r"\d{4}(-\d{4})? \S.*", entry) for entry in manifest["copyright"])
    assert manifest["website"].startswith("https://")
    assert re.fullmatch(r"blender_viewsel developers <\S+>", manifest["maintainer"])
    assert manifest["blender_version_min"] == "4.5.0" and "blender_version_max" not in manifest


def test_the_package_never_edits_sys_path():
    """The extension moderation rules forbid it: Blender's own modules are reached the supported way."""
    edits = re.compile(r"sys\.path\s*(\.(append|insert|extend)\s*\(|\+=|\[.*\]\s*=)|site\.addsitedir")
    offenders = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if edits.search(line)
    ]
    assert not offenders


def test_filled_manifest_lists_wheels_and_platforms(build_addon):
    text = (PACKAGE / "blender_manifest.toml").read_text(encoding="utf-8")
    wheels = ["./wheels/scipy-1.17.1-cp311-cp311-win_amd64.whl", "./wheels/scipy-1.18.1-cp313-cp313-win_amd64.whl"]
    filled = tomllib.loads(build_addon.filled_manifest(text, wheels, ["windows-x64"]))
    assert filled["wheels"] == wheels
    assert filled["platforms"] == ["windows-x64"]
    assert filled["permissions"] == tomllib.loads(text)["permissions"]
    assert filled["copyright"] == tomllib.loads(text)["copyright"]
    assert "platforms" not in tomllib.loads(build_addon.filled_manifest(text, [], []))
