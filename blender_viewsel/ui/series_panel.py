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
        from ..core.settings import SeriesOptions
        from ..scene.properties import panel_options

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
        for option in panel_options(SeriesOptions):
            column.prop(props, option.name)
        column.operator("viewsel.evaluate_series", icon="TIME")
        row = column.row(align=True)
        row.prop(props, "frames_per_step")
        row.operator("viewsel.create_camera_path", icon="CAMERA_DATA")
        _draw_result(layout, context.scene)
        image = props.plot_image
        if image is not None:
            # The image's preview is drawn at the panel's width; blue: best fixed, red: the path.
            image.preview_ensure()
            layout.template_icon(icon_value=image.preview.icon_id, scale=10.0)


def _draw_result(layout, scene) -> None:
    from ..scene.series import shown_series_result

    result = shown_series_result(scene)
    if result is None:
        return
    series = result.series
    box = layout.box()
    box.label(text=f"Best fixed view {series.best_fixed.view}: {series.best_fixed.total_entropy:.3f} bits")
    for segment in series.segments:
        box.label(text=f"Steps {segment.start}-{segment.end}: view {segment.view}")
    summary = series.path_summary
    box.label(text=f"Path: {summary.entropy:.3f} bits, {summary.motion_radians:.2f} rad")


classes = (VIEWSEL_PT_series,)
