# SPDX-License-Identifier: GPL-3.0-or-later
"""The built extension zip installs through Blender's extension system and registers everything."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "blender_viewsel"


def _ui_operators() -> set[str]:
    """Every viewsel operator the panels and lists name."""
    names = set()
    for path in (PACKAGE / "ui").glob("*.py"):
        names.update(re.findall(r'operator\(\s*"(viewsel\.\w+)"', path.read_text()))
    return names


def _ui_panels() -> set[str]:
    names = set()
    for path in (PACKAGE / "ui").glob("*.py"):
        names.update(re.findall(r"^class (VIEWSEL_(?:PT|UL)_\w+)\(", path.read_text(), re.M))
    return names


def test_manifest_version_matches_the_package():
    import blender_viewsel

    manifest = tomllib.loads((PACKAGE / "blender_manifest.toml").read_text())
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert manifest["version"] == blender_viewsel.__version__ == project["project"]["version"]
    assert manifest["id"] == "blender_viewsel"
    assert manifest["blender_version_min"] == "4.5.0"
    assert "files" in manifest["permissions"]
    assert project["project"]["requires-python"] == ">=3.11,<3.14"  # Blender's two Python lines


def test_every_operator_and_panel_the_ui_names_is_registered():
    for idname in _ui_operators():
        category, name = idname.split(".")
        assert getattr(getattr(bpy.ops, category), name).idname() in dir(bpy.types), idname
    for name in _ui_panels():
        assert hasattr(bpy.types, name), name


def test_built_zip_installs_and_enables(tmp_path):
    import addon_utils

    import blender_viewsel

    manifest_before = (PACKAGE / "blender_manifest.toml").read_bytes()
    built = subprocess.run(
        [sys.executable, str(ROOT / "build_addon.py"), "--no-wheels", "--output-dir", str(tmp_path / "dist")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert (PACKAGE / "blender_manifest.toml").read_bytes() == manifest_before  # put back as it was
    assert not (PACKAGE / "wheels").exists()
    zips = sorted((tmp_path / "dist").glob("blender_viewsel-*.zip"))
    assert [z.name for z in zips] == [f"blender_viewsel-{blender_viewsel.__version__}.zip"], built.stdout
    # Installing re-syncs the wheels of every extension Blender knows: only ever in this run's own user folder.
    assert Path(bpy.utils.user_resource("EXTENSIONS")).is_relative_to(os.environ["BLENDER_USER_RESOURCES"])

    blender_viewsel.unregister()  # the source tree's copy steps aside for the installed one
    repo_dir = tmp_path / "repo"
    repo_dir.mkdir()
    repos = bpy.context.preferences.extensions.repos
    module = None
    try:
        bpy.ops.preferences.extension_repo_add(
            name="viewsel_test", type="LOCAL", use_custom_directory=True, custom_directory=str(repo_dir)
        )
        repo = next(r for r in repos if Path(r.directory) == repo_dir)
        result = bpy.ops.extensions.package_install_files(
            filepath=str(zips[0]), repo=repo.module, enable_on_install=True
        )
        assert "FINISHED" in result
        module = f"bl_ext.{repo.module}.blender_viewsel"
        assert module in bpy.context.preferences.addons
        assert sys.modules[module].__version__ == blender_viewsel.__version__
        assert bpy.context.preferences.addons[module].preferences is not None
        assert hasattr(bpy.types.Scene, "viewsel")
        for idname in _ui_operators():
            category, name = idname.split(".")
            assert getattr(getattr(bpy.ops, category), name).idname() in dir(bpy.types), idname
        for name in _ui_panels():
            assert hasattr(bpy.types, name), name
        addon_utils.disable(module)
        assert not hasattr(bpy.types, "VIEWSEL_OT_import_volume")
        assert not hasattr(bpy.types.Scene, "viewsel")
    finally:
        if module is not None and module in bpy.context.preferences.addons:
            addon_utils.disable(module)
        index = next((i for i, r in enumerate(repos) if Path(r.directory) == repo_dir), None)
        if index is not None:
            bpy.ops.preferences.extension_repo_remove(index=index, remove_files=True)
        blender_viewsel.register()


def test_blender_keeps_only_the_newest_version_of_a_wheel_name():
    """Why each pure wheel is one version for both Python lines: both pass Blender's Python check, and of two
    wheels with one name it extracts only the newest (wheel_manager.wheel_list_deduplicate_as_skip_set)."""
    from _bpy_internal.extensions import wheel_manager

    older, newer = "/ext/wheels/nibabel-5.3.3-py3-none-any.whl", "/ext/wheels/nibabel-5.5.0-py3-none-any.whl"
    scipy = "/ext/wheels/scipy-1.17.1-cp311-cp311-win_amd64.whl"
    assert wheel_manager.wheel_list_deduplicate_as_skip_set([("ext", [older, newer, scipy])]) == {older}


class _Layout:
    """A stand-in for UILayout that records what a panel draws (panels cannot draw in background mode)."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = False

    def _child(self, *args, **kwargs):
        return _Layout(self.log)

    row = column = box = split = _child

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties or name in data.keys(), name
        self.log.append(("prop", name))

    def operator(self, idname, **kwargs):
        category, name = idname.split(".")
        assert getattr(getattr(bpy.ops, category), name).idname() in dir(bpy.types), idname
        self.log.append(("operator", idname))
        from types import SimpleNamespace

        return SimpleNamespace()

    def label(self, **kwargs):
        self.log.append(("label", kwargs.get("text")))

    def template_list(self, list_type, list_id, data, propname, active_data, active_propname, **kwargs):
        assert hasattr(bpy.types, list_type) and propname in data.bl_rna.properties
        self.log.append(("list", propname))

    def template_color_ramp(self, data, name, **kwargs):
        self.log.append(("ramp", name))


def test_panels_draw_before_and_after_a_run(scored):
    from types import SimpleNamespace

    from blender_viewsel.ui import panels

    bpy.ops.viewsel.create_cameras()
    for cls in panels.classes:
        log = []
        stand_in = SimpleNamespace(layout=_Layout(log))
        if hasattr(cls, "poll") and not cls.poll(bpy.context):
            continue
        cls.draw(stand_in, bpy.context)
        assert log, cls.__name__
    log = []
    panels.VIEWSEL_PT_results.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    assert ("list", "views") in log
