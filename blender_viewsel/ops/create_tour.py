# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Tour: key a camera that visits the representative views, turning least, and make it the scene camera."""

import bpy

from .common import reports_errors


class VIEWSEL_OT_create_tour(bpy.types.Operator):
    """Key a camera that visits every representative view from the best, holding at each and easing between them"""

    bl_idname = "viewsel.create_tour"
    bl_label = "Create Tour"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "viewsel", None)
        return props is not None and bool(props.result_json)

    @reports_errors
    def execute(self, context):
        from .. import api
        from ..core.settings import TourOptions
        from ..scene import tour
        from ..scene.properties import options_named_as_shown

        scene = context.scene
        with options_named_as_shown():
            camera = api.make_tour(scene, TourOptions.from_options(scene.viewsel, properties=True))
        self.report({"INFO"}, f"Keyed {camera.name!r}: {tour.summary(camera)}")
        return {"FINISHED"}


classes = (VIEWSEL_OT_create_tour,)
