# SPDX-License-Identifier: GPL-3.0-or-later
"""Apply a preset: the transfer function's opacity, and a look (colours, lights, world, render settings)."""

import bpy
from bpy.props import EnumProperty, FloatProperty

from ..core.looks import DEFAULT_LOOK
from ..core.settings import LookOptions
from ..scene.properties import PRESET_ITEMS, enum_items
from .common import reports_errors


class VIEWSEL_OT_apply_preset(bpy.types.Operator):
    """Fill the active volume's opacity ramp from a preset and give the scene the look: colours, lights, world"""

    bl_idname = "viewsel.apply_preset"
    bl_label = "Apply Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="ramp")
    parameter: FloatProperty(name="Parameter", default=0.5, min=0.0, max=1.0, subtype="FACTOR")
    look: EnumProperty(name="Look", items=enum_items(LookOptions.described_option("look")), default=DEFAULT_LOOK)

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "VOLUME"

    def invoke(self, context, event):
        props = context.scene.viewsel
        self.preset, self.parameter, self.look = props.preset, props.preset_parameter, props.look
        return self.execute(context)

    @reports_errors
    def execute(self, context):
        from ..scene import looks, material, volume

        obj = volume.active_volume(context)
        material.apply_preset(obj, self.preset, self.parameter, self.look)
        looks.light_scene(context.scene, obj, looks.look_named(self.look))
        return {"FINISHED"}


classes = (VIEWSEL_OT_apply_preset,)
