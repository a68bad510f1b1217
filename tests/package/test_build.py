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
    # Blender 5.0 and later have no Intel macOS build: that zip is for the 3.11 line only.
    assert build_addon.PLATFORM_PYTHONS["macos-x64"] == ("3.11",)
    assert build_addon.line_platforms("3.13", list(build_addon.PLATFORMS)) == [
        "linux-x64",
        "windows-x64",
        "macos-arm64",
    ]
    # The last numba for Intel macOS; the compiled kernels' tests pass on it too.
    assert {"numba==0.62.1", "llvmlite==0.45.1"} <= set(build_addon.compiled_requirements("macos-x64", "3.11"))


def test_macos_zips_carry_no_gl_backend_it_cannot_start(build_addon):
    """The moderngl backend asks for GL 4.3; macOS has 4.1 at most."""
    assert "require=430" in (PACKAGE / "gpu" / "moderngl_backend.py").read_text(encoding="utf-8")
    for platform in ("macos-arm64", "macos-x64"):
        names = {_name(r) for r in build_addon.compiled_requirements(platform, "3.11")}
        assert not names & {"moderngl", "glcontext"} and {"scipy", "numba", "pillow"} <= names
    assert {"moderngl", "glcontext"} <= {_name(r) for r in build_addon.compiled_requirements("windows-x64", "3.13")}


def test_each_line_carries_its_own_pins_and_only_what_its_python_loads(build_addon):
    for line, requirements in build_addon.PYTHON_LINES.items():
        pins = build_addon.pinned_versions(requirements)
        pure = build_addon.pure_requirements(line)
        assert pure == [f"{name}=={pins[name.lower()]}" for name in map(_name, pure)]
        assert len({_name(r) for r in pure}) == len(pure)  # Blender would extract only the newest of two
    assert {"nibabel==5.3.3", "importlib_resources==7.1.0"} <= set(build_addon.pure_requirements("3.11"))
    on_313 = {_name(r): r for r in build_addon.pure_requirements("3.13")}
    assert on_313["nibabel"] == "nibabel==5.5.0" and "importlib_resources" not in on_313  # only before 3.12
    assert build_addon.line_tag("3.11") == "py311"


def test_each_lines_zip_is_for_its_blenders_only(build_addon):
    """4.5 LTS and 5.0 run Python 3.11, 5.1 and later 3.13; a maximum is the first version not supported."""
    assert build_addon.BLENDER_VERSIONS == {
        "3.11": {"blender_version_min": "4.5.0", "blender_version_max": "5.1.0"},
        "3.13": {"blender_version_min": "5.1.0"},
    }
    text = (PACKAGE / "blender_manifest.toml").read_text(encoding="utf-8")
    for line, versions in build_addon.BLENDER_VERSIONS.items():
        filled = tomllib.loads(build_addon.filled_manifest(text, [], ["linux-x64"], versions))
        assert {k: v for k, v in filled.items() if k.startswith("blender_version")} == versions, line
        assert filled["permissions"] == tomllib.loads(text)["permissions"]


def test_manifest_declares_the_network_for_a_remote_scheduler_only():
    manifest = tomllib.loads((PACKAGE / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert set(manifest["permissions"]) == {"files", "network"}
    assert "Dask scheduler on another machine" in manifest["permissions"]["network"]


def test_numpy_and_dask_are_never_bundled(build_addon):
    bundled = set(build_addon.COMPILED) | set(build_addon.PURE)
    assert {"scipy", "moderngl", "glcontext", "pillow", "pynrrd", "nibabel", "numba", "llvmlite"} <= bundled
    assert not bundled & {"numpy", "dask", "distributed", "bpy"}


def test_manifest_credits_the_project_and_every_bundled_package(build_addon):
    manifest = tomllib.loads((PACKAGE / "blender_manifest.toml").read_text(encoding="utf-8"))
    holders = " ".join(manifest["copyright"]).lower()
    assert manifest["copyright"][0].endswith("blender_viewsel developers")
    bundled = [*build_addon.COMPILED, *build_addon.PURE]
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
