# SPDX-License-Identifier: GPL-3.0-or-later
"""A volume object at real size: its object space (the file's spacing) scaled to metres, Blender's unit."""

from __future__ import annotations

import bpy

from . import material

PROP_METRES = "viewsel_metres"  # on a volume object: metres per object-space unit (the file's spacing unit)


def show_at_real_size(obj, metres: float) -> None:
    """Scale ``obj`` so one unit of its spacing is ``metres`` long, its look unchanged.

    The material's density is per world unit (the optical depth of one voxel over its length), so it
    grows as the object shrinks: every voxel keeps its opacity, and the picture stays what was scored.
    """
    before = float(obj.get(PROP_METRES, 1.0))
    obj.scale = (metres, metres, metres)
    obj[PROP_METRES] = metres
    nodes = obj.active_material.node_tree.nodes if obj.active_material else ()
    density = nodes.get(material.DENSITY) if nodes else None
    if density is not None:
        density.inputs[1].default_value *= before / metres
    bpy.context.view_layer.update()  # matrix_world, which the cameras are placed by
