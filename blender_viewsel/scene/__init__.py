# SPDX-License-Identifier: GPL-3.0-or-later
"""bpy adapters: volume objects and .vdb files, the transfer function as nodes, cameras, maps, stills."""

ADDON_PACKAGE = __package__.rpartition(".")[0]  # "blender_viewsel", or "bl_ext.<repo>.blender_viewsel"
