# SPDX-License-Identifier: GPL-3.0-or-later
"""Looking through a scored view in the 3D viewport."""

from __future__ import annotations

from ..core.errors import ViewselError


def _view_regions(context):
    screen = getattr(context, "screen", None)
    if screen is None:
        return []
    regions = []
    for area in screen.areas:
        if area.type == "VIEW_3D":
            space = area.spaces.active
            regions.append(space.region_3d)
    return regions


def look_through(context, index: int) -> bool:
    """Turn the 3D views to view ``index`` of the stored result; False when there is no view to turn."""
    from . import cameras, evaluation

    scene = context.scene
    props = scene.viewsel
    if not props.look_through_on_click or index < 0 or not props.result_json:
        return False
    try:
        result = evaluation.stored_result(scene)
        obj = evaluation.result_object(scene)
    except ViewselError:
        return False
    if index >= len(result.views):
        return False
    regions = _view_regions(context)
    if not regions:
        return False
    centre, rotation, distance = cameras.view_matrix(obj, result, index, scene)
    for region in regions:
        if region.view_perspective == "CAMERA":
            region.view_perspective = "PERSP"
        region.view_location = centre
        region.view_rotation = rotation
        region.view_distance = distance
    return True
