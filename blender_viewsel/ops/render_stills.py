# SPDX-License-Identifier: GPL-3.0-or-later
"""Render Stills of every viewpoint camera, and a labelled contact sheet."""

import os

import bpy
from bpy.props import StringProperty

from .common import reports_errors


class VIEWSEL_OT_render_stills(bpy.types.Operator):
    """Render each viewpoint camera to a PNG, and a contact sheet labelled by rank, entropy and region"""

    bl_idname = "viewsel.render_stills"
    bl_label = "Render Stills"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH", description="Empty: the panel's folder")

    @reports_errors
    def execute(self, context):
        from .. import api
        from ..core.settings import StillsOptions
        from ..scene.properties import options_named_as_shown

        props = context.scene.viewsel
        raw = self.directory or props.stills_dir
        # NOTE: abspath() drops the "//" of a relative path when the .blend is unsaved: check before.
        unsaved_relative = raw.startswith("//") and not bpy.data.filepath
        folder = os.path.expanduser(bpy.path.abspath(raw)) if raw else ""
        if unsaved_relative or not folder or not os.path.isabs(folder):
            self.report({"ERROR"}, "save the .blend first, or choose an absolute stills folder")
            return {"CANCELLED"}
        with options_named_as_shown():
            options = StillsOptions.from_options(props, properties=True)
            written = api.render_stills(folder, scene=context.scene, stills=options)
        self.report({"INFO"}, f"Wrote {len(written)} stills and {os.path.join(folder, 'contact_sheet.png')}")
        return {"FINISHED"}


classes = (VIEWSEL_OT_render_stills,)
