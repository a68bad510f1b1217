# SPDX-License-Identifier: GPL-3.0-or-later
"""The view-sphere map: a mesh around the volume whose faces show each view's entropy or region."""

from __future__ import annotations

import bpy
import numpy as np

from ..core import drawing, framing
from . import cameras
from . import material as material_module

PROP_MAP = "viewsel_map"
NAME = "ViewSel View Sphere"
COLOUR_ATTRIBUTE = "viewsel_colour"


def view_faces(result) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) unit triangles and (F,) the view each shows."""
    from ..core.view_sphere import parse_sphere

    directions = np.array([v.direction for v in result.views], dtype=np.float64)
    spec = str(result.settings.get("sphere", ""))
    if not spec.startswith("file:"):
        sphere = parse_sphere(spec)
        if sphere.triangles is not None and sphere.count == len(directions):
            return sphere.triangles, np.arange(len(directions))
    # A user's own directions: faces of their hull, each showing its nearest view.
    from scipy.spatial import ConvexHull

    hull = ConvexHull(directions)
    triangles = directions[hull.simplices]
    centres = triangles.mean(axis=1)
    return triangles, np.argmax(centres @ directions.T, axis=1)


def remove_map(scene) -> None:
    """Remove this scene's map and its markers (another scene's map stays)."""
    for obj in [o for o in scene.objects if PROP_MAP in o.keys()]:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0 and isinstance(data, bpy.types.Mesh):
            bpy.data.meshes.remove(data)


def _material(name: str) -> bpy.types.Material:
    material = bpy.data.materials.get(name)
    if material is not None:
        return material
    material = bpy.data.materials.new(name)
    material_module.use_nodes(material)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    output = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = COLOUR_ATTRIBUTE
    links.new(attribute.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material


def create_map(scene, obj, result, by: str = "entropy") -> bpy.types.Object:
    """Make (or replace) the view-sphere mesh, with an empty at each representative, named by rank."""
    remove_map(scene)
    volume = cameras.placed_volume(obj, result)
    # Between the volume and the cameras Create Cameras makes (a new camera's lens at the render size).
    camera_distance = framing.fit_distance(volume.radius, cameras.field_of_view(None, scene))
    radius = framing.guide_radius(volume.radius, camera_distance)
    triangles, shown = view_faces(result)
    vertices = volume.point(triangles.reshape(-1, 3), radius)
    mesh = bpy.data.meshes.new(NAME)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    mesh.update()
    colours = drawing.view_colours(result, by)[shown]
    attribute = mesh.attributes.new(COLOUR_ATTRIBUTE, "FLOAT_COLOR", "FACE")
    rgba = np.concatenate([colours, np.ones((len(colours), 1))], axis=1).astype(np.float32)
    attribute.data.foreach_set("color", rgba.ravel())
    mesh.materials.append(_material("ViewSel View Sphere"))
    sphere = bpy.data.objects.new(NAME, mesh)
    sphere[PROP_MAP] = by
    sphere.hide_render = True  # a guide for the viewport: it would hide the volume from the cameras
    sphere.display_type = "SOLID"
    sphere.show_wire = True
    collection = cameras._collection(scene)
    collection.objects.link(sphere)
    for rank, index in enumerate(result.representatives, 1):
        marker = bpy.data.objects.new(f"Rank {rank}", None)
        marker.empty_display_type = "SPHERE"
        marker.empty_display_size = 0.06 * radius
        marker.location = volume.point(result.views[index].direction, radius)
        marker[PROP_MAP] = "marker"
        marker[cameras.PROP_RANK] = rank
        marker.hide_render = True
        marker.parent = sphere
        collection.objects.link(marker)
    return sphere


def write_png(result, path, by: str = "entropy", width: int = 720):
    return drawing.write_png(path, drawing.sphere_map_image(result, width, by))
