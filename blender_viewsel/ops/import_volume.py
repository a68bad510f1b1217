# SPDX-License-Identifier: GPL-3.0-or-later
"""ViewSel > Import Volume."""

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ..core.formats import FILE_FILTER
from ..core.settings import ReadingOptions
from ..scene.properties import panel_options, with_options
from .common import reports_errors


@with_options(*panel_options(ReadingOptions))  # grid, shape, dtype, nan_as_zero, crop
class VIEWSEL_OT_import_volume(bpy.types.Operator, ImportHelper):
    """Import a volume (.vdb kept as is; .npy .nrrd .nii .raw written to a .vdb) with a transfer-function material"""

    bl_idname = "viewsel.import_volume"
    bl_label = "Import Volume"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=FILE_FILTER, options={"HIDDEN"})

    @reports_errors
    def execute(self, context):
        from .. import api
        from ..scene import material

        reading = api.ReadingOptions(self.grid or None, None, self.shape or None, self.dtype or None, self.nan_as_zero,
                                     self.crop or None)  # fmt: skip
        obj = api.import_volume(self.filepath, reading=reading)
        props = context.scene.viewsel
        material.apply_preset(obj, props.preset, props.preset_parameter)
        self.report({"INFO"}, f"Imported {obj.name} ({obj.data.filepath})")
        return {"FINISHED"}


classes = (VIEWSEL_OT_import_volume,)
