# SPDX-License-Identifier: GPL-3.0-or-later
"""Read a volume's material as Blender renders it: its density as a function of the grid value.

From the Material Output's Volume socket back to the grid attribute, through Math, Map Range, Clamp,
Color Ramp, Float Curve, Mix, Value, Reroute and node groups, to the extinction of Principled Volume,
Volume Absorption, Volume Scatter, Add Shader and Mix Shader (``core.density`` holds the arithmetic).
Each socket is evaluated on an array of grid values at once. What cannot be followed (a texture, a
node it does not know, a second grid) raises one error naming the node and the material, and the way
out: an explicit transfer function (the panel's override, ``--tf`` headless).

A volume with no material renders, in Cycles and EEVEE alike, with Blender's default volume material:
a Principled Volume of density 1 reading the grid "density" (``material_default_volume_init``,
Cycles' ``default_volume``): that is read here the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import density as curve
from ..core.errors import ViewselError
from .material import volume_material

WAY_OUT = (
    "score it with an explicit transfer function instead: the Transfer Function override in the ViewSel panel, "
    "or --tf (with --object) headless"
)
DEFAULT_MATERIAL = "Blender's default volume material"
_CONSTANT_NODES = ("ShaderNodeValue",)


@dataclass(frozen=True)
class ShaderDensity:
    """What a material makes of its grid: the ``grid`` read, and the ``density`` (per object unit) at ``values``."""

    material: str
    grid: str
    values: np.ndarray
    density: np.ndarray


class _Reader:
    """One walk of a material's node tree over the grid values ``values_of(grid)`` gives (float64, (N,))."""

    def __init__(self, material_name: str, grids, values_of):
        self.material = material_name
        self.grids = tuple(grids)
        self.values_of = values_of
        self.grid = None
        self.values = None

    def fail(self, node, why: str):
        where = f"node {node.name!r} ({node.bl_label})" if node is not None else "its Volume output"
        raise ViewselError(f"cannot read the volume shader of material {self.material!r}: {where} {why}; {WAY_OUT}")

    def read_grid(self, name: str, node) -> np.ndarray:
        """The grid values, reading grid ``name``: one grid per material."""
        if name not in self.grids:
            have = ", ".join(repr(g) for g in self.grids) or "none"
            self.fail(node, f"reads the attribute {name!r}, which is not a grid of the volume (its grids: {have})")
        if self.grid is None:
            self.grid, self.values = name, np.asarray(self.values_of(name), dtype=np.float64)
        elif name != self.grid:
            self.fail(node, f"mixes in a second grid, {name!r}, besides {self.grid!r}")
        return self.values

    # -- numbers and colours

    def socket(self, socket, frames=()) -> np.ndarray:
        """An input socket's value: a number (scalar or (N,)) or a colour or vector ((3,) or (N, 3))."""
        link = next((link for link in socket.links if not link.is_muted and link.is_valid), None)
        if link is None:
            value = getattr(socket, "default_value", 0.0)
            return np.asarray(tuple(value)[:3] if socket.type in ("RGBA", "VECTOR") else value, dtype=np.float64)
        value = self.output(link.from_node, link.from_socket, frames)
        return _converted(value, link.from_socket.type, socket.type)

    def number(self, socket, frames=()) -> np.ndarray:
        return _converted(self.socket(socket, frames), socket.type, "VALUE")

    def colour(self, socket, frames=()) -> np.ndarray:
        return _converted(self.socket(socket, frames), socket.type, "RGBA")

    def output(self, node, socket, frames) -> np.ndarray:
        """The value of ``node``'s output ``socket``."""
        passed = self.passed(node, socket, frames, self.socket)
        if passed is not None:
            return passed
        kind = node.bl_idname
        reader = _NUMBER_NODES.get(kind)
        if reader is None:
            self.fail(node, "is a node the transfer-function reader cannot follow" + _why_not(kind))
        return reader(self, node, socket, frames)

    def passed(self, node, socket, frames, follow):
        """What a reroute, muted node, group or group input passes on to ``socket`` (None: not one of those)."""
        if node.bl_idname == "NodeReroute":
            return follow(node.inputs[0], frames)
        if node.mute:
            inner = next((link.from_socket for link in node.internal_links if link.to_socket == socket), None)
            return follow(inner, frames) if inner is not None else _zero(socket)
        if node.bl_idname == "ShaderNodeGroup":
            if node.node_tree is None:
                self.fail(node, "is a node group with no tree")
            out = next((n for n in node.node_tree.nodes if n.bl_idname == "NodeGroupOutput" and n.is_active_output),
                       None)  # fmt: skip
            inner = None if out is None else next((s for s in out.inputs if s.identifier == socket.identifier), None)
            return _zero(socket) if inner is None else follow(inner, (*frames, node))
        if node.bl_idname == "NodeGroupInput":
            if not frames:
                self.fail(node, "is a group input outside a group")
            outer = frames[-1]
            source = next((s for s in outer.inputs if s.identifier == socket.identifier), None)
            return _zero(socket) if source is None else follow(source, frames[:-1])
        return None

    # -- shaders: their extinction per unit length

    def extinction(self, socket, frames=()) -> np.ndarray:
        link = next((link for link in socket.links if not link.is_muted and link.is_valid), None)
        if link is None:
            return np.zeros(())
        node = link.from_node
        passed = self.passed(node, link.from_socket, frames, self.extinction)
        if passed is not None:
            return passed
        reader = _SHADER_NODES.get(node.bl_idname)
        if reader is None:
            self.fail(node, "is not a volume shader the transfer-function reader knows" + _why_not(node.bl_idname))
        return reader(self, node, frames)


def _zero(socket) -> np.ndarray:
    return np.zeros(3) if socket is not None and socket.type in ("RGBA", "VECTOR") else np.zeros(())


def _converted(value, from_type: str, to_type: str) -> np.ndarray:
    """Blender's implicit conversion between a number and a colour or vector."""
    value = np.asarray(value, dtype=np.float64)
    is_triple = value.ndim >= 1 and value.shape[-1] == 3 and from_type in ("RGBA", "VECTOR")
    if to_type in ("RGBA", "VECTOR"):
        return value if is_triple else np.stack([value] * 3, axis=-1)
    if not is_triple:
        return value
    return curve.grey(value) if from_type == "RGBA" else value.mean(axis=-1)


def _why_not(kind: str) -> str:
    if "Tex" in kind:
        return " (a texture varies over space, not with the grid value)"
    if kind in ("ShaderNodeTexCoord", "ShaderNodeNewGeometry", "ShaderNodeObjectInfo", "ShaderNodeMapping"):
        return " (it depends on the position, not on the grid value)"
    return ""


# ----------------------------------------------------------------------------- the nodes


def _attribute(reader, node, socket, frames):
    if node.attribute_type != "GEOMETRY":
        reader.fail(node, f"reads a {node.attribute_type.lower()} attribute, not a grid")
    if socket.identifier == "Alpha":
        return np.ones(())
    return reader.read_grid(node.attribute_name, node)


_VOLUME_INFO = {"Density": "density", "Flame": "flame", "Temperature": "temperature"}


def _volume_info(reader, node, socket, frames):
    if socket.identifier not in _VOLUME_INFO:
        reader.fail(node, f"gives {socket.name}, a colour grid: only scalar grids are scored")
    return reader.read_grid(_VOLUME_INFO[socket.identifier], node)


def _math(reader, node, socket, frames):
    if node.operation not in curve.MATH:
        reader.fail(node, f"does {node.operation.lower()}, an operation the reader does not know")
    a, b, c = (reader.number(s, frames) for s in node.inputs[:3])
    return curve.math(node.operation, a, b, c, node.use_clamp)


def _map_range(reader, node, socket, frames):
    if node.data_type != "FLOAT":
        reader.fail(node, "maps vectors: only its float mode is read")
    value, from_min, from_max, to_min, to_max, steps = (reader.number(s, frames) for s in node.inputs[:6])
    return curve.map_range(value, from_min, from_max, to_min, to_max, steps, node.interpolation_type, node.clamp)


def _clamp(reader, node, socket, frames):
    value, lo, hi = (reader.number(s, frames) for s in node.inputs[:3])
    return curve.clamp(value, lo, hi, node.clamp_type)


def _sampled(values: np.ndarray, evaluate) -> np.ndarray:
    """``evaluate`` (a Blender curve or ramp, one number at a time) at each of ``values``."""
    flat = np.atleast_1d(values)
    return np.asarray([evaluate(float(v)) for v in flat], dtype=np.float64).reshape(*np.shape(values), -1)


def _colour_ramp(reader, node, socket, frames):
    rgba = _sampled(reader.number(node.inputs["Fac"], frames), lambda t: tuple(node.color_ramp.evaluate(t)))
    return rgba[..., 3] if socket.identifier == "Alpha" else rgba[..., :3]


def _float_curve(reader, node, socket, frames):
    factor, value = reader.number(node.inputs["Factor"], frames), reader.number(node.inputs["Value"], frames)
    mapping = node.mapping
    mapping.initialize()
    curved = _sampled(value, lambda v: mapping.evaluate(mapping.curves[0], v))[..., 0]
    return curve.mix(factor, value, curved, clamp_factor=False)


def _input(node, identifier: str):
    """``node``'s input socket of ``identifier`` (the Mix node names several sockets alike: "A", "B")."""
    return next(s for s in node.inputs if s.identifier == identifier)


def _mix(reader, node, socket, frames):
    if node.data_type == "FLOAT":
        inputs = [_input(node, name) for name in ("Factor_Float", "A_Float", "B_Float")]
        return curve.mix(*(reader.number(s, frames) for s in inputs), node.clamp_factor)
    if node.data_type == "RGBA" and node.blend_type == "MIX":
        factor = reader.number(_input(node, "Factor_Float"), frames)
        a, b = reader.colour(_input(node, "A_Color"), frames), reader.colour(_input(node, "B_Color"), frames)
        result = curve.mix(factor, a, b, node.clamp_factor)
        return np.clip(result, 0.0, 1.0) if node.clamp_result else result
    reader.fail(node, f"mixes {node.data_type.lower()} with {node.blend_type.lower()}: only Mix of numbers is read")


_VECTOR_MATH = {
    "ADD": lambda a, b, s: a + b,
    "SUBTRACT": lambda a, b, s: a - b,
    "MULTIPLY": lambda a, b, s: a * b,
    "DIVIDE": lambda a, b, s: curve.math("DIVIDE", a, b, 0.0),
    "SCALE": lambda a, b, s: a * np.asarray(s)[..., None],
    "MINIMUM": lambda a, b, s: np.minimum(a, b),
    "MAXIMUM": lambda a, b, s: np.maximum(a, b),
    "ABSOLUTE": lambda a, b, s: np.abs(a),
    "LENGTH": lambda a, b, s: np.linalg.norm(a, axis=-1),
}


def _vector_math(reader, node, socket, frames):
    """Vector Math on colours and vectors that follow the grid value (a ramp's colour scaled, as Microscopy Nodes
    does); a position would come from a node the reader refuses."""
    if node.operation not in _VECTOR_MATH:
        reader.fail(node, f"does {node.operation.lower()}: only {', '.join(o.lower() for o in _VECTOR_MATH)} are read")
    a, b = (_converted(reader.socket(s, frames), s.type, "VECTOR") for s in node.inputs[:2])
    scale = reader.number(node.inputs["Scale"], frames)
    return _VECTOR_MATH[node.operation](a, b, scale)


def _value(reader, node, socket, frames):
    return np.asarray(node.outputs[0].default_value, dtype=np.float64)


def _rgb(reader, node, socket, frames):
    return np.asarray(tuple(node.outputs[0].default_value)[:3], dtype=np.float64)


_NUMBER_NODES = {
    "ShaderNodeAttribute": _attribute,
    "ShaderNodeVolumeInfo": _volume_info,
    "ShaderNodeMath": _math,
    "ShaderNodeMapRange": _map_range,
    "ShaderNodeClamp": _clamp,
    "ShaderNodeValToRGB": _colour_ramp,
    "ShaderNodeFloatCurve": _float_curve,
    "ShaderNodeMix": _mix,
    "ShaderNodeVectorMath": _vector_math,
    "ShaderNodeValue": _value,
    "ShaderNodeRGB": _rgb,
}


def _principled(reader, node, frames):
    density = reader.number(node.inputs["Density"], frames)
    attribute = node.inputs["Density Attribute"].default_value
    if attribute:
        density = density * reader.read_grid(attribute, node)
    colour_grid = node.inputs["Color Attribute"].default_value
    if colour_grid and colour_grid in reader.grids:
        reader.fail(node, f"colours by a second grid, {colour_grid!r} (its Color Attribute)")
    colour = reader.colour(node.inputs["Color"], frames)
    return curve.principled_extinction(density, colour, reader.colour(node.inputs["Absorption Color"], frames))


def _absorption(reader, node, frames):
    density = reader.number(node.inputs["Density"], frames)
    return curve.absorption_extinction(density, reader.colour(node.inputs["Color"], frames))


def _scatter(reader, node, frames):
    density = reader.number(node.inputs["Density"], frames)
    return curve.scatter_extinction(density, reader.colour(node.inputs["Color"], frames))


def _add_shader(reader, node, frames):
    return reader.extinction(node.inputs[0], frames) + reader.extinction(node.inputs[1], frames)


def _mix_shader(reader, node, frames):
    factor = np.clip(reader.number(node.inputs["Fac"], frames), 0.0, 1.0)
    first, second = reader.extinction(node.inputs[1], frames), reader.extinction(node.inputs[2], frames)
    return (1.0 - factor) * first + factor * second


def _emission(reader, node, frames):
    return np.zeros(())  # light, and nothing that hides what is behind it


_SHADER_NODES = {
    "ShaderNodeVolumePrincipled": _principled,
    "ShaderNodeVolumeAbsorption": _absorption,
    "ShaderNodeVolumeScatter": _scatter,
    "ShaderNodeAddShader": _add_shader,
    "ShaderNodeMixShader": _mix_shader,
    "ShaderNodeEmission": _emission,
}


# ----------------------------------------------------------------------------- a material


def _output_socket(material):
    tree = material.node_tree
    output = None
    if tree is not None:
        output = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    return None if output is None else output.inputs.get("Volume")


def read_density(obj, grids, values_of) -> ShaderDensity:
    """The density ``obj``'s material gives each grid value (``values_of(grid)``: the values to evaluate)."""
    material = volume_material(obj)
    if material is None:
        return _default_density(obj, grids, values_of)
    reader = _Reader(material.name, grids, values_of)
    socket = _output_socket(material)
    if socket is None or not socket.is_linked:
        raise ViewselError(
            f"material {material.name!r} of volume {obj.name!r} has nothing plugged into its Material Output's "
            f"Volume socket, so the volume renders nothing: plug a volume shader in (a Principled Volume), or {WAY_OUT}"
        )
    extinction = reader.extinction(socket)
    if reader.grid is None:
        raise ViewselError(
            f"the volume shader of material {material.name!r} does not read any grid of volume {obj.name!r}, so "
            f"nothing of it renders (Cycles bounds a volume by the grids its shader reads); {WAY_OUT}"
        )
    return ShaderDensity(material.name, reader.grid, reader.values, np.broadcast_to(extinction, reader.values.shape))


def _default_density(obj, grids, values_of) -> ShaderDensity:
    if "density" not in grids:
        have = ", ".join(repr(g) for g in grids) or "none"
        raise ViewselError(
            f"volume {obj.name!r} has no material, and {DEFAULT_MATERIAL} reads the grid 'density', which it has not "
            f"(its grids: {have}), so nothing of it renders. Add a material that reads your grid (an Attribute "
            f"node into a Principled Volume's Density), or {WAY_OUT}"
        )
    values = np.asarray(values_of("density"), dtype=np.float64)
    return ShaderDensity(DEFAULT_MATERIAL, "density", values, np.maximum(values, 0.0))


def grid_read(obj, grids) -> str:
    """The grid ``obj``'s material reads (one walk over stand-in values)."""
    return read_density(obj, grids, lambda name: curve.grid_values((0.0, 1.0), 2)).grid
