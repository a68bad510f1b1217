# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch a folder of volumes: score each, and save one .blend per volume with a camera per region and stills.

    blender --background --python examples/batch_to_blends.py -- VOLUMES/ OUT/ [--tf SPEC] [--width 960]
    python examples/batch_to_blends.py VOLUMES/ OUT/ ...        (the bpy module: pip install bpy)

OUT/ gets NAME.blend, NAME/stills/view_NN.png and NAME/contact_sheet.png per volume, and results/ with a
result JSON per volume and summary.tsv. A volume that cannot be read is told and skipped; the exit code is
then 2. Blender runs the script to its end before it exits: the work is synchronous.
"""

import argparse
import sys
from pathlib import Path

try:  # the extension installed in Blender (Install from Disk puts it in the user_default repository)
    from bl_ext.user_default.blender_viewsel import api
except ImportError:  # a checkout, with Blender or the bpy module: the package beside this folder
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from blender_viewsel import api


def parse(argv):
    parser = argparse.ArgumentParser(prog="batch_to_blends", description=__doc__.split("\n")[0])
    parser.add_argument("folder", help="a folder of volume files (.nrrd .nii .npy .vdb .raw .nc)")
    parser.add_argument("out", help="where the .blend files, stills and results go")
    parser.add_argument("--tf", default="ramp", help="transfer function: V:A,V:A,... over [0, 1], or a preset")
    parser.add_argument("--views", type=int, help="about this many views (default: the add-on's sphere)")
    parser.add_argument("--regions", type=int, help="view regions, a camera each (default 5)")
    parser.add_argument("--width", type=int, default=960, help="still width in pixels")
    parser.add_argument("--samples", type=int, default=32, help="render samples per still")
    parser.add_argument("--backend", default="auto", help="auto, blender, moderngl or numpy")
    return parser.parse_args(argv)


def main(argv) -> int:
    args = parse(argv)
    out = Path(args.out)
    stills = api.StillsOptions(resolution=args.width, samples=args.samples)
    entries = api.evaluate_batch(
        args.folder,
        out / "results",
        args.tf,
        views=args.views,
        settings=api.Settings(partitions=args.regions),
        backend=args.backend,
        log=print,
    )
    for entry in entries:
        if entry.result is None:
            print(f"skipped: {entry.error}")
            continue
        name = Path(entry.source).name.split(".")[0]
        built = api.build_scene(entry.result, entry.source, blend=out / f"{name}.blend",
                                render=out / name / "stills", stills=stills)  # fmt: skip
        print(f"{name}: {len(built.cameras)} cameras, {len(built.stills)} stills, {built.blend}")
    return 0 if all(entry.result is not None for entry in entries) else 2


if __name__ == "__main__":
    api.run_script(main)
