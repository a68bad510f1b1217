# SPDX-License-Identifier: GPL-3.0-or-later
"""Score a time series, key the camera path that keeps its changes in view, and render the path to frames.

    blender --background --python examples/render_series.py -- SERIES... OUT/ [--grid T] [--width 640] [--video]
    python examples/render_series.py SERIES... OUT/ ...        (the bpy module: pip install bpy)

SERIES is the step files in order, one folder of them, a numbered file (its siblings come along), a 4D
NIfTI or .npy file, or a NetCDF file. OUT/ gets series.json, series.blend (the volume sequence and the keyed
path camera) and frames/frame_NNNN.png, one per scene frame of the path (or path.mp4 with --video).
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
    parser = argparse.ArgumentParser(prog="render_series", description=__doc__.split("\n")[0])
    parser.add_argument("series", nargs="+", help="the series: step files, a folder, a 4D or NetCDF file")
    parser.add_argument("out", help="where series.json, series.blend and the frames go")
    parser.add_argument("--tf", default="ramp", help="transfer function: V:A,V:A,... over [0, 1], or a preset")
    parser.add_argument("--grid", help="the variable of a NetCDF file, or the grid of .vdb files (e.g. T)")
    parser.add_argument("--views", type=int, help="about this many views (default: the add-on's sphere)")
    parser.add_argument("--width", type=int, default=640, help="frame width in pixels")
    parser.add_argument("--samples", type=int, default=16, help="render samples per frame")
    parser.add_argument("--video", action="store_true", help="an H.264 video path.mp4 instead of PNG frames")
    parser.add_argument("--backend", default="auto", help="auto, blender, moderngl or numpy")
    return parser.parse_args(argv)


def main(argv) -> int:
    args = parse(argv)
    out = Path(args.out)
    reading = api.ReadingOptions(grid=args.grid)
    result = api.evaluate_series(
        args.series, args.tf, views=args.views, reading=reading, backend=args.backend, log=print
    )
    result.write(out / "series.json")
    steps = result.series.steps
    print(f"{len(steps)} steps; the path visits {len({p.view for p in result.series.path})} views")
    stills = api.StillsOptions(resolution=args.width, samples=args.samples)
    built = api.build_scene(result, args.series, reading=reading, blend=out / "series.blend", stills=stills)
    target = out / "path.mp4" if args.video else f"{out / 'frames'}/"
    written = api.render_animation(built.path_camera, target, stills=stills)
    print(f"keyed {built.path_camera.name} and rendered it to {written}")
    return 0


if __name__ == "__main__":
    api.run_script(main)
