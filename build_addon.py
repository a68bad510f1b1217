# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the installable extension zip (``make addon``).

Downloads the wheels the add-on needs that Blender does not ship (numpy is left out: Blender has
it) for each platform, fills the manifest's ``wheels`` and ``platforms``, builds the zip with
Blender's own extension builder, and puts the committed manifest back as it was.

    python build_addon.py                       # all four platforms, one zip in dist/
    python build_addon.py --split-platforms     # one zip per platform
    python build_addon.py --no-wheels           # no downloads (for tests; needs the packages installed)
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent
PACKAGE = ROOT / "blender_viewsel"
MANIFEST = PACKAGE / "blender_manifest.toml"
WHEEL_CACHE = ROOT / "build" / "wheels"
PYTHON_VERSION = "3.11"  # Blender 4.5 LTS to 5.0 all run CPython 3.11

# Pinned to what the tests run; numpy is Blender's own (1.26 on 4.5 and 5.0).
PLATFORM_WHEELS = ("scipy==1.17.1", "moderngl==5.13.0", "glcontext==3.1.0")
PURE_WHEELS = (
    "pynrrd==1.1.3",
    "nibabel==5.3.3",
    "typing_extensions==4.16.0",
    "packaging==26.4",
    "importlib_resources==7.1.0",
)
# NOTE: moderngl and glcontext stopped shipping macOS x86_64 wheels after 5.12 and 3.0.
PLATFORM_PINS = {"macos-x64": {"moderngl": "moderngl==5.12.0", "glcontext": "glcontext==3.0.0"}}
# Blender platform -> pip platform tags (pip needs each tag it may accept spelled out).
PLATFORMS = {
    "linux-x64": ["manylinux2014_x86_64", "manylinux_2_17_x86_64", "manylinux_2_28_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (11, 12, 13, 14)],
    "macos-x64": [f"macosx_10_{v}_x86_64" for v in (9, 13, 14, 15)]
    + [f"macosx_{v}_0_x86_64" for v in (11, 12, 13, 14)],
}


def _pip_download(requirements, folder: Path, platform_tags=None) -> None:
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", PYTHON_VERSION, "--dest", str(folder)]  # fmt: skip
    if platform_tags:
        command += ["--implementation", "cp", "--abi", "cp311", "--abi", "abi3", "--abi", "none"]
        for tag in platform_tags:
            command += ["--platform", tag]
    subprocess.run(command + list(requirements), check=True)


def download_wheels(platforms: list[str]) -> list[Path]:
    """Wheels for ``platforms`` (cached in build/wheels), pure ones once."""
    wheels: set[Path] = set()
    pure = WHEEL_CACHE / "any"
    pure.mkdir(parents=True, exist_ok=True)
    _pip_download(PURE_WHEELS, pure)
    wheels.update(pure.glob("*.whl"))
    for platform in platforms:
        folder = WHEEL_CACHE / platform
        folder.mkdir(parents=True, exist_ok=True)
        pins = PLATFORM_PINS.get(platform, {})
        requirements = [pins.get(r.split("==")[0], r) for r in PLATFORM_WHEELS]
        _pip_download(requirements, folder, PLATFORMS[platform])
        found = sorted(folder.glob("*.whl"))
        names = {p.name.split("-")[0].lower() for p in found}
        missing = [r for r in PLATFORM_WHEELS if r.split("==")[0].lower() not in names]
        if missing:
            raise SystemExit(f"build_addon: no {platform} wheel for {', '.join(missing)}")
        wheels.update(found)
    return sorted(wheels, key=lambda p: p.name)


def _toml_list(values) -> str:
    return "[\n" + "".join(f'  "{v}",\n' for v in values) + "]"


def filled_manifest(text: str, wheels: list[str], platforms: list[str]) -> str:
    """The manifest with ``platforms`` and ``wheels`` set (they are commented out in the committed one)."""
    lines = [line for line in text.splitlines() if not line.startswith(("# platforms =", "# wheels ="))]
    cut = next((i for i, line in enumerate(lines) if line.startswith("[")), len(lines))
    head = lines[:cut]
    extra = [f"platforms = {_toml_list(platforms)}"]
    if wheels:
        extra.append(f"wheels = {_toml_list(wheels)}")
    return "\n".join(head + extra + [""] + lines[cut:]) + "\n"


def manifest_version(text: str) -> str:
    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "version":
            return value.strip().strip('"')
    raise SystemExit("build_addon: the manifest has no version")


def _blender_ext() -> Path | None:
    """Blender's own extension builder (bl_pkg/cli/blender_ext.py), from the bpy module."""
    try:
        import bpy  # noqa: F401 - only to find its scripts

        scripts = Path(bpy.utils.system_resource("SCRIPTS"))
    except Exception:  # noqa: BLE001 - no bpy: fall back to a plain zip
        candidates = glob.glob(str(Path(sys.prefix) / "lib" / "python3*" / "site-packages" / "bpy" / "*" / "scripts"))
        if not candidates:
            return None
        scripts = Path(candidates[0])
    tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    return tool if tool.is_file() else None


def _plain_zip(output: Path) -> list[Path]:
    """A zip of the package, as Blender's builder makes it (used when that builder is not installed)."""
    with zipfile.ZipFile(output, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(PACKAGE.rglob("*")):
            relative = path.relative_to(PACKAGE)
            if path.is_dir() or "__pycache__" in relative.parts or path.suffix == ".pyc":
                continue
            archive.write(path, relative.as_posix())
    return [output]


def build(output_dir: Path, platforms: list[str], wheels: bool = True, split: bool = False) -> list[Path]:
    output_dir.mkdir(parents=True, exist_ok=True)
    original = MANIFEST.read_bytes()
    text = original.decode("utf-8")
    version = manifest_version(text)
    wheel_dir = PACKAGE / "wheels"
    if wheel_dir.exists():
        shutil.rmtree(wheel_dir)
    try:
        names = []
        if wheels:
            wheel_dir.mkdir()
            for wheel in download_wheels(platforms):
                shutil.copy2(wheel, wheel_dir / wheel.name)
                names.append(f"./wheels/{wheel.name}")
        MANIFEST.write_text(filled_manifest(text, names, platforms), encoding="utf-8")
        tool = _blender_ext()
        if tool is None:
            print("build_addon: Blender's extension builder is not here (pip install bpy); writing a plain zip")
            return _plain_zip(output_dir / f"blender_viewsel-{version}.zip")
        before = set(output_dir.glob("*.zip"))
        command = [sys.executable, str(tool), "build", "--source-dir", str(PACKAGE), "--output-dir", str(output_dir)]
        if split:
            command.append("--split-platforms")
        subprocess.run(command, check=True)
        built = sorted(set(output_dir.glob("*.zip")) - before) or sorted(output_dir.glob(f"*{version}*.zip"))
        return built
    finally:
        # Put the committed manifest back byte for byte, and leave no wheels in the source tree.
        MANIFEST.write_bytes(original)
        if wheel_dir.exists():
            shutil.rmtree(wheel_dir)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output-dir", default=str(ROOT / "dist"), help="where the zip goes (default dist/)")
    parser.add_argument("--platforms", default=",".join(PLATFORMS), help=f"comma-separated: {', '.join(PLATFORMS)}")
    parser.add_argument("--no-wheels", action="store_true", help="bundle no wheels (nothing is downloaded)")
    parser.add_argument("--split-platforms", action="store_true", help="one zip per platform")
    args = parser.parse_args(argv)
    platforms = [p.strip() for p in args.platforms.split(",") if p.strip()]
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        parser.error(f"unknown platform(s) {', '.join(unknown)}; choose from {', '.join(PLATFORMS)}")
    os.environ.setdefault("PIP_DISABLE_PIP_VERSION_CHECK", "1")
    for path in build(Path(args.output_dir), platforms, wheels=not args.no_wheels, split=args.split_platforms):
        print(f"built {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
