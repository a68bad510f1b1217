# SPDX-License-Identifier: GPL-3.0-or-later
"""Settings and stored results: one PointerProperty ``Scene.viewsel``, plus the add-on preferences.

NOTE: no ``from __future__ import annotations`` here: bpy reads the property annotations at class
creation and needs them to be real objects, not strings.
"""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

ADDON_PACKAGE = __package__.rpartition(".")[0]  # "blender_viewsel", or "bl_ext.<repo>.blender_viewsel"

VIEW_COUNTS = (
    ("octahedron:1", "32 views", "Octahedron subdivided once"),
    ("icosahedron:1", "80 views", "Icosahedron subdivided once"),
    ("octahedron:2", "128 views", "Octahedron subdivided twice (the method's default)"),
    ("icosahedron:2", "320 views", "Icosahedron subdivided twice"),
    ("octahedron:3", "512 views", "Octahedron subdivided three times"),
    ("icosahedron:3", "1280 views", "Icosahedron subdivided three times"),
)
PRESET_ITEMS = (
    ("ramp", "Ramp", "Opacity grows linearly with the value"),
    ("tent", "Tent", "One band of values around the parameter"),
    ("step", "Step", "Everything above the parameter, opaque"),
    ("high", "High", "A ramp starting at the parameter"),
    ("opaque", "Opaque", "Every voxel opaque"),
)


def _on_active_view(self, context):
    # Clicking a row in the list looks through that view.
    from . import viewport

    viewport.look_through(context, self.active_index)


class ViewselViewItem(bpy.types.PropertyGroup):
    """One scored view, as listed in the sidebar."""

    __slots__ = ()
    index: IntProperty(name="View", description="Index of the view on the view sphere")
    rank: IntProperty(name="Rank", description="Rank of the region's representative (0: not a representative)")
    entropy: FloatProperty(name="Entropy", description="View entropy in bits: higher is better", precision=4)
    likelihood: FloatProperty(name="Likelihood", description="Fraction of views that look alike", precision=3)
    instability: FloatProperty(
        name="Instability", description="Largest JS distance to a neighbouring view (-1: none)", precision=4
    )
    region: IntProperty(name="Region", description="The view's region (partition) of the view sphere")
    direction: FloatVectorProperty(name="Direction", size=3, description="Object-space direction toward the camera")


class ViewselSettings(bpy.types.PropertyGroup):
    """Evaluation settings and the last result of a scene."""

    __slots__ = ()
    # -- evaluation settings
    sphere: EnumProperty(name="Views", items=VIEW_COUNTS, default="octahedron:2", description="Candidate views")
    partitions: IntProperty(name="Regions", default=5, min=1, max=64, description="Number of view regions K")
    bins: IntProperty(name="Bins", default=256, min=2, max=65536, description="Histogram bins for value information")
    opacity_threshold: FloatProperty(
        name="Opacity Threshold", default=1e-3, min=0.0, max=1.0, precision=4,
        description="Voxels less opaque than this take no part in the scores",
    )  # fmt: skip
    likelihood_threshold: FloatProperty(
        name="Likelihood Threshold", default=0.0, min=0.0, max=2.0, precision=4,
        description="JS distance (bits) under which two views look alike (0: the 10th percentile)",
    )  # fmt: skip
    representative: EnumProperty(
        name="Representative",
        items=(
            ("entropy", "Best", "The region's highest-entropy view"),
            ("likely", "Typical", "The region's most likely view"),
            ("unlikely", "Rare", "The region's least likely view"),
        ),
        default="entropy",
    )
    importance_path: StringProperty(
        name="Importance", subtype="FILE_PATH", description="Optional importance volume on the same grid"
    )
    importance_mode: EnumProperty(
        name="Importance Mode",
        items=(("multiply", "Multiply", "Importance multiplies noteworthiness"), ("replace", "Replace", "")),
        default="multiply",
    )
    backend: EnumProperty(
        name="Backend",
        items=(
            ("auto", "Auto", "A GPU when there is a real one, else numpy"),
            ("numpy", "CPU (numpy)", "The portable reference"),
            ("blender", "Blender GPU", "Blender's gpu module"),
            ("moderngl", "ModernGL", "A standalone OpenGL context"),
        ),
        default="auto",
    )
    max_resolution: IntProperty(
        name="Max Resolution", default=0, min=0, description="Score a copy downsampled to this longest axis (0: off)"
    )
    # -- transfer function presets
    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default="ramp")
    preset_parameter: FloatProperty(name="Parameter", default=0.5, min=0.0, max=1.0, subtype="FACTOR")
    # -- output
    map_colour: EnumProperty(
        name="Colour By",
        items=(("entropy", "Entropy", "Colour faces by view entropy"), ("region", "Region", "Colour by region")),
        default="entropy",
    )
    resolution: IntProperty(name="Resolution", default=256, min=8, max=8192, description="Still size in pixels")
    samples: IntProperty(name="Samples", default=16, min=1, max=4096, description="Cycles samples per still")
    engine: EnumProperty(
        name="Engine",
        items=(("CYCLES", "Cycles", ""), ("EEVEE", "EEVEE", "")),
        default="CYCLES",
    )
    stills_dir: StringProperty(name="Folder", subtype="DIR_PATH", default="//viewsel_stills/")
    # -- the last result
    result_json: StringProperty(name="Result", description="The last result (JSON)", options={"HIDDEN"})
    result_object: PointerProperty(type=bpy.types.Object, name="Volume", description="The volume that was scored")
    views: CollectionProperty(type=ViewselViewItem)
    active_index: IntProperty(name="Active View", default=-1, update=_on_active_view)
    look_through_on_click: BoolProperty(
        name="Look Through on Click", default=True, description="Clicking a view looks through it in the viewport"
    )


class ViewselPreferences(bpy.types.AddonPreferences):
    """Where imported volumes are written while the .blend is unsaved."""

    bl_idname = ADDON_PACKAGE
    __slots__ = ()
    cache_dir: StringProperty(
        name="Volume Cache Folder",
        subtype="DIR_PATH",
        description="Folder for .vdb files converted from other formats when the .blend is not saved yet "
        "(empty: the add-on's user folder)",
    )

    def draw(self, context):
        self.layout.prop(self, "cache_dir")


def register_properties():
    bpy.types.Scene.viewsel = PointerProperty(type=ViewselSettings)


def unregister_properties():
    if "viewsel" in bpy.types.Scene.bl_rna.properties:  # not there when register() failed before it
        del bpy.types.Scene.viewsel


classes = (ViewselViewItem, ViewselSettings, ViewselPreferences)
