# SPDX-License-Identifier: GPL-3.0-or-later
"""Create Tour: key a camera that visits the representative views, turning least, and make it the scene camera."""

import math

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
        from ..core import tour
        from ..core.settings import TourOptions
        from ..scene import evaluation
        from ..scene import tour as scene_tour
        from ..scene.properties import options_named_as_shown

        scene = context.scene
        result, obj = evaluation.scored_volume(scene)
        with options_named_as_shown():
            options = TourOptions.from_options(scene.viewsel, properties=True)
            _, camera, plan = scene_tour.create_tour(result, obj, scene, options)
        turned = math.degrees(tour.path_length(range(len(plan.views)), tour.turn_angles(plan.directions)))
        first, last = plan.frame_range
        self.report({"INFO"}, f"Keyed {camera.name!r}: {len(set(plan.views))} views, {turned:.0f} degrees of turning, "
                              f"frames {first}-{last}")  # fmt: skip
        return {"FINISHED"}


classes = (VIEWSEL_OT_create_tour,)
