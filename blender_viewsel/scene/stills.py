# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering a still from each viewpoint camera, the contact sheet of them, and the render set-up they share
with the tour's frames (``render_setup``): presentation quality, every setting put back afterwards."""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from pathlib import Path

import bpy

from ..core import drawing
from ..core.cancel import deferred
from ..core.errors import ViewselError
from ..core.settings import StillsOptions
from . import cameras, looks, render_log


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


def has_denoiser() -> bool:
    """Whether this Blender's Cycles was built with OpenImageDenoise (the CPU denoiser)."""
    try:
        import _cycles
    except ImportError:
        return False
    return bool(getattr(_cycles, "with_openimagedenoise", False))


def make_folder(folder, what: str = "stills folder") -> Path:
    """``folder`` (a Blender path) as an absolute folder that exists and takes files, or a clear error."""
    folder = Path(bpy.path.abspath(os.fspath(folder)))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ViewselError(f"cannot make the {what} ({error.strerror})", folder) from None
    try:  # NOTE: a file made and removed, not os.access: that says yes to root on a folder that refuses files
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise ViewselError(f"cannot write into the {what} ({error.strerror})", folder) from None
    return folder


def _scored_volume_object(scene):
    """The volume the scene's result scored (for lights when nothing lights the scene), or None."""
    props = getattr(scene, "viewsel", None)
    obj = getattr(props, "result_object", None)
    if obj is not None and scene.objects.get(obj.name) is not None:
        return obj
    return next((o for o in scene.objects if o.type == "VOLUME"), None)


def render_stills(scene, folder, options: StillsOptions | None = None, log=print):
    """Render each viewpoint camera to ``folder``/view_NN.png; returns [(path, camera)], best first.

    Checked before anything changes: there are cameras, the options are good, the folder takes files.
    Every render setting the stills change is put back afterwards (``render_setup``), and so is each
    camera's lens where the stills' aspect differs from the scene's (the stills keep the narrower
    field of view the camera was framed for).
    """
    options = options or StillsOptions()
    options.check_values()
    shots = _ranked_cameras(scene, options.render_views) if options.render_views else cameras.viewpoint_cameras(scene)
    if not shots:
        raise ViewselError("no viewpoint cameras: run Create Cameras first")
    folder = make_folder(folder)
    framed_for = {cam.name: cameras.field_of_view(cam.data, scene) for cam in shots}
    written = []
    progress = render_log.Progress(len(shots), options.faster(), log)
    width, height = options.size()
    with render_setup(scene, options, log) as change, looks.following(scene):
        for k, cam in enumerate(shots, 1):
            keep_field_of_view(change, cam, framed_for[cam.name], scene)
            path = folder / still_name(cam)
            scene.camera = cam
            looks.follow(scene, cam)
            scene.render.filepath = str(path)
            log(f"rendering {path.name} ({k} of {len(shots)}: {width} x {height}, {options.sample_count()} samples)")
            # Ctrl-C: this still is finished, then the run cancels
            with deferred(), render_log.rendering(progress, path.name, options.blender_output):
                bpy.ops.render.render(write_still=True)
            if not path.is_file():
                raise ViewselError("the render wrote no image", path)
            if options.background_colour() is not None:
                drawing.lay_on_colour(path, options.background_colour())
            written.append((str(path), cam))
            log(f"wrote {path}")
    return written


def _ranked_cameras(scene, spec: str) -> list:
    """The cameras of ``--render-views``, at views of the scene's stored result (``cameras.create_ranked_cameras``)."""
    from .stored import result_object, stored_result

    result = stored_result(scene)
    return cameras.create_ranked_cameras(scene, result_object(scene), result, spec)


def still_name(cam) -> str:
    """A still's file name: view_NN.png by the region's rank, rank_NNN.png for a view of ``--render-views``."""
    if cameras.PROP_VIEW_RANK in cam.keys():
        return f"rank_{cam[cameras.PROP_VIEW_RANK]:03d}.png"
    return f"view_{cam[cameras.PROP_RANK]:02d}.png"


def render_stills_with_sheet(scene, folder, options: StillsOptions | None = None, sheet=None, log=print):
    """``render_stills``, then their contact sheet at ``sheet`` (None: contact_sheet.png in ``folder``), labelled
    with the scene's stored result when it has one. Returns ([(path, camera)], the sheet's path)."""
    from .stored import stored_result

    options = options or StillsOptions()
    written = render_stills(scene, folder, options, log)
    try:
        result = stored_result(scene)
    except ViewselError:  # cameras of an older result: rank and entropy only
        result = None
    sheet = Path(folder) / "contact_sheet.png" if sheet is None else Path(sheet)
    return written, write_contact_sheet(written, sheet, result, options.sheet_map)


def keep_field_of_view(change, cam, fov: float, scene) -> None:
    """Zoom a perspective camera so that its narrower field of view is ``fov`` at the scene's aspect now."""
    data = cam.data
    now = cameras.field_of_view(data, scene)
    if data.type == "PERSP" and abs(now - fov) > 1e-6:
        change(data, "lens", data.lens * math.tan(0.5 * now) / math.tan(0.5 * fov))


@contextlib.contextmanager
def render_setup(scene, options: StillsOptions, log=print):
    """The scene set to render ``options`` while the block runs (the camera and output path too); all put back.

    Yields ``change(struct, name, value)``, which sets a property and puts it back with the rest. When
    nothing lights the scene, the look's lights and world light it for the block (``looks.lit``).
    """
    changed: list[tuple[object, str, object]] = []  # (settings struct, property, value before)

    def change(struct, name: str, value) -> None:
        changed.append((struct, name, getattr(struct, name)))
        setattr(struct, name, value)

    render = scene.render
    try:
        change(scene, "camera", scene.camera)
        change(render, "filepath", render.filepath)
        set_render_settings(change, scene, options, log)
        look = getattr(getattr(scene, "viewsel", None), "look", None)
        with looks.lit(scene, _scored_volume_object(scene), look):
            yield change
    finally:
        for struct, name, value in reversed(changed):
            setattr(struct, name, value)


def set_render_settings(change, scene, options: StillsOptions, log=print) -> None:
    """Set the scene to render ``options`` through ``change(struct, name, value)`` (``setattr`` keeps them: the
    saved .blend renders what the stills did)."""
    engine = engine_id(options.engine)
    render = scene.render
    width, height = options.size()
    for struct, name, value in (
        (render, "engine", engine), (render, "resolution_x", width), (render, "resolution_y", height),
        (render, "resolution_percentage", 100), (render.image_settings, "file_format", "PNG"),
        (render, "film_transparent", options.background != "look"),
        (render.image_settings, "color_mode", "RGB" if options.background == "look" else "RGBA"),
        # NOTE: Cycles spends seconds setting up a volume scene; persistent data does that once, not per camera.
        (render, "use_persistent_data", True),
    ):  # fmt: skip
        change(struct, name, value)
    with render_log.quietly(log):  # NOTE: Cycles' settings look for devices: "CUEW initialization failed" without CUDA
        _engine_settings(change, scene, engine, options, log)


def _engine_settings(change, scene, engine: str, options: StillsOptions, log) -> None:
    """Samples, device and denoising of the engine."""
    if engine != "CYCLES":
        change(scene.eevee, "taa_render_samples", options.sample_count())
        drawn_by = render_log.software_gpu()
        if drawn_by:
            log(f"note: EEVEE renders on the GPU and this machine draws in software ({drawn_by}): slower than "
                "Cycles on the CPU, and blocky; --engine CYCLES renders these stills better here")  # fmt: skip
        return
    cycles = scene.cycles
    change(cycles, "samples", options.sample_count())
    preferences = bpy.context.preferences.addons.get("cycles")
    if cycles.device == "GPU" and not (preferences and preferences.preferences.has_active_device()):
        change(cycles, "device", "CPU")  # no GPU set up in the preferences: Cycles would say so per frame
    denoise = options.denoise == "auto" and has_denoiser()
    if options.denoise == "auto" and not denoise:
        log("note: this Blender's Cycles has no OpenImageDenoise: the stills are not denoised (more samples help)")
    change(cycles, "use_denoising", denoise)
    if denoise:
        change(cycles, "denoiser", "OPENIMAGEDENOISE")
    if hasattr(cycles, "volume_biased"):
        # WORKAROUND: 5.0's unbiased volumes build a majorant grid for every camera, seconds each
        # on a CPU; ray marching (4.5's only method) renders the same picture in a fraction of that.
        change(cycles, "volume_biased", True)


def still_label(cam, result=None) -> str:
    """Rank and entropy of a still's camera; with the result, its region and how many views that holds."""
    view = cam.get(cameras.PROP_VIEW)
    if cameras.PROP_VIEW_RANK in cam.keys():
        of = f" of {len(result.views)} views" if result is not None else " by entropy"
        label = f"view #{cam[cameras.PROP_VIEW_RANK]}{of}  H {cam[cameras.PROP_ENTROPY]:.3f} bits"
    else:
        label = f"#{cam[cameras.PROP_RANK]}  H {cam[cameras.PROP_ENTROPY]:.3f} bits"
    if result is None or view is None or not 0 <= view < len(result.views):
        return label
    region = result.views[view].partition
    label = f"{label}\nregion {region + 1} ({result.region_sizes()[region]} views)"  # 1-based, as ranks are
    if result.coverage is not None and view in result.representatives:
        label += f", adds {result.coverage.adds(result.representatives.index(view)):.0%}"
    return label


def write_contact_sheet(stills, path, result=None, sheet_map: bool = False) -> Path:
    """``stills`` as returned by render_stills, labelled with rank, entropy and region (with ``result``), and
    the view-sphere map in the last cell when ``sheet_map`` (and a result) are given."""
    images = [drawing.read_png(p) for p, _ in stills]
    labels = [still_label(cam, result) for _, cam in stills]
    # Drawn at the tiles' width, not shrunk to it: its text stays readable.
    tile = min(drawing.TILE_WIDTH, max(drawing.MIN_TILE_WIDTH, max(image.shape[1] for image in images)))
    inset = drawing.sphere_map_image(result, tile) if sheet_map and result is not None else None
    return drawing.write_png(path, drawing.contact_sheet(images, labels, inset=inset, title=sheet_title(result)))


def sheet_title(result=None) -> str | None:
    """The contact sheet's heading: the file and the transfer function scored, and what the cameras cover."""
    if result is None:
        return None
    tf = result.settings.get("transfer_function") or "?"
    lines = [f"{Path(result.source).name}   transfer function {tf}   {len(result.views)} views"]
    if result.coverage is not None:
        lines.append(result.coverage.sentence(len(result.views)))
    return "\n".join(lines)
