# SPDX-License-Identifier: GPL-3.0-or-later
"""A fresh scene built from a scored volume: the scene half of ``evaluate --blend/--render/--map``.

``build_scene(SceneInputs(...), result)`` takes plain inputs, so the command line and Python callers
share it (``api.build_scene``). It needs ``Scene.viewsel`` (the add-on registered): ``api.build_scene`` sees to that.
Works in ``blender -b --command viewsel`` and with the bpy module from plain Python.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import bpy

from ..core.cancel import deferred
from ..core.errors import ViewselError
from ..core.looks import DEFAULT_LOOK
from ..core.paths import temporary_name
from ..core.settings import ReadingOptions, StillsOptions, TourOptions
from . import render_log


@dataclass(frozen=True)
class SceneInputs:
    """What to build: the scored file(s) as read, the ramp's transfer function, and where each output goes."""

    sources: tuple[str, ...]  # the volume, or a series: its files, or one folder, sequence, 4D or NetCDF file
    reading: ReadingOptions = field(default_factory=ReadingOptions)
    transfer_function: str | None = None  # a ``--tf`` spec for the material's ramp (None: the result's own)
    blend: str | None = None  # save the scene here
    render: str | None = None  # render stills of the cameras into this folder (a contact sheet beside it)
    map: str | None = None  # write the view-sphere map PNG here
    stills: StillsOptions = field(default_factory=StillsOptions)
    look: str = DEFAULT_LOOK  # colours, lights, world and render settings (``core.looks``)
    unit: str = "auto"  # the length unit of the file's spacing (``core.units``): the scene is in metres
    interpolation: str = "linear"  # how Cycles reads between voxel centres: "linear" or "cubic"
    tour: TourOptions | None = None  # key a tour of the representative views (None: no tour)
    render_tour: str | None = None  # render the tour to this video file, or PNG frames into this FOLDER/


@dataclass
class Built:
    """What ``build_scene`` made: the volume object, its cameras (best first), the series path's and the tour's
    camera (None without), and the files written (None, or empty, for those not asked for)."""

    volume: object
    cameras: list = field(default_factory=list)
    path_camera: object = None
    tour_camera: object = None
    stills: list[Path] = field(default_factory=list)
    contact_sheet: Path | None = None
    map: Path | None = None
    tour_render: Path | None = None
    blend: Path | None = None


def build_scene(inputs: SceneInputs, result, log=print) -> Built:
    """Import the volume into a fresh scene with its look, the cameras, a tour, the map and stills; save it.
    Returns what it made.

    NOTE: the ``--blend`` file is written once, at the end (Blender's own safe save, with its ``.blend1``
    backup as the preferences say). Until then the scene is saved to a temporary .blend beside it, so that
    the converted .vdb files go beside it with relative paths. A failed or cancelled run removes that file
    and the .vdb files it wrote, and leaves the user's .blend as it was.
    """
    _check(inputs)
    # NOTE: read_homefile, not read_factory_settings: factory settings would also reset the
    # preferences and so disable this add-on when it runs inside Blender.
    bpy.ops.wm.read_homefile(use_empty=True)
    blend = Path(inputs.blend).expanduser().resolve() if inputs.blend else None
    staged, written = None, []
    try:
        if blend is not None:
            blend.parent.mkdir(parents=True, exist_ok=True)
            staged = temporary_name(blend, ".blend")
            _save(staged, backup=False)
        built = _build(inputs, result, written, log)
        if blend is not None:
            _save(blend, backup=True)
            built.blend = blend
            log(f"wrote {blend}")
    except BaseException:
        _remove(written)
        raise
    finally:
        if staged is not None:
            staged.unlink(missing_ok=True)
    return built


def _remove(written: list) -> None:
    """Remove what a failed run wrote (files, then the folders it made), as far as it can."""
    for path in map(Path, reversed(written)):
        with contextlib.suppress(OSError):
            path.rmdir() if path.is_dir() else path.unlink(missing_ok=True)


def _build(inputs: SceneInputs, result, written: list, log) -> Built:
    """The scene's content and the outputs but the .blend; the .vdb files it converts are added to ``written``."""
    from . import camera_path, cameras, looks, sphere_map, stills, stored

    scene = bpy.context.scene
    # The stills' size first: the cameras are framed for its aspect.
    scene.render.resolution_x, scene.render.resolution_y = inputs.stills.size()
    built = Built(_import(inputs, result.series is not None, written, log))
    obj = built.volume
    _fill_material(obj, inputs.transfer_function, result)
    obj.active_material.cycles.volume_interpolation = inputs.interpolation.upper()
    _real_size(obj, inputs, log)
    stored.store_result(scene, obj, result)
    scene.viewsel.look = inputs.look
    built.cameras = cameras.create_cameras(scene, obj, result)
    log(f"made {len(built.cameras)} cameras in '{cameras.COLLECTION}'")
    if result.refined:  # --refine: each representative's camera at its refined view
        from .explore import move_refined_cameras

        log(f"moved {move_refined_cameras(scene, obj, result)} cameras to their refined views")
    looks.apply_look(scene, obj, inputs.look, built.cameras[0] if built.cameras else None)
    if result.series is not None:
        _, built.path_camera = camera_path.create_camera_path(result, obj, scene)
        log(f"keyed {built.path_camera.name} along the path, frames {scene.frame_start}-{scene.frame_end}")
    if inputs.tour is not None:
        built.tour_camera = _tour(scene, obj, result, inputs.tour, log)
    # The saved file renders what the stills did (F12 gives the same picture), its guides out of the cameras' way.
    stills.set_render_settings(setattr, scene, inputs.stills, log=lambda *_: None)
    _hide_in_viewport(sphere_map.create_map(scene, obj, result, "entropy"))
    if inputs.map:
        built.map = sphere_map.write_png(result, inputs.map)
        log(f"wrote {inputs.map}")
    if inputs.render:
        _render(scene, inputs, built, log)
    if inputs.render_tour:
        from . import tour

        built.tour_render = tour.render_tour(scene, inputs.render_tour, inputs.stills, log=log)
    return built


def _hide_in_viewport(guide) -> None:
    """Hide a guide (the view-sphere map and its markers) in the viewport too: it stands between the cameras and
    the volume. Its eye in the outliner shows it again."""
    for obj in (guide, *guide.children):
        obj.hide_set(True)


def _check(inputs: SceneInputs) -> None:
    """Refuse bad options before the scene is touched."""
    from . import looks

    inputs.stills.check_values()
    looks.look_named(inputs.look)
    if inputs.tour is not None:
        inputs.tour.check_values()
    if inputs.render_tour and inputs.tour is None:
        raise ViewselError("--render-tour renders the tour: it needs one (--tour, or SceneInputs.tour)")


def _tour(scene, obj, result, options: TourOptions, log):
    from . import tour

    _, camera, _ = tour.create_tour(result, obj, scene, options)
    log(f"keyed {camera.name} through {tour.summary(camera)}")
    return camera


def _import(inputs: SceneInputs, series: bool, written: list, log):
    """The scored volume as a volume object: a sequence for a series."""
    from . import volume

    context, reading = bpy.context, inputs.reading
    if series:
        source = inputs.sources if len(inputs.sources) > 1 else inputs.sources[0]
        obj, steps = volume.import_series(
            context, source, reading.grid, written,
            shape=reading.shape, dtype=reading.dtype, nan_as_zero=reading.nan_as_zero, crop=reading.crop,
        )  # fmt: skip
        log(f"imported {obj.name}, a sequence of {len(steps)} steps ({obj.data.filepath})")
        return obj
    obj = volume.import_volume(
        context, inputs.sources[0], grid=reading.grid, written=written, step=reading.step, shape=reading.shape,
        dtype=reading.dtype, nan_as_zero=reading.nan_as_zero, crop=reading.crop,
    )  # fmt: skip
    log(f"imported {obj.name} ({obj.data.filepath})")
    return obj


def scored_points(result) -> list[tuple[float, float]]:
    """The (position, opacity) points of the transfer function ``result`` was scored with."""
    from ..core.transfer_function import parse_transfer_function

    settings = result.settings
    if settings.get("tf_points"):
        return [(float(p), float(a)) for p, a in settings["tf_points"]]
    return list(parse_transfer_function(settings.get("transfer_function") or "ramp").points)


def _fill_material(obj, spec: str | None, result) -> None:
    """The material's ramp from the transfer function (None: the result's own), over the value range scored."""
    from ..core.transfer_function import parse_transfer_function
    from . import material, volume

    ramp, map_range = material.find_nodes(obj)
    material.fill_ramp(ramp, scored_points(result) if spec is None else parse_transfer_function(spec).points)
    lo, hi = result.settings.get("tf_range") or obj[volume.PROP_RANGE]
    map_range.inputs["From Min"].default_value, map_range.inputs["From Max"].default_value = lo, hi


def _real_size(obj, inputs: SceneInputs, log) -> None:
    """The volume at real size in metres, from its file's unit (said when it was assumed)."""
    from ..core.units import file_unit
    from .units import show_at_real_size

    unit = file_unit(inputs.sources[0], inputs.unit)
    if unit.note(Path(inputs.sources[0]).name):
        log(f"note: {unit.note(Path(inputs.sources[0]).name)}")
    show_at_real_size(obj, unit.metres)


def _render(scene, inputs: SceneInputs, built: Built, log) -> None:
    from . import stills

    folder = os.path.abspath(inputs.render)
    written, built.contact_sheet = stills.render_stills_with_sheet(
        scene, folder, inputs.stills, Path(folder).parent / "contact_sheet.png", log=log
    )
    built.stills = [Path(path) for path, _ in written]
    log(f"wrote {built.contact_sheet}")


def _save(path: Path, backup: bool) -> None:
    """Save the scene to ``path``; ``backup``: keep the file there as ``.blend1`` as the preferences say."""
    paths = bpy.context.preferences.filepaths
    versions = paths.save_version
    if not backup:
        paths.save_version = 0
    try:
        # Ctrl-C: the save is finished, then the run cancels; Blender's "Info: Saved as": the run says "wrote"
        with deferred(), render_log.quietly(python_too=True):
            result = bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    except RuntimeError as error:
        raise ViewselError(f"cannot save the .blend ({str(error).strip().splitlines()[-1]})", path) from None
    finally:
        paths.save_version = versions
    if "FINISHED" not in result:
        raise ViewselError("cannot save the .blend", path)
