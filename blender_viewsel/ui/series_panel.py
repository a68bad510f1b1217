# SPDX-License-Identifier: GPL-3.0-or-later
"""The Time Series panel: options, Evaluate Series, Create Camera Path, and the entropy-over-time plot."""

import bpy


class VIEWSEL_PT_series(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ViewSel"
    bl_label = "Time Series"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return hasattr(context.scene, "viewsel_series")

    def draw(self, context):
        layout = self.layout
        props = context.scene.viewsel_series
        obj = context.active_object
        column = layout.column()
        if obj is not None and obj.type == "VOLUME" and obj.data.is_sequence:
            column.label(text=f"Sequence: {obj.name} ({obj.data.frame_duration} frames)", icon="VOLUME_DATA")
        else:
            column.prop(props, "source")
            column.prop(props, "grid")
        column.separator()
        column.prop(props, "k")
        column.prop(props, "segments")
        column.prop(props, "path_penalty")
        column.prop(props, "max_turn")
        column.operator("viewsel.evaluate_series", icon="TIME")
        row = column.row(align=True)
        row.prop(props, "frames_per_step")
        row.operator("viewsel.create_camera_path", icon="CAMERA_DATA")
        if props.result_json:
            import json

            data = json.loads(props.result_json)
            fixed = data.get("best_fixed", {})
            box = layout.box()
            box.label(text=f"Best fixed view {fixed.get('view')}: {fixed.get('total_entropy', 0.0):.3f} bits")
            for segment in data.get("segments", []):
                box.label(text=f"Steps {segment['start']}-{segment['end']}: view {segment['view']}")
            summary = data.get("path_summary", {})
            box.label(
                text=f"Path: {summary.get('entropy', 0.0):.3f} bits, {summary.get('motion_radians', 0.0):.2f} rad"
            )
        image = props.plot_image
        if image is not None:
            # The image's preview is drawn at the panel's width; blue: best fixed, red: the path.
            image.preview_ensure()
            layout.template_icon(icon_value=image.preview.icon_id, scale=10.0)


classes = (VIEWSEL_PT_series,)
