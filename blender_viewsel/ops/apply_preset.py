# SPDX-License-Identifier: GPL-3.0-or-later
"""Apply a preset: the transfer function's opacity, and a look (colours, lights, world, render settings)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty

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
    replace: BoolProperty(
        name="Replace Material",
        description="The volume's material was not made by this add-on: put the add-on's transfer-function "
        "material in its slot (the other one is kept in the file, unchanged)",
        options={"HIDDEN", "SKIP_SAVE"},
    )

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "VOLUME"

    def invoke(self, context, event):
        from ..scene import material

        props = context.scene.viewsel
        self.preset, self.parameter, self.look = props.preset, props.preset_parameter, props.look
        obj = context.active_object
        if material.is_own(obj):
            return self.execute(context)
        # Another add-on's (or the user's) material: ask before putting the add-on's in its place.
        self.replace = True
        shown = material.volume_material(obj)
        what = f"material {shown.name!r}" if shown is not None else "no material"
        return context.window_manager.invoke_confirm(
            self, event, title="Replace the volume's material?", confirm_text="Replace",
            message=f"{obj.name!r} has {what}, not made by ViewSel. A preset fills ViewSel's own transfer-function "
            "material: put one in its slot? The other material stays in the file, unchanged.",
        )  # fmt: skip

    @reports_errors
    def execute(self, context):
        from ..scene import looks, material, transfer, volume

        obj = volume.active_volume(context)
        if self.replace and not material.is_own(obj):
            replaced = transfer.put_own_material(obj)
            if replaced is not None:
                self.report({"INFO"}, f"Kept material {replaced.name!r} in the file (fake user); its slot now has "
                                      f"{obj.material_slots[0].material.name!r}")  # fmt: skip
        material.apply_preset(obj, self.preset, self.parameter, self.look)
        looks.light_scene(context.scene, obj, looks.look_named(self.look))
        return {"FINISHED"}


classes = (VIEWSEL_OT_apply_preset,)
