# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering a still from each viewpoint camera, and the contact sheet of them."""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ..core import drawing
from ..core.errors import ViewselError
from . import cameras
from .material import use_nodes


def engine_id(name: str) -> str:
    """The render engine's identifier in this Blender (EEVEE is BLENDER_EEVEE_NEXT on 4.x, BLENDER_EEVEE on 5.0)."""
    name = (name or "CYCLES").upper()
    if name == "CYCLES":
        return name
    known = {e.identifier for e in bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items}
    for candidate in ("BLENDER_EEVEE_NEXT", "BLENDER_EEVEE"):
        if candidate in known:
            return candidate
    raise ViewselError(f"no EEVEE render engine in this Blender (engines: {', '.join(sorted(known))})")


def ensure_world(scene) -> None:
    """A dim world, so scattering shows a little; the material's emission does the rest."""
    if scene.world is None:
        world = bpy.data.worlds.new("ViewSel World")
        use_nodes(world)
        background = world.node_tree.nodes.get("Background")
        if background is not None:
            background.inputs["Color"].default_value = (0.02, 0.02, 0.025, 1.0)
            background.inputs["Strength"].default_value = 1.0
        scene.world = world


def _read_png(path: str) -> np.ndarray:
    image = bpy.data.images.load(path, check_existing=False)
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    # Blender's pixels start at the bottom row.
    return pixels.reshape(height, width, 4)[::-1]


def render_stills(scene, folder, resolution: int = 256, samples: int = 16, engine: str = "CYCLES", log=print):
    """Render each viewpoint camera to ``folder``/view_NN.png; returns [(path, camera)], best first.

    The scene's camera, engine, size, output path, engine settings (samples, device, denoising) and
    world are put back afterwards.
    """
    shots = cameras.viewpoint_cameras(scene)
    if not shots:
        raise ViewselError("no viewpoint cameras: run Create Cameras first")
    folder = Path(bpy.path.abspath(os.fspath(folder)))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ViewselError(f"cannot make the stills folder ({error.strerror})", folder) from None
    render = scene.render
    saved = dict(
        camera=scene.camera, engine=render.engine, x=render.resolution_x, y=render.resolution_y,
        percentage=render.resolution_percentage, filepath=render.filepath,
        file_format=render.image_settings.file_format, persistent=render.use_persistent_data,
    )  # fmt: skip
    engine = engine_id(engine)
    world = scene.world
    ensure_world(scene)
    # Engine settings changed below, put back afterwards: (settings struct, property, value before).
    changed: list[tuple[object, str, object]] = []

    def change(struct, name: str, value) -> None:
        changed.append((struct, name, getattr(struct, name)))
        setattr(struct, name, value)

    written = []
    try:
        render.engine = engine
        render.resolution_x = render.resolution_y = resolution
        render.resolution_percentage = 100
        render.image_settings.file_format = "PNG"
        # NOTE: Cycles spends seconds setting up a volume scene; persistent data does that once, not per camera.
        render.use_persistent_data = True
        if engine == "CYCLES":
            change(scene.cycles, "samples", samples)
            change(scene.cycles, "device", "CPU")
            change(scene.cycles, "use_denoising", False)  # tiny sample counts; OIDN is not everywhere
            if hasattr(scene.cycles, "volume_biased"):
                # WORKAROUND: 5.0's unbiased volumes build a majorant grid for every camera, seconds each
                # on a CPU; ray marching (4.5's only method) renders the same picture in a fraction of that.
                change(scene.cycles, "volume_biased", True)
        elif hasattr(scene, "eevee"):
            change(scene.eevee, "taa_render_samples", samples)
        for cam in shots:
            path = folder / f"view_{cam[cameras.PROP_RANK]:02d}.png"
            scene.camera = cam
            render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            if not path.is_file():
                raise ViewselError("the render wrote no image", path)
            written.append((str(path), cam))
            log(f"wrote {path}")
    finally:
        scene.camera = saved["camera"]
        render.engine = saved["engine"]
        render.resolution_x, render.resolution_y = saved["x"], saved["y"]
        render.resolution_percentage = saved["percentage"]
        render.filepath = saved["filepath"]
        render.image_settings.file_format = saved["file_format"]
        render.use_persistent_data = saved["persistent"]
        for struct, name, value in reversed(changed):
            setattr(struct, name, value)
        if scene.world is not world:  # the dim world made for the stills goes with them
            made, scene.world = scene.world, world
            if made is not None and made.users == 0:
                bpy.data.worlds.remove(made)
    return written


def still_label(cam) -> str:
    return f"#{cam[cameras.PROP_RANK]} H={cam[cameras.PROP_ENTROPY]:.3f}"


def write_contact_sheet(stills, path) -> Path:
    """``stills`` as returned by render_stills; each labelled with its rank and entropy."""
    images = [_read_png(p) for p, _ in stills]
    labels = [still_label(cam) for _, cam in stills]
    return drawing.write_png(path, drawing.contact_sheet(images, labels))
