# SPDX-License-Identifier: GPL-3.0-or-later
"""blender_viewsel: suggest camera views for volume rendering (Bordoloi & Shen 2005).

Only ``register()`` and ``unregister()`` live here. Nothing but ``sys`` is imported at module level, so
``python -m blender_viewsel`` and the core's tests need no bpy, and enabling the add-on is cheap.
"""

import sys as _sys


def _cancelled_at_start(signum, frame):
    """Ctrl-C while ``python -m blender_viewsel`` starts: nothing is done yet, so end as a cancelled run would."""
    import os

    try:
        os.write(2, b"cancelled\n")
    finally:
        os._exit(130)


if _sys.argv[:1] == ["-m"]:  # NOTE: what runpy sets while it imports this package for ``python -m``
    import signal as _signal

    _signal.signal(_signal.SIGINT, _cancelled_at_start)  # ``__main__`` hands Ctrl-C back to the run

__version__ = "0.1.0"

# Registered in this order, unregistered in reverse; each module has a ``classes`` tuple.
_MODULES = (
    "scene.properties",
    "scene.series",
    "scene.explore",
    "ops.import_volume",
    "ops.apply_preset",
    "ops.evaluate_views",
    "ops.create_cameras",
    "ops.view_sphere_map",
    "ops.render_stills",
    "ops.look_through_view",
    "ops.set_active_camera",
    "ops.evaluate_series",
    "ops.create_camera_path",
    "ops.create_tour",
    "ops.score_view",
    "ops.refine_views",
    "ops.starting_points",
    "ui.lists",
    "ui.panels",
    "ui.series_panel",
    "ui.explore_panel",
)

_registered: tuple = ()
_cli_command = None


def _classes() -> tuple:
    import importlib

    return tuple(cls for name in _MODULES for cls in importlib.import_module(f".{name}", __package__).classes)


def register() -> None:
    global _registered, _cli_command
    import bpy

    classes = _classes()
    done = []
    try:
        for cls in classes:
            # A PropertyGroup's own register() adds its pointer on Scene (Scene.viewsel, Scene.viewsel_series).
            bpy.utils.register_class(cls)
            done.append(cls)  # recorded at once, so a failure further on can undo it
            _registered = tuple(done)
        from .cli import blender_command

        _cli_command = bpy.utils.register_cli_command("viewsel", blender_command)
    except BaseException:
        # Blender does not call unregister() when register() fails: undo what was done here, then re-raise.
        try:
            unregister()
        except Exception as error:  # noqa: BLE001 - the first error is the one to see
            print(f"blender_viewsel: undoing a failed register() failed too: {error}")
        raise


def unregister() -> None:
    global _registered, _cli_command
    import bpy

    if _cli_command is not None:
        bpy.utils.unregister_cli_command(_cli_command)
        _cli_command = None
    for cls in reversed(_registered):
        bpy.utils.unregister_class(cls)
    _registered = ()
