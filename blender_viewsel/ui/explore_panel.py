# SPDX-License-Identifier: GPL-3.0-or-later
"""The Explore panel: Score View and Live, Refine, Starting Points."""

import bpy


class VIEWSEL_UL_starting_points(bpy.types.UIList):
    """The most unstable views: view and instability"""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"View {item.view}", icon="ORIENTATION_GIMBAL")
        row.label(text=f"{item.instability:.3f}")


class VIEWSEL_PT_explore(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ViewSel"
    bl_label = "Explore"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return hasattr(context.scene, "viewsel_explore")

    def draw(self, context):
        layout = self.layout
        props = context.scene.viewsel_explore
        row = layout.row(align=True)
        row.operator("viewsel.score_view", icon="HIDE_OFF")
        row.prop(props, "live", toggle=True, icon="REC")
        if props.score_text:
            box = layout.box()
            box.label(text=props.score_text, icon="ERROR" if props.score_stale else "INFO")
        row = layout.row(align=True)
        row.prop(props, "refine_target", text="")
        row.operator("viewsel.refine_views", icon="ORIENTATION_VIEW")
        row = layout.row(align=True)
        row.prop(props, "starting_count")
        row.prop(props, "starting_cameras", text="", icon="OUTLINER_OB_CAMERA")
        layout.operator("viewsel.starting_points", icon="FORCE_VORTEX")
        if props.starting_points:
            layout.template_list(
                "VIEWSEL_UL_starting_points", "", props, "starting_points", props, "active_start", rows=4
            )


classes = (VIEWSEL_UL_starting_points, VIEWSEL_PT_explore)
