# SPDX-License-Identifier: GPL-3.0-or-later
"""The transfer function a volume object is scored with, and giving it the add-on's own material.

Above the three rooms it joins: the object's grids (``volume``), the add-on's material (``material``) and what
any material's nodes render (``shader_tree``). The override (the panel's Transfer Function override, or
``--tf`` headless) comes first; then the add-on's own material's ramp; then the density the material renders.
"""

from __future__ import annotations

from ..core import density as curve
from ..core.errors import ViewselError
from . import material, shader_tree, volume


def object_transfer_function(obj, volumes=None, override: str = "", override_range: str = ""):
    """The TransferFunction ``obj`` is scored with over ``volumes`` (its steps, as ``volume`` reads them to score;
    None: read when needed).

    ``override`` (a ``--tf`` spec) over ``override_range`` ("LO,HI"; empty: the data's range) when given; else the
    add-on's own material's ramp; else the density the material renders, per world unit (scaled as Blender
    scales it, ``volume.density_scale``), as the opacity of a voxel of the scored grid's smallest world edge.
    """
    from ..core.formats import vdb
    from ..core.transfer_function import parse_transfer_function, parse_value_range

    if override.strip():
        return parse_transfer_function(override, parse_value_range(override_range.strip() or None))
    if material.is_own(obj) and volume.scaled_as_made(obj):
        return material.transfer_function(obj)
    volumes = volumes or [volume.read_object_volume(obj)]
    lo, hi = min(float(v.data.min()) for v in volumes), max(float(v.data.max()) for v in volumes)
    values = curve.grid_values((lo, hi))
    shaded = shader_tree.read_density(obj, vdb.list_grids(volume.vdb_path(obj)), lambda name: values)
    step = min(volumes[0].spacing)
    spec = f"material {shaded.material!r}"
    return curve.opacity_transfer_function(values, shaded.density * volume.density_scale(obj), step, spec)


def scene_transfer_function(obj, scene, volumes=None):
    """``object_transfer_function`` with the override the scene's ViewSel panel sets (none without the add-on's)."""
    props = getattr(scene, "viewsel", None)
    override, value_range = ("", "") if props is None else (props.tf_override, props.tf_override_range)
    try:
        return object_transfer_function(obj, volumes, override, value_range)
    except ViewselError as error:
        if not override.strip():
            raise
        raise ViewselError(f"the Transfer Function override: {error.message}") from None


def put_own_material(obj):
    """Put a new transfer-function material in ``obj``'s first slot, in place of the one made elsewhere (or none).

    Only after the user said so (Apply Preset asks first). The material it replaces is not changed: it keeps a
    fake user, so it stays in the file, to be put back from the material slot's list. Returns it (None: none).
    """
    data, grid = volume.object_space_volume(obj)  # the grid the material read: the new one shows the same
    lo, hi = float(data.data.min()), float(data.data.max())
    value_range = (lo, hi if hi > lo else lo + 1.0)
    made = material.build_material(f"{obj.name} Transfer Function", grid, value_range, min(data.spacing))
    replaced = obj.material_slots[0].material if len(obj.material_slots) else None
    if replaced is not None:
        replaced.use_fake_user = True
        obj.material_slots[0].material = made
    else:
        obj.data.materials.append(made)
    obj[volume.PROP_GRID], obj[volume.PROP_RANGE] = grid, value_range
    return replaced
