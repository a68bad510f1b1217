# SPDX-License-Identifier: GPL-3.0-or-later
"""Settings and stored results: one PointerProperty ``Scene.viewsel``, plus the add-on preferences.

The properties of the options (``core.settings``) are generated from their one description
(``blender_property``, ``with_options``); those of the result and the panel's own are written out here.
An option's error names it by its label, as the panel shows it (``options_named_as_shown``).

NOTE: no ``from __future__ import annotations`` here: bpy reads the property annotations at class
creation and needs them to be real objects, not strings.
"""

import contextlib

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

from ..core.options import Option, OptionError
from ..core.settings import LookOptions, PresetOptions, Settings, StillsOptions, TourOptions, ViewOptions
from ..core.view_measure import VIEW_MEASURES
from . import ADDON_PACKAGE

# ----------------------------------------------------------------------------- from the options' description


def _description(option: Option) -> str:
    text = option.help[:1].upper() + option.help[1:]
    if option.unit:
        text += f", in {option.unit}"
    if option.default is None:
        spelled = "empty" if option.automatic == "" else f"{option.automatic:g}"
        text += f" ({spelled}: {option.automatic_means})" if option.automatic_means else f" ({spelled}: automatic)"
    return text


def _bounds(option: Option) -> dict:
    """Blender's hard limits from the option's closed bounds; its ``automatic`` value stays inside them."""
    bounds = {}
    if option.minimum is not None:
        low = option.minimum if option.automatic is None else min(option.minimum, option.automatic)
        bounds["min"] = option.kind(low)
    if option.maximum is not None:
        bounds["max"] = option.kind(option.maximum)
    return bounds


def blender_property(option: Option):
    """The Blender property of an option: its label, help, default, range and choices (None as ``automatic``)."""
    if option.default is None and option.automatic is None:
        raise ValueError(f"option {option.name!r} is automatic by default but says no way to store that")
    default = option.automatic if option.default is None else option.default
    common = {"name": option.label, "description": _description(option), "default": default}
    if option.choices:
        return EnumProperty(items=enum_items(option), **common, **option.ui)
    if option.kind is bool:
        return BoolProperty(**common, **option.ui)
    if option.kind is str:
        return StringProperty(**common, **option.ui)
    number = IntProperty if option.kind is int else FloatProperty
    return number(**common, **{**_bounds(option), **option.ui})


def panel_options(*option_classes) -> tuple[Option, ...]:
    """The options of these classes that the panel shows (``Option.panel``)."""
    return tuple(o for cls in option_classes for o in cls.described() if o.panel)


def with_options(*options: Option):
    """Class decorator: add a generated property per option to a PropertyGroup or operator."""

    def add(cls):
        own = cls.__dict__.get("__annotations__", {})
        generated = {option.name: blender_property(option) for option in options}
        if generated.keys() & own.keys():
            raise ValueError(f"{cls.__name__} writes out generated properties: {sorted(generated.keys() & own.keys())}")
        cls.__annotations__ = {**generated, **own}
        return cls

    return add


def enum_items(option: Option) -> tuple:
    """(value, label, help) of each choice: the items of an EnumProperty."""
    return tuple((choice.value, choice.label, choice.help) for choice in option.choices)


@contextlib.contextmanager
def options_named_as_shown():
    """An option's error raised inside names the option by its label ("Regions"), as the panel shows it."""
    try:
        yield
    except OptionError as error:
        raise error.named(lambda option: option.label) from None


PRESET_ITEMS = enum_items(PresetOptions.described_option("preset"))


# ----------------------------------------------------------------------------- the scene's settings and results


def _on_active_view(self, context):
    # Clicking a row in the list looks through that view.
    from . import viewport

    viewport.look_through(context, self.active_index)


def with_view_measures(cls):
    """Class decorator: a FloatProperty per view measure (``core.view_measure``), -1 for a view that has none."""
    generated = {
        m.name: FloatProperty(name=m.label, description=m.help + (" (-1: none)" if m.may_be_none else ""),
                              precision=m.digits)
        for m in VIEW_MEASURES
    }  # fmt: skip
    cls.__annotations__ = {**generated, **cls.__dict__.get("__annotations__", {})}
    return cls


@with_view_measures
class ViewselViewItem(bpy.types.PropertyGroup):
    """One scored view, as listed in the sidebar (its view measures' properties are generated)."""

    __slots__ = ()
    index: IntProperty(name="View", description="Index of the view on the view sphere")
    rank: IntProperty(name="Rank", description="Rank of the region's representative (0: not a representative)")
    region: IntProperty(name="Region", description="The view's region (partition) of the view sphere")
    direction: FloatVectorProperty(name="Direction", size=3, description="Object-space direction toward the camera")
    adds: FloatProperty(
        name="Adds", description="A representative's share of what all views see that those ranked before it miss "
        "(-1: not a representative, or no coverage)", precision=3,
    )  # fmt: skip


class OnEveryScene:
    """Mixin of a PropertyGroup that every Scene has as ``Scene.<scene_attribute>`` while it is registered."""

    __slots__ = ()
    scene_attribute = ""

    @classmethod
    def register(cls):
        setattr(bpy.types.Scene, cls.scene_attribute, PointerProperty(type=cls))

    @classmethod
    def unregister(cls):
        delattr(bpy.types.Scene, cls.scene_attribute)


@with_options(*panel_options(ViewOptions, Settings, PresetOptions, LookOptions, StillsOptions, TourOptions))
class ViewselSettings(OnEveryScene, bpy.types.PropertyGroup):
    """Evaluation settings and the last result of a scene (``Scene.viewsel``; the options' properties are generated)."""

    __slots__ = ()
    scene_attribute = "viewsel"
    importance_path: StringProperty(
        name="Importance", subtype="FILE_PATH", description="Optional importance volume on the same grid"
    )
    tf_override: StringProperty(
        name="Override",
        description="Score with this transfer function instead of the material's: V:A,V:A,... over [0, 1] or a "
        "preset (ramp, tent:0.6, step:0.5, high:0.5); empty: read it from the material",
    )
    tf_override_range: StringProperty(
        name="Override Range",
        description="LO,HI: the data values the override maps to 0 and 1 (empty: the grid's min and max)",
    )
    map_colour: EnumProperty(
        name="Colour By",
        items=(("entropy", "Entropy", "Colour faces by view entropy"), ("region", "Region", "Colour by region")),
        default="entropy",
    )
    stills_dir: StringProperty(name="Folder", subtype="DIR_PATH", default="//viewsel_stills/")
    # -- the last result
    result_json: StringProperty(name="Result", description="The last result (JSON)", options={"HIDDEN"})
    coverage_text: StringProperty(name="Coverage", description="What the last result's cameras see together",
                                  options={"HIDDEN"})  # fmt: skip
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


classes = (ViewselViewItem, ViewselSettings, ViewselPreferences)
