# SPDX-License-Identifier: GPL-3.0-or-later
"""Sidebar panels and lists (3D viewport > sidebar > ViewSel)."""
