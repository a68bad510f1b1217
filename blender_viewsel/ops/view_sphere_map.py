# SPDX-License-Identifier: GPL-3.0-or-later
"""The view-sphere map: a coloured mesh around the volume, and the same as an equal-area PNG."""

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from .common import reports_errors

_COLOUR_ITEMS = (("entropy", "Entropy", "Colour by view entropy"), ("region", "Region", "Colour by view region"))


class VIEWSEL_OT_view_sphere_map(bpy.types.Operator):
    """Make a mesh around the volume whose faces show each view's entropy (or region), representatives marked"""

    bl_idname = "viewsel.view_sphere_map"
    bl_label = "View-Sphere Map"
    bl_options = {"REGISTER", "UNDO"}

    colour_by: EnumProperty(name="Colour By", items=_COLOUR_ITEMS, default="entropy")

    def invoke(self, context, event):
        self.colour_by = context.scene.viewsel.map_colour
        return self.execute(context)

    @reports_errors
    def execute(self, context):
        from .. import api

        api.make_map(context.scene, by=self.colour_by)
        return {"FINISHED"}


class VIEWSEL_OT_save_view_sphere_png(bpy.types.Operator, ExportHelper):
    """Save the view-sphere map as an equal-area (Hammer) PNG"""

    bl_idname = "viewsel.save_view_sphere_png"
    bl_label = "Save Map PNG"
    bl_options = {"REGISTER"}

    filename_ext = ".png"
    filter_glob: StringProperty(default="*.png", options={"HIDDEN"})
    colour_by: EnumProperty(name="Colour By", items=_COLOUR_ITEMS, default="entropy")

    @reports_errors
    def execute(self, context):
        from ..core.paths import check_output
        from ..scene import sphere_map, stored

        result = stored.stored_result(context.scene)
        check_output(bpy.path.abspath(self.filepath), "the map PNG")  # a folder, or a path below a file
        path = sphere_map.write_png(result, bpy.path.abspath(self.filepath), self.colour_by)
        self.report({"INFO"}, f"Wrote {path}")
        return {"FINISHED"}


classes = (VIEWSEL_OT_view_sphere_map, VIEWSEL_OT_save_view_sphere_png)
