# SPDX-License-Identifier: GPL-3.0-or-later
"""Fill the transfer-function ramp from a preset."""

import bpy
from bpy.props import EnumProperty, FloatProperty

from ..scene.properties import PRESET_ITEMS
from .common import reports_errors


class VIEWSEL_OT_apply_preset(bpy.types.Operator):
    """Fill the active volume's transfer-function ramp from a preset"""

    bl_idname = "viewsel.apply_preset"
    bl_label = "Apply Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="ramp")
    parameter: FloatProperty(name="Parameter", default=0.5, min=0.0, max=1.0, subtype="FACTOR")

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "VOLUME"

    def invoke(self, context, event):
        props = context.scene.viewsel
        self.preset, self.parameter = props.preset, props.preset_parameter
        return self.execute(context)

    @reports_errors
    def execute(self, context):
        from ..scene import material, volume

        material.apply_preset(volume.active_volume(context), self.preset, self.parameter)
        return {"FINISHED"}


classes = (VIEWSEL_OT_apply_preset,)
