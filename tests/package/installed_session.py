# SPDX-License-Identifier: GPL-3.0-or-later
"""A user's session with the built extension, run by test_installed_extension.py in an environment with bpy only.

    python installed_session.py REPORT.json EXTENSION.zip OTHER.zip TOOTH.nrrd SMALL.nii WORKDIR WRONG.zip

Installs another extension that bundles a wheel (the user's own), tries our zip for the other Python line
(Blender should refuse it), then installs ours into the default local repository; imports and evaluates the
tooth through the installed add-on, creates the cameras, scores the best one with an example script (which
must find the installed API), imports a NIfTI file, uninstalls ours and writes what it saw to REPORT.json.

    python installed_session.py --read-only REPORT.json EXTENSION.zip TOOTH.nrrd WORKDIR {user-folder,nothing}

The extension installed read-only, as a system repository is, used by someone who cannot write to it nor to
$HOME (run as a user without those rights: root without the capabilities that pass over write bits).
Installs it, then takes the write bits off its folder and the wheels Blender extracted (with ``nothing``,
off the extension's user folder too), checks that they cannot be written, imports and evaluates the tooth
with the add-on's operators, and writes what it saw to REPORT.json.

Asserts nothing itself.
"""

from __future__ import annotations

import importlib.util
import json
import stat
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DEVELOPER_PACKAGES = ("scipy", "moderngl", "glcontext", "nrrd", "nibabel", "PIL", "numba", "llvmlite", "dask",
                      "blender_viewsel")  # fmt: skip
BUNDLED = {"scipy": "scipy", "moderngl": "moderngl", "nrrd": "pynrrd", "nibabel": "nibabel", "PIL": "pillow",
           "numba": "numba", "llvmlite": "llvmlite"}  # fmt: skip


def _origins(site_packages: Path) -> dict[str, str]:
    """For each bundled module: where it was imported from, relative to the extensions' site-packages."""
    import importlib

    found = {}
    for module in BUNDLED:
        path = Path(importlib.import_module(module).__file__).resolve()
        found[module] = path.relative_to(site_packages).as_posix() if path.is_relative_to(site_packages) else str(path)
    return found


def _evaluate(module_name: str, tooth: str, nifti: str, workdir: Path) -> dict:
    """Import, evaluate and frame the tooth through the installed add-on's operators, score the best camera with
    examples/score_active_camera.py, then import a NIfTI file."""
    import addon_utils
    import bpy

    steps, settings = _import_and_evaluate(tooth, workdir)
    steps["cameras"] = bpy.ops.viewsel.create_cameras()
    result = json.loads(settings.result_json)
    viewpoints = bpy.data.collections.get("Viewpoints")
    cameras = [o.name for o in viewpoints.objects if o.type == "CAMERA"] if viewpoints else []
    bpy.context.scene.camera = bpy.data.objects.get(cameras[0]) if cameras else None
    example = _run_example(EXAMPLES / "score_active_camera.py")
    steps["nifti"] = bpy.ops.viewsel.import_volume(filepath=nifti)
    return {
        "steps": {name: sorted(value) for name, value in steps.items()},
        "representatives": result["representatives"],
        "scored_shape": result["scored_shape"],
        "cameras": cameras,
        "ran_from": str(_package_folder(module_name)),
        "nifti_object": bpy.context.active_object.name if bpy.context.active_object else None,
        "example": example,
        "cpu": sys.modules[f"{module_name}.gpu.numpy_backend"].NumpyBackend().renderer,
        "notes": result["notes"],
        "kernel_cache": kernel_cache(Path(bpy.utils.extension_path_user(module_name))),
        "kernel_cache_in_package": kernel_cache(_package_folder(module_name)),
        "addon_utils": sorted(m.__name__ for m in addon_utils.modules() if m.__name__.endswith(".blender_viewsel")),
    }


def _import_and_evaluate(tooth: str, workdir: Path):
    """Import the tooth into a fresh saved scene and evaluate it with the panel's operators, small and on the
    CPU: ({step: the operator's result}, the scene's settings)."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(workdir / "session.blend"))
    settings = bpy.context.scene.viewsel
    settings.sphere, settings.partitions, settings.backend, settings.max_resolution = "octahedron:1", 3, "numpy", 32
    steps = {"import": bpy.ops.viewsel.import_volume(filepath=tooth)}
    steps["evaluate"] = bpy.ops.viewsel.evaluate_views()
    return steps, settings


def kernel_cache(folder: Path) -> list[str]:
    """The numba cache files of the compiled kernels anywhere under ``folder``, relative to it."""
    found = folder.rglob("cpu_kernels.*") if folder.is_dir() else ()
    return sorted(p.relative_to(folder).as_posix() for p in found if p.suffix in (".nbi", ".nbc"))


def _package_folder(module_name: str) -> Path:
    return Path(sys.modules[module_name].__file__).resolve().parent


def _run_example(script: Path) -> dict:
    """An example script as ``blender -b FILE.blend --python SCRIPT`` runs it: it must find the installed API."""
    import contextlib
    import io
    import runpy

    said = io.StringIO()
    argv, sys.argv = sys.argv, [str(script)]
    try:
        with contextlib.redirect_stdout(said):
            runpy.run_path(str(script), run_name="__main__")
        code = None
    except SystemExit as end:
        code = end.code
    finally:
        sys.argv = argv
    return {"exit": code, "said": said.getvalue()}


def _registered() -> dict:
    import bpy

    return {
        "types": sorted(name for name in dir(bpy.types) if name.startswith("VIEWSEL_")),
        "scene_property": hasattr(bpy.types.Scene, "viewsel"),
        "addons": sorted(
            addon.module for addon in bpy.context.preferences.addons if addon.module.endswith(".blender_viewsel")
        ),
    }


def _installed_wheels(site_packages: Path) -> list[str]:
    return sorted(p.name for p in site_packages.glob("*.dist-info")) if site_packages.is_dir() else []


def main(report_path: str, extension: str, other: str, tooth: str, nifti: str, workdir: str, wrong: str) -> None:
    report = {"before_bpy": {name: importlib.util.find_spec(name) is not None for name in DEVELOPER_PACKAGES}}
    import bpy

    report["user_folder"] = bpy.utils.resource_path("USER")
    report["blender_version"] = list(bpy.app.version)
    repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
    site_packages = Path(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                         f"python{sys.version_info[0]}.{sys.version_info[1]}", "site-packages").resolve()  # fmt: skip
    report["install_other"] = sorted(
        bpy.ops.extensions.package_install_files(filepath=other, repo=repo.module, enable_on_install=True)
    )
    print("viewsel-session: the other line's zip", flush=True)  # Blender's refusal follows in the output
    report["install_wrong"] = sorted(
        bpy.ops.extensions.package_install_files(filepath=wrong, repo=repo.module, enable_on_install=True)
    )
    print("viewsel-session: done", flush=True)
    report["after_wrong"] = _registered()
    report["after_wrong"]["package_folder"] = (Path(repo.directory) / "blender_viewsel").exists()
    report["wheels_after_wrong"] = _installed_wheels(site_packages)
    report["install"] = sorted(
        bpy.ops.extensions.package_install_files(filepath=extension, repo=repo.module, enable_on_install=True)
    )
    module_name = f"bl_ext.{repo.module}.blender_viewsel"
    user_folder = Path(bpy.utils.extension_path_user(module_name))
    report["wheels_installed"] = _installed_wheels(site_packages)
    report["imported_from"] = _origins(site_packages)
    report["registered"] = _registered()
    report["session"] = _evaluate(module_name, tooth, nifti, Path(workdir))
    report["repo_directory"] = str(Path(repo.directory).resolve())
    index = list(bpy.context.preferences.extensions.repos).index(repo)
    report["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(repo_index=index, pkg_id="blender_viewsel"))
    report["after"] = _registered()
    report["after"]["package_folder"] = (Path(repo.directory) / "blender_viewsel").exists()
    report["after"]["user_folder"] = user_folder.exists()
    report["wheels_after"] = _installed_wheels(site_packages)
    import viewsel_probe_dependency

    report["other_wheel_value"] = viewsel_probe_dependency.VALUE
    Path(report_path).write_text(json.dumps(report, indent=1), encoding="utf-8")


def _read_only(folder: Path) -> None:
    """Every folder and file under ``folder`` (and itself) without write bits."""
    for path in [*folder.rglob("*"), folder]:
        if not path.is_symlink():
            path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _writable(folder: Path) -> bool:
    try:
        (folder / "viewsel-probe").write_text("")
    except OSError:
        return False
    (folder / "viewsel-probe").unlink()
    return True


def read_only_session(report_path: str, extension: str, tooth: str, workdir: str, writable: str) -> None:
    """The read-only install (``--read-only``): see the module's docstring."""
    import bpy

    repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
    report = {
        "install": sorted(
            bpy.ops.extensions.package_install_files(filepath=extension, repo=repo.module, enable_on_install=True)
        )
    }
    module_name = f"bl_ext.{repo.module}.blender_viewsel"
    package = Path(repo.directory) / "blender_viewsel"
    site_packages = Path(bpy.utils.user_resource("EXTENSIONS"), ".local")
    user_folder = Path(bpy.utils.extension_path_user(module_name))
    read_only = [package, site_packages]
    if writable == "nothing":
        user_folder.mkdir(parents=True, exist_ok=True)
        read_only.append(user_folder)
    for folder in read_only:
        _read_only(folder)
    report["writable"] = {str(folder): _writable(folder) for folder in [*read_only, Path.home()]}

    steps, settings = _import_and_evaluate(tooth, Path(workdir))
    report["steps"] = {name: sorted(value) for name, value in steps.items()}
    result = json.loads(settings.result_json) if settings.result_json else {}
    report["notes"] = result.get("notes")
    report["representatives"] = result.get("representatives")
    report["cpu"] = sys.modules[f"{module_name}.gpu.numpy_backend"].NumpyBackend().renderer
    report["kernel_cache"] = kernel_cache(user_folder)
    report["kernel_cache_in_package"] = kernel_cache(package)
    report["user_folder"] = str(user_folder)
    Path(report_path).write_text(json.dumps(report, indent=1), encoding="utf-8")


if __name__ == "__main__":
    if sys.argv[1] == "--read-only":
        read_only_session(*sys.argv[2:])
    else:
        main(*sys.argv[1:])
