# SPDX-License-Identifier: GPL-3.0-or-later
"""The list of scored views, sortable by each measure."""

import bpy
from bpy.props import BoolProperty, EnumProperty

from ..core.view_measure import VIEW_MEASURES

# Rank, each view measure (``core.view_measure``: highest first), region.
_SORT_ITEMS = (
    ("RANK", "Rank", "Representatives first, best first"),
    *[(m.name.upper(), m.label, m.ranking) for m in VIEW_MEASURES],
    ("REGION", "Region", "By region"),
)
_KEYS = {
    "RANK": lambda v: (v.rank == 0, v.rank, -v.entropy),
    **{m.name.upper(): lambda v, name=m.name: -getattr(v, name) for m in VIEW_MEASURES},
    "REGION": lambda v: (v.region, v.rank == 0, -v.entropy),
}


class VIEWSEL_UL_views(bpy.types.UIList):
    """Rank, view measures and region of each view, and what each camera adds"""

    sort_key: EnumProperty(name="Sort By", items=_SORT_ITEMS, default="RANK")
    only_representatives: BoolProperty(name="Representatives Only", default=False)

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"#{item.rank}" if item.rank else "", icon="CAMERA_DATA" if item.rank else "BLANK1")
        for measure in VIEW_MEASURES:
            row.label(text=measure.shown(getattr(item, measure.name), measure.digits - 1))
        row.label(text=f"R{item.region}")
        row.label(text=f"+{item.adds:.0%}" if item.adds >= 0 else "")

    def draw_filter(self, context, layout):
        row = layout.row(align=True)
        row.prop(self, "sort_key", text="")
        row.prop(self, "only_representatives", text="", icon="CAMERA_DATA")

    def filter_items(self, context, data, propname):
        views = getattr(data, propname)
        flags = [self.bitflag_filter_item if (v.rank or not self.only_representatives) else 0 for v in views]
        key = _KEYS[self.sort_key]
        order = sorted(range(len(views)), key=lambda i: (key(views[i]), i))
        new_order = [0] * len(views)
        for position, i in enumerate(order):
            new_order[i] = position
        return flags, new_order


classes = (VIEWSEL_UL_views,)
