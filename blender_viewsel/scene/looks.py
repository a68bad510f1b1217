# SPDX-License-Identifier: GPL-3.0-or-later
"""A look (``core.looks``) applied to a scene: the material's colours, lights, a world and render settings.

- **Lights**: suns in a "ViewSel Lights" collection of the scene's own, children of a rig (an Empty at
  the volume's centre) that copies the rotation of the camera it follows: each view is lit the same way.
  Applying a look again replaces them; the user's own lights are never touched.
- **World**: "ViewSel World", one per scene: the look's soft light for everything but camera rays,
  which see its backdrop (a Light Path's Is Camera Ray mixes the two). A world of the user's that it
  replaces keeps a fake user, so saving the file does not lose it.
- **Render settings**: the view transform, its contrast look, exposure, volume bounces (Cycles), volume
  shadows and froxel size (EEVEE). They stay set, for the user to edit; the stills put back only what
  they change themselves.
"""

from __future__ import annotations

import contextlib

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import framing
from ..core.colour_maps import srgb_to_linear
from ..core.errors import ViewselError
from ..core.looks import DEFAULT_LOOK, LOOKS, Look
from . import material
from .material import use_nodes

COLLECTION = "ViewSel Lights"
RIG = "ViewSel Light Rig"
WORLD = "ViewSel World"
PROP_OF = "viewsel_look_of"  # on the lights' collection and the world: the scene they belong to
PROP_LOOK = "viewsel_look"  # on the rig and the world: the look they were made for
_FOLLOW = "ViewSel Follow Camera"  # the rig's Copy Rotation constraint


def look_named(name: str | None) -> Look:
    try:
        return LOOKS[name or DEFAULT_LOOK]
    except KeyError:
        raise ViewselError(f"unknown look {name!r} (known: {', '.join(LOOKS)})") from None


def apply_look(scene, obj, name: str | None = None, camera=None) -> Look:
    """Give ``obj`` (a volume with the add-on's material) and ``scene`` the look ``name`` (None: the default).

    The lights follow ``camera`` (None: the scene's camera).
    """
    look = look_named(name)
    material.apply_colours(obj, look)
    light_scene(scene, obj, look, camera)
    return look


def light_scene(scene, obj, look: Look, camera=None) -> None:
    """The scene's part of a look: its lights around ``obj`` (following ``camera``), world and render settings."""
    set_lights(scene, look, *_bounds(obj), camera or scene.camera)
    set_world(scene, look)
    set_render_settings(scene, look)


def _bounds(obj) -> tuple[Vector, float]:
    """World centre and radius of the object's bounding box (radius 1 while its grid is not loaded)."""
    corners = np.array([tuple(obj.matrix_world @ Vector(corner)) for corner in obj.bound_box])
    centre = corners.mean(axis=0)
    radius = float(np.max(np.linalg.norm(corners - centre, axis=1)))
    return Vector(centre.tolist()), radius if radius > 0 else 1.0


# ----------------------------------------------------------------------------- lights


def lights_collection(scene):
    """This scene's lights collection, or None."""
    return next((c for c in scene.collection.children_recursive if c.get(PROP_OF) == scene.name), None)


def light_rig(scene):
    """The rig the look's lights hang from in this scene, or None."""
    collection = lights_collection(scene)
    return None if collection is None else next((o for o in collection.objects if o.get(PROP_LOOK)), None)


def remove_lights(scene) -> None:
    """Remove the look's lights (and their rig) from this scene; its collection stays, empty."""
    collection = lights_collection(scene)
    for obj in list(collection.objects) if collection is not None else ():
        data = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        if isinstance(data, bpy.types.Light) and data.users == 0:
            bpy.data.lights.remove(data)


def set_lights(scene, look: Look, centre, radius: float, camera=None) -> None:
    """Replace the scene's look lights with ``look``'s, around ``centre``, following ``camera``."""
    remove_lights(scene)
    collection = lights_collection(scene)
    if collection is None:
        collection = bpy.data.collections.new(COLLECTION)
        collection[PROP_OF] = scene.name
        scene.collection.children.link(collection)
    rig = bpy.data.objects.new(RIG, None)
    rig.empty_display_type = "ARROWS"
    rig.empty_display_size = 0.5 * radius
    rig.location = centre
    rig.rotation_mode = "QUATERNION"
    rig.rotation_quaternion = framing.look_at((0.0, -1.0, 0.0))  # as a camera in front would stand
    rig[PROP_LOOK] = look.name
    constraint = rig.constraints.new("COPY_ROTATION")
    constraint.name = _FOLLOW
    collection.objects.link(rig)
    for light in look.lights:
        data = bpy.data.lights.new(f"ViewSel {light.role.title()}", "SUN")
        data.energy = light.strength
        data.color = light.colour
        data.angle = np.radians(light.angle)
        sun = bpy.data.objects.new(data.name, data)
        direction = np.asarray(light.direction, dtype=np.float64)
        direction /= np.linalg.norm(direction)
        sun.parent = rig
        sun.matrix_parent_inverse = Matrix.Identity(4)
        sun.location = tuple(1.5 * radius * direction)
        sun.rotation_mode = "QUATERNION"
        sun.rotation_quaternion = framing.look_at(direction)  # shining from there toward the centre
        collection.objects.link(sun)
    follow(scene, camera)


def follow(scene, camera) -> None:
    """Make the scene's look lights follow ``camera`` (None: stay as they are)."""
    rig = light_rig(scene)
    if rig is not None and camera is not None and _FOLLOW in rig.constraints:
        rig.constraints[_FOLLOW].target = camera


@contextlib.contextmanager
def following(scene):
    """Whatever camera the lights follow inside the block, they follow the one they did before it afterwards."""
    rig = light_rig(scene)
    constraint = rig.constraints.get(_FOLLOW) if rig is not None else None
    before = constraint.target if constraint is not None else None
    try:
        yield
    finally:
        if constraint is not None:
            constraint.target = before


def is_lit(scene) -> bool:
    """Whether anything lights the scene for a render: a world, or a light that renders."""
    return scene.world is not None or any(o.type == "LIGHT" and not o.hide_render for o in scene.objects)


@contextlib.contextmanager
def lit(scene, obj, name: str | None = None):
    """The block renders with ``look``'s lights and world if nothing lights the scene; they go afterwards."""
    if is_lit(scene) or obj is None:
        yield
        return
    look = look_named(name)
    set_lights(scene, look, *_bounds(obj), scene.camera)
    set_world(scene, look)
    made = scene.world
    try:
        yield
    finally:
        collection = lights_collection(scene)
        remove_lights(scene)
        if collection is not None:
            bpy.data.collections.remove(collection)
        scene.world = None
        if made.users == 0:
            bpy.data.worlds.remove(made)


# ----------------------------------------------------------------------------- world and render settings


def set_world(scene, look: Look) -> bpy.types.World:
    """The scene's world becomes the look's: its soft light, and its backdrop for camera rays."""
    world = next((w for w in bpy.data.worlds if w.get(PROP_OF) == scene.name), None)
    if world is None:
        world = bpy.data.worlds.new(WORLD)
        world[PROP_OF] = scene.name
    if scene.world is not None and scene.world != world:
        scene.world.use_fake_user = True  # the user's own world survives saving without a user
    use_nodes(world)
    world[PROP_LOOK] = look.name
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    sky, backdrop = nodes.new("ShaderNodeBackground"), nodes.new("ShaderNodeBackground")
    sky.label, backdrop.label = "Soft Light", "Backdrop"
    sky.inputs["Color"].default_value = (*look.ambient_colour, 1.0)
    sky.inputs["Strength"].default_value = look.ambient
    backdrop.inputs["Color"].default_value = (*srgb_to_linear(look.backdrop).tolist(), 1.0)
    backdrop.inputs["Strength"].default_value = 1.0
    path, mix = nodes.new("ShaderNodeLightPath"), nodes.new("ShaderNodeMixShader")
    output = nodes.new("ShaderNodeOutputWorld")
    links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    links.new(sky.outputs["Background"], mix.inputs[1])
    links.new(backdrop.outputs["Background"], mix.inputs[2])
    links.new(mix.outputs["Shader"], output.inputs["Surface"])
    for node, x, y in ((path, -300, 250), (sky, -300, 0), (backdrop, -300, -150), (mix, 0, 0), (output, 200, 0)):
        node.location = (x, y)
    scene.world = world
    return world


def set_render_settings(scene, look: Look) -> None:
    """Colour management and volume settings that read well with ``look``."""
    view = scene.view_settings
    view.view_transform = look.view_transform
    with contextlib.suppress(TypeError):  # a contrast look this Blender's OpenColorIO config lacks
        view.look = look.contrast
    view.exposure = look.exposure
    scene.cycles.volume_bounces = look.volume_bounces
    eevee = scene.eevee
    eevee.use_volumetric_shadows = True
    eevee.volumetric_tile_size = "4"  # finer than the default 8 pixels: a scan's detail, not a fog's
