# SPDX-License-Identifier: GPL-3.0-or-later
"""The scene half of ``evaluate --blend/--render/--map``: a fresh scene built from a scored volume.

Works in ``blender -b --command viewsel`` and with the bpy module from plain Python.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import bpy

from ..core.errors import ViewselError


def _addon_registered() -> bool:
    return hasattr(bpy.types.Scene, "viewsel")


def build_scene(args, result, log=print) -> None:
    """Import the volume into a fresh scene, material from ``args.tf``, cameras, map, stills, save."""
    from .. import register, unregister

    registered_here = not _addon_registered()
    if registered_here:
        register()  # for Scene.viewsel: the saved .blend keeps the results for the sidebar
    try:
        _build(args, result, log)
    finally:
        if registered_here:
            unregister()


def _info(log, message: str) -> None:
    log(message, file=sys.stderr)


def _build(args, result, log) -> None:
    from ..core.transfer_function import parse_transfer_function
    from . import camera_path, cameras, evaluation, material, sphere_map, stills, volume

    # NOTE: read_homefile, not read_factory_settings: factory settings would also reset the
    # preferences and so disable this add-on when it runs inside Blender.
    bpy.ops.wm.read_homefile(use_empty=True)
    context = bpy.context
    scene = context.scene
    scene.render.resolution_x = scene.render.resolution_y = args.resolution
    blend = Path(args.blend).expanduser().resolve() if args.blend else None
    if blend is not None:
        blend.parent.mkdir(parents=True, exist_ok=True)
        # Saved first so that the converted .vdb goes beside it, with a relative path.
        _save(blend)
    series = result.series is not None
    if series:
        source = args.volume if len(args.volume) > 1 else args.volume[0]
        obj, steps = volume.import_series(context, source, args.grid)
        _info(log, f"imported {obj.name}, a sequence of {len(steps)} steps ({obj.data.filepath})")
    else:
        read_options = dict(step=args.step, shape=args.shape, dtype=args.dtype, nan_as_zero=args.nan_as_zero)
        obj = volume.import_volume(context, args.volume[0], grid=args.grid, **read_options)
        _info(log, f"imported {obj.name} ({obj.data.filepath})")

    tf = parse_transfer_function(args.tf)
    ramp, map_range = material.find_nodes(obj)
    material.fill_ramp(ramp, tf.points)
    lo, hi = result.settings.get("tf_range") or obj[volume.PROP_RANGE]
    map_range.inputs["From Min"].default_value, map_range.inputs["From Max"].default_value = lo, hi

    evaluation.store_result(scene, obj, result)
    shots = cameras.create_cameras(scene, obj, result)
    _info(log, f"made {len(shots)} cameras in '{cameras.COLLECTION}'")
    if series:
        _, camera = camera_path.create_camera_path(result, obj, scene)
        _info(log, f"keyed {camera.name} along the path, frames {scene.frame_start}-{scene.frame_end}")
    sphere_map.create_map(scene, obj, result, "entropy")
    if args.map:
        sphere_map.write_png(result, args.map)
        _info(log, f"wrote {args.map}")
    if args.render:
        written = stills.render_stills(
            scene, os.path.abspath(args.render), args.resolution, args.samples, args.engine,
            log=lambda m: _info(log, m),
        )  # fmt: skip
        sheet = Path(os.path.abspath(args.render)).parent / "contact_sheet.png"
        stills.write_contact_sheet(written, sheet)
        _info(log, f"wrote {sheet}")
    if blend is not None:
        _save(blend)
        _info(log, f"wrote {blend}")


def _save(path: Path) -> None:
    paths = bpy.context.preferences.filepaths
    versions = paths.save_version
    paths.save_version = 0  # the file is saved twice (first to place the .vdb): no .blend1 beside it
    try:
        result = bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    except RuntimeError as error:
        raise ViewselError(f"cannot save the .blend ({str(error).strip().splitlines()[-1]})", path) from None
    finally:
        paths.save_version = versions
    if "FINISHED" not in result:
        raise ViewselError("cannot save the .blend", path)
