# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's classes, registered in order, and a block that needs them registered.

The package root's ``register()`` calls this and adds the ``viewsel`` command line; the command line and
the API register the classes from here, without importing the root that imports them (no import loop).
"""

import contextlib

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


def _classes() -> tuple:
    import importlib

    return tuple(cls for name in _MODULES for cls in importlib.import_module(f".{name}", __package__).classes)


def register() -> None:
    """Every class of ``_MODULES``; on a failure, none of them."""
    global _registered
    import bpy

    classes = _classes()
    done = []
    try:
        for cls in classes:
            # A PropertyGroup's own register() adds its pointer on Scene (Scene.viewsel, Scene.viewsel_series).
            bpy.utils.register_class(cls)
            done.append(cls)  # recorded at once, so a failure further on can undo it
            _registered = tuple(done)
    except BaseException:
        # Blender does not call unregister() when register() fails: undo what was done here, then re-raise.
        try:
            unregister()
        except Exception as error:  # noqa: BLE001 - the first error is the one to see
            print(f"blender_viewsel: undoing a failed register() failed too: {error}")
        raise


def unregister() -> None:
    global _registered
    import bpy

    for cls in reversed(_registered):
        bpy.utils.unregister_class(cls)
    _registered = ()


@contextlib.contextmanager
def registered():
    """The add-on registered while the block runs (for ``Scene.viewsel``: the saved .blend keeps the results).

    Inside Blender with the add-on enabled it is registered already and stays so; from plain Python it is
    registered here and unregistered afterwards.
    """
    from .core.cancel import deferred

    with deferred():  # Ctrl-C during it could crash the process
        import bpy

    registered_here = not hasattr(bpy.types.Scene, "viewsel")
    if registered_here:
        register()
    try:
        yield
    finally:
        if registered_here:
            unregister()
