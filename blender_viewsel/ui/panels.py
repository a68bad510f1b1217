# SPDX-License-Identifier: GPL-3.0-or-later
"""3D viewport > sidebar > ViewSel."""

import bpy


class _ViewselPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ViewSel"


def _active_volume(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "VOLUME" else None


class VIEWSEL_PT_main(_ViewselPanel, bpy.types.Panel):
    bl_label = "View Selection"

    def draw(self, context):
        layout = self.layout
        layout.operator("viewsel.import_volume", icon="IMPORT")
        obj = _active_volume(context)
        if obj is None:
            layout.label(text="Select a volume object", icon="INFO")
        else:
            layout.label(text=obj.name, icon="OUTLINER_OB_VOLUME")


class VIEWSEL_PT_transfer_function(_ViewselPanel, bpy.types.Panel):
    bl_label = "Transfer Function and Look"
    bl_parent_id = "VIEWSEL_PT_main"

    @classmethod
    def poll(cls, context):
        return _active_volume(context) is not None

    def draw(self, context):
        from ..core.errors import ViewselError
        from ..scene import material

        layout = self.layout
        props = context.scene.viewsel
        row = layout.row(align=True)
        row.prop(props, "preset", text="")
        row.prop(props, "preset_parameter", text="")
        row.prop(props, "look", text="")
        op = row.operator("viewsel.apply_preset", text="", icon="CHECKMARK")
        op.preset, op.parameter, op.look = props.preset, props.preset_parameter, props.look
        obj = _active_volume(context)
        col = layout.column(align=True)
        col.prop(props, "tf_override", text="Override")
        if props.tf_override.strip():
            col.prop(props, "tf_override_range", text="Range")
        if not material.is_own(obj):
            from ..scene.material import volume_material
            from ..scene.shader_tree import DEFAULT_MATERIAL

            shown = volume_material(obj)
            name = DEFAULT_MATERIAL if shown is None else f"material {shown.name!r}"
            how = "with the override" if props.tf_override.strip() else f"as {name} renders it"
            layout.label(text=f"Scored {how}; {name} is left unchanged", icon="INFO")
            return
        try:
            ramp, map_range = material.find_nodes(obj)
        except ViewselError as error:
            layout.label(text=str(error), icon="ERROR")
            return
        layout.label(text="Opacity (scored)")
        layout.template_color_ramp(ramp, "color_ramp", expand=True)
        colour = ramp.id_data.nodes.get(material.COLOUR)
        if colour is not None:
            layout.label(text="Colour (not scored)")
            layout.template_color_ramp(colour, "color_ramp", expand=True)
        if map_range is not None:
            col = layout.column(align=True)
            col.prop(map_range.inputs["From Min"], "default_value", text="Value 0")
            col.prop(map_range.inputs["From Max"], "default_value", text="Value 1")


class VIEWSEL_PT_evaluate(_ViewselPanel, bpy.types.Panel):
    bl_label = "Evaluate"
    bl_parent_id = "VIEWSEL_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        props = context.scene.viewsel
        col = layout.column()
        col.prop(props, "sphere")
        col.prop(props, "partitions")
        col.prop(props, "cover")
        col.prop(props, "representative")
        col.prop(props, "bins")
        col.prop(props, "opacity_threshold")
        col.prop(props, "likelihood_threshold")
        col.prop(props, "importance_path")
        if props.importance_path:
            col.prop(props, "importance_mode")
        col.prop(props, "max_resolution")
        col.prop(props, "backend")
        seen = context.scene.viewsel_explore  # how the views are seen: the Explore panel's options
        col.prop(seen, "projection")
        if seen.projection == "perspective":
            col.prop(seen, "distance")
        layout.operator("viewsel.evaluate_views", icon="VIEWZOOM")


class VIEWSEL_PT_results(_ViewselPanel, bpy.types.Panel):
    bl_label = "Views"
    bl_parent_id = "VIEWSEL_PT_main"

    def draw(self, context):
        layout = self.layout
        props = context.scene.viewsel
        if not props.views:
            layout.label(text="No views scored yet")
            return
        header = layout.row(align=True)
        for text in ("Rank", "Entropy", "Likely", "Unstable", "Region", "Adds"):
            header.label(text=text)
        layout.template_list("VIEWSEL_UL_views", "", props, "views", props, "active_index", rows=6)
        if props.coverage_text:
            layout.label(text=props.coverage_text, icon="OUTLINER_OB_CAMERA")
        row = layout.row(align=True)
        row.prop(props, "look_through_on_click", text="Look Through on Click")
        row.operator("viewsel.look_through_view", text="", icon="HIDE_OFF")


class VIEWSEL_PT_output(_ViewselPanel, bpy.types.Panel):
    bl_label = "Cameras and Stills"
    bl_parent_id = "VIEWSEL_PT_main"

    def draw(self, context):
        from ..scene import cameras

        layout = self.layout
        props = context.scene.viewsel
        layout.operator("viewsel.create_cameras", icon="OUTLINER_OB_CAMERA")
        for cam in cameras.viewpoint_cameras(context.scene):
            row = layout.row(align=True)
            active = context.scene.camera == cam
            op = row.operator(
                "viewsel.set_active_camera", text=cam.name, icon="CHECKBOX_HLT" if active else "CHECKBOX_DEHLT"
            )
            op.camera = cam.name
        row = layout.row(align=True)
        row.prop(props, "map_colour", text="")
        row.operator("viewsel.view_sphere_map", icon="SPHERE")
        layout.operator("viewsel.save_view_sphere_png", icon="IMAGE_DATA")
        col = layout.column()
        col.use_property_split = True
        for name in ("engine", "quality", "resolution", "aspect", "samples", "denoise", "background", "sheet_map",
                     "render_views", "stills_dir"):  # fmt: skip
            col.prop(props, name)
        layout.operator("viewsel.render_stills", icon="RENDER_STILL")


class VIEWSEL_PT_tour(_ViewselPanel, bpy.types.Panel):
    bl_label = "Tour"
    bl_parent_id = "VIEWSEL_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        props = context.scene.viewsel
        col = layout.column()
        col.use_property_split = True
        for name in ("tour_hold", "tour_quarter_turn", "tour_loop"):
            col.prop(props, name)
        layout.operator("viewsel.create_tour", icon="CAMERA_DATA")


classes = (
    VIEWSEL_PT_main,
    VIEWSEL_PT_transfer_function,
    VIEWSEL_PT_evaluate,
    VIEWSEL_PT_results,
    VIEWSEL_PT_output,
    VIEWSEL_PT_tour,
)
