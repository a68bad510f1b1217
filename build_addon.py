# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the installable extension zips (``make addon``): one per platform and Python line, for Blender 4.5 LTS to 5.3.

Each zip carries the wheels Blender does not ship (numpy is Blender's own) for one of Blender's Python
lines: ``-py311`` for Blender 4.5 LTS and 5.0 (its manifest's ``blender_version_max`` is 5.1.0), ``-py313``
for 5.1 and later (``blender_version_min`` 5.1.0), so that Blender refuses the zip of the other line. A
zip carries nothing its Blender cannot load: no wheels for another Python, no pure wheel that only the
other Python needs. Downloads are cached in build/wheels; the zips are built from a copy of the package,
with the manifest's ``platforms``, ``wheels`` and Blender versions filled in.

    python build_addon.py                          # dist/blender_viewsel-0.1.0-<platform>-py3XX.zip, each of them
    python build_addon.py --platforms linux-x64    # one platform, both lines
    python build_addon.py --lines 3.13             # one line, every platform it has
    python build_addon.py --no-wheels              # no downloads: one zip for any platform and line, without wheels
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

# Blender's Python lines, each with the requirements file whose pins its wheels follow.
PYTHON_LINES = {"3.11": ROOT / "requirements-py311.txt", "3.13": ROOT / "requirements.txt"}
# The Blender versions each line's zip is for (a maximum is the first version it is not for).
BLENDER_VERSIONS = {
    "3.11": {"blender_version_min": "4.5.0", "blender_version_max": "5.1.0"},  # 4.5 LTS, 5.0
    "3.13": {"blender_version_min": "5.1.0"},  # 5.1, 5.2 LTS, 5.3 and later
}
COMPILED = ("scipy", "moderngl", "glcontext", "pillow", "numba", "llvmlite")
# The pure packages, each at its line's pin, on the lines that load it (nibabel 5.5 on 3.13 asks for numpy >= 2,
# 5.3.3 on 3.11 for >= 1.22).
PURE = {
    "pynrrd": tuple(PYTHON_LINES),
    "nibabel": tuple(PYTHON_LINES),
    "typing_extensions": tuple(PYTHON_LINES),  # pynrrd; nibabel before Python 3.13
    "packaging": tuple(PYTHON_LINES),  # nibabel
    "importlib_resources": ("3.11",),  # nibabel before Python 3.12
    "tifffile": tuple(PYTHON_LINES),  # TIFF stacks; not zarr, whose numcodecs is compiled: its reader says what to run
}
# Blender platform -> pip platform tags, oldest first so that pip prefers the most portable wheel.
PLATFORMS = {
    "linux-x64": ["manylinux2014_x86_64"] + [f"manylinux_2_{v}_x86_64" for v in range(17, 29)],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (11, 12, 13, 14)],
    "macos-x64": [f"macosx_10_{v}_x86_64" for v in (9, 13, 14, 15)] + [f"macosx_{v}_0_x86_64" for v in (11, 12, 13)],
}
# NOTE: Blender 5.0 and later have no Intel macOS build, so macos-x64 needs the 3.11 line only; numba and
# llvmlite stopped shipping macOS x86_64 wheels after 0.62.1 and 0.45.1 (which the compiled kernels' tests pass
# on too, with numpy 1.26).
PLATFORM_PYTHONS = {"macos-x64": ("3.11",)}
PLATFORM_PINS = {"macos-x64": {"numba": "0.62.1", "llvmlite": "0.45.1"}}
# NOTE: the moderngl backend asks for GL 4.3, and macOS stops at 4.1: there it can never start (Blender's own
# gpu backend runs on Metal).
PLATFORM_WITHOUT = {"macos-arm64": ("moderngl", "glcontext"), "macos-x64": ("moderngl", "glcontext")}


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
    return [f"{name}=={pins[name]}" for name in COMPILED if name not in PLATFORM_WITHOUT.get(platform, ())]


def pure_requirements(python: str) -> list[str]:
    """The pure packages one Python line loads, as ``name==version`` (its requirements file's pins)."""
    pins = pinned_versions(PYTHON_LINES[python])
    return [f"{name}=={pins[name.lower()]}" for name, lines in PURE.items() if python in lines]


def line_platforms(python: str, platforms: list[str]) -> list[str]:
    """Those of ``platforms`` that have a Blender on the Python line ``python``."""
    return [p for p in platforms if python in PLATFORM_PYTHONS.get(p, tuple(PYTHON_LINES))]


def line_tag(python: str) -> str:
    """``py311`` for Python 3.11: the end of a line's zip names."""
    return "py" + python.replace(".", "")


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


def download_wheels(platforms: list[str], python: str) -> list[Path]:
    """Every wheel the zips of one Python line for ``platforms`` carry: the pure ones once, the compiled ones
    per platform."""
    wheels = _fetch(pure_requirements(python), WHEEL_CACHE / "any", python)
    for platform in platforms:
        folder = WHEEL_CACHE / platform / ("cp" + python.replace(".", ""))
        wheels += _fetch(compiled_requirements(platform, python), folder, python, PLATFORMS[platform])
    return sorted(set(wheels), key=lambda path: path.name)


def _toml_list(values) -> str:
    return "[\n" + "".join(f'  "{v}",\n' for v in values) + "]"


def filled_manifest(text: str, wheels: list[str], platforms: list[str], versions: dict | None = None) -> str:
    """The manifest with ``platforms`` and ``wheels`` set (they are commented out in the committed one), and the
    Blender versions ``versions`` (``blender_version_min``/``_max``) in place of its own."""
    versions = versions or {}
    given = tuple(f"{key} =" for key in versions)
    lines = [line for line in text.splitlines() if not line.startswith(("# platforms =", "# wheels =", *given))]
    cut = next((i for i, line in enumerate(lines) if line.startswith("[")), len(lines))
    head = lines[:cut]
    extra = [f'{key} = "{value}"' for key, value in versions.items()]
    if platforms:
        extra.append(f"platforms = {_toml_list(platforms)}")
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
    """Blender's builder, one zip per platform the manifest lists (named as the builder names them: the
    platform with an underscore, ``linux_x64``)."""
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


def build(output_dir: Path, platforms: list[str], wheels: bool = True, lines: list[str] | None = None) -> list[Path]:
    """The zips: one per platform and Python line of ``lines`` (default: both), or without wheels one zip for
    every platform and line.

    Built from a copy of the package, so that the source tree is never touched (two builds may run at once).
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    if not wheels:
        return _build_zips(output_dir, [], [], {})
    built = []
    for python in lines or list(PYTHON_LINES):
        if line_platforms(python, platforms):
            built += _build_line(output_dir, platforms, python)
    return built


def _build_line(output_dir: Path, platforms: list[str], python: str) -> list[Path]:
    """One Python line's zips, one per platform that has a Blender on it: ``...-<platform>-py3XX.zip``."""
    platforms = line_platforms(python, platforms)
    wheels = download_wheels(platforms, python)
    with tempfile.TemporaryDirectory(prefix="viewsel-line-", dir=output_dir) as staging:
        zips = _build_zips(Path(staging), wheels, platforms, BLENDER_VERSIONS[python])
        named = [output_dir / f"{path.stem}-{line_tag(python)}.zip" for path in zips]
        for path, name in zip(zips, named, strict=True):
            os.replace(path, name)
    return named


def _build_zips(output_dir: Path, wheels: list[Path], platforms: list[str], versions: dict) -> list[Path]:
    """Blender's builder on a copy of the package that carries ``wheels``, its manifest filled in."""
    with tempfile.TemporaryDirectory(prefix="viewsel-build-") as staging:
        source = Path(staging) / PACKAGE.name
        shutil.copytree(PACKAGE, source, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "wheels"))
        if wheels:
            (source / "wheels").mkdir()
        for wheel in wheels:
            shutil.copy2(wheel, source / "wheels" / wheel.name)
        names = [f"./wheels/{wheel.name}" for wheel in wheels]
        text = filled_manifest(MANIFEST.read_text(encoding="utf-8"), names, platforms, versions)
        (source / MANIFEST.name).write_text(text, encoding="utf-8")
        return _run_builder(source, output_dir, tomllib.loads(text))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", default=str(ROOT / "dist"), help="where the zips go (default dist/)")
    parser.add_argument("--platforms", default=",".join(PLATFORMS), help=f"comma-separated: {', '.join(PLATFORMS)}")
    parser.add_argument("--lines", default=",".join(PYTHON_LINES), help="comma-separated Python lines: 3.11, 3.13")
    parser.add_argument("--no-wheels", action="store_true", help="bundle no wheels (nothing is downloaded)")
    args = parser.parse_args(argv)
    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        parser.error(f"unknown platform(s) {', '.join(unknown)}; choose from {', '.join(PLATFORMS)}")
    lines = [line.strip() for line in args.lines.split(",") if line.strip()]
    if set(lines) - set(PYTHON_LINES):
        parser.error(f"unknown Python line(s) in {args.lines!r}; choose from {', '.join(PYTHON_LINES)}")
    os.environ.setdefault("PIP_DISABLE_PIP_VERSION_CHECK", "1")
    for path in build(Path(args.output_dir), platforms, wheels=not args.no_wheels, lines=lines):
        print(f"built {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
