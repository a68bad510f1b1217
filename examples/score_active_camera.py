# SPDX-License-Identifier: GPL-3.0-or-later
"""Score what the active camera of a .blend sees of its scored volume, and say how it ranks among the views.

    blender --background scene.blend --python examples/score_active_camera.py [-- --camera NAME]
    python examples/score_active_camera.py scene.blend [--camera NAME]      (the bpy module: pip install bpy)

The .blend is one the add-on evaluated (Evaluate Views, or ``evaluate --blend``): its stored result is what
the camera is ranked against. Prints one line as the Explore panel says it, then the rank; exits 2 when there
is nothing to score.
"""

import argparse
import sys
from pathlib import Path

import bpy

try:  # the extension installed in Blender (Install from Disk puts it in the user_default repository)
    from bl_ext.user_default.blender_viewsel import api
except ImportError:  # a checkout, with Blender or the bpy module: the package beside this folder
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from blender_viewsel import api


def parse(argv):
    parser = argparse.ArgumentParser(prog="score_active_camera", description=__doc__.split("\n")[0])
    parser.add_argument("blend", nargs="?", help="the .blend to open (none: the one Blender opened)")
    parser.add_argument(
        "--camera", help="score this camera object instead of the scene's camera ('View 02': that rank's camera)"
    )
    return parser.parse_args(argv)


def main(argv) -> int:
    args = parse(argv)
    if args.blend:
        bpy.ops.wm.open_mainfile(filepath=args.blend)
    camera = None
    if args.camera:
        # "View 02" names the rank's camera whatever entropy its full name carries ("View 02 H 17.642").
        named = [o for o in bpy.data.objects if o.name == args.camera or o.name.startswith(f"{args.camera} H ")]
        if len(named) != 1:
            raise api.ViewselError(f"no object {args.camera!r} in {bpy.data.filepath or 'this file'}")
        camera = named[0]
    scored = api.score_camera(camera)
    print(scored.text)
    compared = scored.comparison
    if compared is not None:
        print(f"rank {compared.rank} of {compared.views + 1}: better than {100 * compared.better_than:.0f}% of the "
              f"sampled views; nearest sample {compared.nearest} ({compared.angle:.1f} degrees away)")  # fmt: skip
    return 0


if __name__ == "__main__":
    api.run_script(main)
