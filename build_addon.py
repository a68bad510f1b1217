# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the installable extension zips (``make addon``): one per platform, for Blender 4.5 LTS to 5.3.

Each zip carries the wheels Blender does not ship (numpy is Blender's own) for both of Blender's
Python lines side by side: cp311 (Blender 4.5 LTS, 5.0) and cp313 (5.1 to 5.3). At install Blender
extracts only the wheels for its own Python and platform. Downloads are cached in build/wheels; the
zips are built from a copy of the package, with the manifest's ``platforms`` and ``wheels`` filled in.

    python build_addon.py                          # dist/blender_viewsel-0.1.0-<platform>.zip for each platform
    python build_addon.py --platforms linux-x64    # one platform
    python build_addon.py --no-wheels              # no downloads: a zip for any platform, without wheels
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent
PACKAGE = ROOT / "blender_viewsel"
MANIFEST = PACKAGE / "blender_manifest.toml"
WHEEL_CACHE = ROOT / "build" / "wheels"

# Blender's Python lines, each with the requirements file whose pins its compiled wheels follow.
PYTHON_LINES = {"3.11": ROOT / "requirements-py311.txt", "3.13": ROOT / "requirements.txt"}
COMPILED = ("scipy", "moderngl", "glcontext", "pillow", "numba", "llvmlite")
# NOTE: at install Blender drops the wheels for another Python or platform (bl_pkg/bl_extension_ops.py,
# _extensions_wheel_filter_for_this_system), then of the wheels left with one name extracts only the newest
# (_bpy_internal/extensions/wheel_manager.py, wheel_list_deduplicate_as_skip_set). A pure wheel passes the
# filter on both lines, so each pure package is one version that works on both: nibabel 5.5 asks for
# numpy >= 2, 5.3.3 for >= 1.22, and 5.3.3 passes the suite on numpy 2.5.5 too.
PURE_WHEELS = (
    "pynrrd==1.1.3",
    "nibabel==5.3.3",
    "typing_extensions==4.16.0",  # pynrrd; nibabel on 3.11
    "packaging==26.4",  # nibabel
    "importlib_resources==7.1.0",  # nibabel on 3.11
    "tifffile==2026.3.3",  # TIFF stacks; zarr is not shipped (numcodecs is compiled): the reader says how to install it
)
# Blender platform -> pip platform tags, oldest first so that pip prefers the most portable wheel.
PLATFORMS = {
    "linux-x64": ["manylinux2014_x86_64"] + [f"manylinux_2_{v}_x86_64" for v in range(17, 29)],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (11, 12, 13, 14)],
    "macos-x64": [f"macosx_10_{v}_x86_64" for v in (9, 13, 14, 15)] + [f"macosx_{v}_0_x86_64" for v in (11, 12, 13)],
}
# NOTE: Blender 5.0 and later have no Intel macOS build, so macos-x64 needs the 3.11 line only; moderngl and
# glcontext stopped shipping macOS x86_64 wheels after 5.12 and 3.0, numba and llvmlite after 0.62.1 and 0.45.1
# (which the compiled kernels' tests pass on too, with numpy 1.26).
PLATFORM_PYTHONS = {"macos-x64": ("3.11",)}
PLATFORM_PINS = {
    "macos-x64": {"moderngl": "5.12.0", "glcontext": "3.0.0", "numba": "0.62.1", "llvmlite": "0.45.1"},
}


def pinned_versions(requirements: Path) -> dict[str, str]:
    """``name -> version`` for each ``name==version`` line of a requirements file (names lower case)."""
    pins = {}
    for line in requirements.read_text(encoding="utf-8").splitlines():
        name, sep, version = line.split("#")[0].strip().partition("==")
        if sep:
            pins[name.split("[")[0].strip().lower()] = version.strip()
    return pins


def compiled_requirements(platform: str, python: str) -> list[str]:
    """The compiled packages for one platform and Python line, as ``name==version``."""
    pins = pinned_versions(PYTHON_LINES[python]) | PLATFORM_PINS.get(platform, {})
    return [f"{name}=={pins[name]}" for name in COMPILED]


def _wheel_name(requirement: str) -> str:
    """The file-name prefix of a requirement's wheels: ``name-version-``, the name normalised as wheels spell it."""
    name, _, version = requirement.partition("==")
    return f"{name.lower().replace('-', '_')}-{version}-"


def _cached(folder: Path, requirement: str) -> list[Path]:
    prefix = _wheel_name(requirement)
    return [path for path in folder.glob("*.whl") if path.name.lower().startswith(prefix)]


def _pip_download(requirements: list[str], folder: Path, python: str, platform_tags: list[str] | None) -> None:
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", python, "--dest", str(folder)]  # fmt: skip
    if platform_tags:
        abi = "cp" + python.replace(".", "")
        command += ["--implementation", "cp", "--abi", abi, "--abi", "abi3", "--abi", "none"]
        for tag in platform_tags:
            command += ["--platform", tag]
    subprocess.run(command + requirements, check=True)


def _fetch(requirements: list[str], folder: Path, python: str, platform_tags: list[str] | None = None) -> list[Path]:
    """The wheels for ``requirements`` from the cache in ``folder``, downloading the missing ones."""
    folder.mkdir(parents=True, exist_ok=True)
    missing = [r for r in requirements if not _cached(folder, r)]
    if missing:
        # Downloaded beside the cache and moved in whole, so that a build running at the same time never
        # takes a half-written wheel for a cached one.
        with tempfile.TemporaryDirectory(dir=folder) as download:
            _pip_download(missing, Path(download), python, platform_tags)
            for wheel in Path(download).glob("*.whl"):
                os.replace(wheel, folder / wheel.name)
    found = {r: _cached(folder, r) for r in requirements}
    absent = [r for r, wheels in found.items() if not wheels]
    if absent:
        raise SystemExit(f"build_addon: no wheel for {', '.join(absent)} ({folder.relative_to(ROOT)})")
    return [wheel for wheels in found.values() for wheel in wheels]


def download_wheels(platforms: list[str]) -> list[Path]:
    """Every wheel the zips for ``platforms`` carry: the pure ones once, the compiled ones per platform and Python."""
    wheels = _fetch(list(PURE_WHEELS), WHEEL_CACHE / "any", "3.11")
    for platform in platforms:
        for python in PLATFORM_PYTHONS.get(platform, tuple(PYTHON_LINES)):
            folder = WHEEL_CACHE / platform / ("cp" + python.replace(".", ""))
            wheels += _fetch(compiled_requirements(platform, python), folder, python, PLATFORMS[platform])
    return sorted(set(wheels), key=lambda path: path.name)


def _toml_list(values) -> str:
    return "[\n" + "".join(f'  "{v}",\n' for v in values) + "]"


def filled_manifest(text: str, wheels: list[str], platforms: list[str]) -> str:
    """The manifest with ``platforms`` and ``wheels`` set (they are commented out in the committed one)."""
    lines = [line for line in text.splitlines() if not line.startswith(("# platforms =", "# wheels ="))]
    cut = next((i for i, line in enumerate(lines) if line.startswith("[")), len(lines))
    head = lines[:cut]
    extra = [f"platforms = {_toml_list(platforms)}"] if platforms else []
    if wheels:
        extra.append(f"wheels = {_toml_list(wheels)}")
    return "\n".join(head + extra + [""] + lines[cut:]) + "\n"


def blender_ext() -> Path:
    """Blender's own extension builder (bl_pkg/cli/blender_ext.py) inside the installed bpy wheel.

    Found without importing bpy, so building touches no Blender user folder.
    """
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            found = sorted(Path(location).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
            if found:
                return found[-1]
    raise SystemExit("build_addon: Blender's extension builder ships in the bpy wheel: pip install bpy")


def _run_builder(source: Path, output_dir: Path, manifest: dict) -> list[Path]:
    """Blender's builder, one zip per platform the manifest lists (named as the builder names them)."""
    command = [
        sys.executable,
        str(blender_ext()),
        "build",
        "--source-dir",
        str(source),
        "--output-dir",
        str(output_dir),
    ]
    platforms = manifest.get("platforms", [])
    if platforms:
        command.append("--split-platforms")
    subprocess.run(command, check=True)
    stem = f"{manifest['id']}-{manifest['version']}"
    names = [f"{stem}-{p.replace('-', '_')}.zip" for p in platforms] or [f"{stem}.zip"]
    return [output_dir / name for name in names]


def build(output_dir: Path, platforms: list[str], wheels: bool = True) -> list[Path]:
    """The zips, one per platform (one zip for every platform without wheels).

    Built from a copy of the package, so that the source tree is never touched (two builds may run at once).
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="viewsel-build-") as staging:
        source = Path(staging) / PACKAGE.name
        shutil.copytree(PACKAGE, source, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "wheels"))
        names = []
        if wheels:
            (source / "wheels").mkdir()
            for wheel in download_wheels(platforms):
                shutil.copy2(wheel, source / "wheels" / wheel.name)
                names.append(f"./wheels/{wheel.name}")
        text = filled_manifest(MANIFEST.read_text(encoding="utf-8"), names, platforms if wheels else [])
        (source / MANIFEST.name).write_text(text, encoding="utf-8")
        return _run_builder(source, output_dir, tomllib.loads(text))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", default=str(ROOT / "dist"), help="where the zips go (default dist/)")
    parser.add_argument("--platforms", default=",".join(PLATFORMS), help=f"comma-separated: {', '.join(PLATFORMS)}")
    parser.add_argument("--no-wheels", action="store_true", help="bundle no wheels (nothing is downloaded)")
    args = parser.parse_args(argv)
    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        parser.error(f"unknown platform(s) {', '.join(unknown)}; choose from {', '.join(PLATFORMS)}")
    os.environ.setdefault("PIP_DISABLE_PIP_VERSION_CHECK", "1")
    for path in build(Path(args.output_dir), platforms, wheels=not args.no_wheels):
        print(f"built {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
