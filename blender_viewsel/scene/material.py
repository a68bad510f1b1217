# SPDX-License-Identifier: GPL-3.0-or-later
"""The transfer function as a material: grid value -> Map Range -> Color Ramps -> Principled Volume.

Two ramps read the normalised value. The transfer function's ramp: its alpha is the opacity of one
voxel, the only thing scoring reads (its colours stay white). Density is -ln(1 - alpha) / voxel size,
so light crossing one voxel keeps exactly 1 - alpha of itself and a longer path follows Beer-Lambert,
as in the scoring's sweep. The colour ramp (a look's colour map, ``core.looks``) gives the colour
the volume scatters and glows with; the glow is the density times the look's glow factor, so a look
of glow 1 shows without lights and a lit look (glow near 0) shows its lights' shading.
"""

from __future__ import annotations

import math

import bpy

from ..core.errors import ViewselError

RAMP = "ViewSel Transfer Function"
MAP_RANGE = "ViewSel Value Range"
DENSITY = "ViewSel Density"
COLOUR = "ViewSel Colour"
GLOW = "ViewSel Glow"
ATTRIBUTE = "ViewSel Grid"
LUT_POINTS = 256
MAX_RAMP_POINTS = 32  # Blender's limit on Color Ramp elements
MAX_ALPHA = 0.9999  # alpha 1 would be an infinite density


def use_nodes(owner) -> None:
    """Give a material or world its node tree."""
    # NOTE: 5.0 always has one and deprecates use_nodes; 4.5 needs it set.
    if bpy.app.version < (5, 0, 0):
        owner.use_nodes = True


def build_material(name: str, grid: str, value_range, voxel_size: float) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    use_nodes(material)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    output = nodes.new("ShaderNodeOutputMaterial")
    output.location = (900, 0)
    volume = nodes.new("ShaderNodeVolumePrincipled")
    volume.location = (650, 0)
    # The density input alone sets the density: an attribute here would multiply it again.
    volume.inputs["Density Attribute"].default_value = ""
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.name = attribute.label = ATTRIBUTE
    attribute.attribute_type = "GEOMETRY"
    attribute.attribute_name = grid
    attribute.location = (-650, 0)
    map_range = nodes.new("ShaderNodeMapRange")
    map_range.name = map_range.label = MAP_RANGE
    map_range.clamp = True
    map_range.inputs["From Min"].default_value, map_range.inputs["From Max"].default_value = value_range
    map_range.location = (-450, 0)
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.name = ramp.label = RAMP
    ramp.location = (-250, -150)
    # density = -ln(1 - min(alpha, MAX_ALPHA)) / voxel size: the optical depth of one voxel per unit length.
    capped = _math(nodes, "MINIMUM", (None, MAX_ALPHA), (0, -300))
    transmitted = _math(nodes, "SUBTRACT", (1.0, None), (150, -300))
    depth = _math(nodes, "LOGARITHM", (None, math.e), (300, -300))
    density = _math(nodes, "MULTIPLY", (None, -1.0 / voxel_size), (450, -300))
    density.name = density.label = DENSITY
    links.new(attribute.outputs["Fac"], map_range.inputs["Value"])
    links.new(map_range.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Alpha"], capped.inputs[0])
    links.new(capped.outputs["Value"], transmitted.inputs[1])
    links.new(transmitted.outputs["Value"], depth.inputs[0])
    links.new(depth.outputs["Value"], density.inputs[0])
    links.new(density.outputs["Value"], volume.inputs["Density"])
    links.new(volume.outputs["Volume"], output.inputs["Volume"])
    fill_ramp(ramp, ((0.0, 0.0), (1.0, 1.0)))
    _add_colour_nodes(material.node_tree)
    return material


def _add_colour_nodes(tree) -> tuple:
    """The colour ramp (colour and glow colour) and the glow factor (density times it: the glow's strength)."""
    nodes, links = tree.nodes, tree.links
    map_range, density = nodes[MAP_RANGE], nodes[DENSITY]
    volume = next(n for n in nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    colour = nodes.new("ShaderNodeValToRGB")
    colour.name = colour.label = COLOUR
    colour.location = (-250, 150)
    glow = _math(nodes, "MULTIPLY", (None, 1.0), (450, -480))
    glow.name = glow.label = GLOW
    links.new(map_range.outputs["Result"], colour.inputs["Fac"])
    links.new(colour.outputs["Color"], volume.inputs["Color"])
    links.new(colour.outputs["Color"], volume.inputs["Emission Color"])
    links.new(density.outputs["Value"], glow.inputs[0])
    links.new(glow.outputs["Value"], volume.inputs["Emission Strength"])
    return colour, glow


def _math(nodes, operation: str, constants, location):
    """A Math node; ``constants`` gives each of its two inputs a value, or None where a link goes."""
    node = nodes.new("ShaderNodeMath")
    node.operation = operation
    for socket, value in zip(node.inputs, constants, strict=False):
        if value is not None:
            socket.default_value = value
    node.location = location
    return node


def assign(obj, grid: str, value_range, voxel_size: float) -> bpy.types.Material:
    material = build_material(f"{obj.name} Transfer Function", grid, value_range, voxel_size)
    obj.data.materials.clear()
    obj.data.materials.append(material)
    return material


def fill_ramp(ramp_node, points) -> None:
    """Set the transfer function's ramp to ``(position, opacity)`` points (resampled when there are too many).

    Its colours are white: the colour ramp colours the volume, this one only gives the opacity.
    """
    points = sorted((float(p), float(a)) for p, a in points)
    if len(points) > MAX_RAMP_POINTS:
        import numpy as np

        positions, alphas = zip(*points, strict=True)
        grid = np.linspace(0.0, 1.0, MAX_RAMP_POINTS)
        points = list(zip(grid.tolist(), np.interp(grid, positions, alphas).tolist(), strict=True))
    _set_elements(ramp_node, [(position, (1.0, 1.0, 1.0, alpha)) for position, alpha in points])


def _set_elements(ramp_node, elements) -> None:
    """A linear RGB ramp with exactly ``elements``: (position, RGBA), sorted by position."""
    ramp = ramp_node.color_ramp
    ramp.interpolation = "LINEAR"
    ramp.color_mode = "RGB"
    existing = ramp.elements
    while len(existing) > 1:
        existing.remove(existing[-1])
    # Positions first (elements keep themselves sorted), then colours.
    existing[0].position = elements[0][0]
    for position, _ in elements[1:]:
        existing.new(position)
    for element, (_, rgba) in zip(existing, elements, strict=True):
        element.color = rgba


def ramp_points(ramp_node) -> list[tuple[float, float]]:
    """The (position, opacity) elements of the transfer function's ramp."""
    return [(e.position, e.color[3]) for e in ramp_node.color_ramp.elements]


def colour_nodes(obj) -> tuple:
    """(colour ramp, glow factor) of a volume's transfer-function material; added to one made before them."""
    ramp, _ = find_nodes(obj)
    nodes = ramp.id_data.nodes
    colour, glow = nodes.get(COLOUR), nodes.get(GLOW)
    if colour is not None and glow is not None:
        return colour, glow
    if nodes.get(MAP_RANGE) is None or nodes.get(DENSITY) is None:
        raise ViewselError(f"the material of volume {obj.name!r} is not the add-on's: a look cannot colour it")
    for node in (colour, glow):
        if node is not None:
            nodes.remove(node)
    return _add_colour_nodes(ramp.id_data)


def apply_colours(obj, look) -> None:
    """The look's colour map over the values the opacity shows, its glow and its scattering direction."""
    colour, glow = colour_nodes(obj)
    ramp, _ = find_nodes(obj)
    stops = look.ramp_stops(ramp_points(ramp))
    _set_elements(colour, [(position, (*rgb, 1.0)) for position, rgb in stops])
    glow.inputs[1].default_value = look.glow
    volume = next(n for n in glow.id_data.nodes if n.bl_idname == "ShaderNodeVolumePrincipled")
    volume.inputs["Anisotropy"].default_value = look.anisotropy


def volume_material(obj):
    """The material a volume object renders with: its first slot's (None: Blender's default volume material)."""
    slots = getattr(obj, "material_slots", ())
    return slots[0].material if len(slots) and slots[0].material is not None else None


def own_material(obj):
    """The add-on's transfer-function material of ``obj`` (the first slot's, made by ``build_material``), or None."""
    found = volume_material(obj)
    tree = None if found is None else found.node_tree
    if tree is None or tree.nodes.get(RAMP) is None or tree.nodes.get(MAP_RANGE) is None:
        return None
    return found


def is_own(obj) -> bool:
    return own_material(obj) is not None


def find_nodes(obj):
    """(ramp node, map range node) of a volume object's transfer-function material, or a clear error.

    Only the add-on's own material: a material made elsewhere is read for scoring (``shader_tree``) but never
    changed.
    """
    found = own_material(obj)
    if found is not None:
        return found.node_tree.nodes[RAMP], found.node_tree.nodes[MAP_RANGE]
    other = volume_material(obj)
    if other is None:
        raise ViewselError(f"volume {obj.name!r} has no material (it is scored as Blender renders it: with its default "
                           "volume material); Apply Preset in the panel asks before giving it the add-on's "
                           "transfer-function material")  # fmt: skip
    raise ViewselError(
        f"material {other.name!r} of volume {obj.name!r} was not made by this add-on: it is scored as its nodes say, "
        "and left as it is (presets and looks change only the add-on's own transfer-function material: Apply "
        "Preset in the panel asks before putting one in its slot; the Transfer Function override scores it with "
        "another)"
    )


def transfer_function(obj):
    """The TransferFunction the object renders with: its ramp's alpha, over its Map Range's values."""
    from ..core.transfer_function import TransferFunction

    ramp, map_range = find_nodes(obj)
    if map_range is not None:
        value_range = (map_range.inputs["From Min"].default_value, map_range.inputs["From Max"].default_value)
    else:
        value_range = tuple(obj.get("viewsel_range", (0.0, 1.0)))
    lo, hi = (float(v) for v in value_range)
    if not hi > lo:
        raise ViewselError(f"the Map Range of volume {obj.name!r} maps {lo:g}..{hi:g}: From Max must exceed From Min")
    positions = [i / (LUT_POINTS - 1) for i in range(LUT_POINTS)]
    alphas = [min(max(ramp.color_ramp.evaluate(t)[3], 0.0), 1.0) for t in positions]
    if max(alphas) <= 0.0:
        raise ViewselError(f"the transfer function of volume {obj.name!r} makes everything transparent")
    spec = "ramp:" + ",".join(f"{e.position:.4g}:{e.color[3]:.4g}" for e in ramp.color_ramp.elements)
    return TransferFunction(tuple(zip(positions, alphas, strict=True)), (lo, hi), spec=spec)


def apply_preset(obj, name: str, parameter: float | None = None, look: str | None = None) -> None:
    """Fill the transfer function's ramp from preset ``name``, and colour it with ``look`` (None: the default look).

    Only the material: ``scene.looks.apply_look`` sets the rest of a look (lights, world, render settings).
    """
    from ..core.looks import DEFAULT_LOOK, LOOKS
    from ..core.transfer_function import PRESETS

    if name not in PRESETS:
        raise ViewselError(f"unknown transfer-function preset {name!r}")
    if (look or DEFAULT_LOOK) not in LOOKS:
        raise ViewselError(f"unknown look {look!r} (known: {', '.join(LOOKS)})")
    ramp, _ = find_nodes(obj)
    fill_ramp(ramp, PRESETS[name](parameter))
    apply_colours(obj, LOOKS[look or DEFAULT_LOOK])
