# SPDX-License-Identifier: GPL-3.0-or-later
"""Looking through a scored view in the 3D viewport."""

from __future__ import annotations

from ..core import framing
from ..core.errors import ViewselError


def screen_views(context) -> list:
    """(space, region_3d, window region) of each 3D viewport on the screen."""
    screen = getattr(context, "screen", None)
    if screen is None:
        return []
    views = []
    for area in screen.areas:
        if area.type == "VIEW_3D":
            window = next((r for r in area.regions if r.type == "WINDOW"), None)
            if window is not None:
                views.append((area.spaces.active, area.spaces.active.region_3d, window))
    return views


def look_through(context, index: int) -> bool:
    """Turn the 3D views to view ``index`` of the stored result; False when there is no view to turn.

    Each viewport frames the volume with its own lens and shape, perspective or orthographic.
    """
    from . import cameras, stored

    scene = context.scene
    props = scene.viewsel
    if not props.look_through_on_click or index < 0 or not props.result_json:
        return False
    try:
        result = stored.stored_result(scene)
        obj = stored.result_object(scene)
    except ViewselError:
        return False
    if index >= len(result.views):
        return False
    views = screen_views(context)
    if not views:
        return False
    volume = cameras.placed_volume(obj, result)
    for space, region, window in views:
        if region.view_perspective == "CAMERA":
            region.view_perspective = "PERSP"
        aspect = window.width / window.height if min(window.width, window.height) > 0 else 1.0
        orthographic = region.view_perspective == "ORTHO"
        view = framing.viewport_view(volume, result.views[index].direction, space.lens, aspect, orthographic)
        region.view_location = view.location
        region.view_rotation = view.rotation
        region.view_distance = view.distance
    return True
