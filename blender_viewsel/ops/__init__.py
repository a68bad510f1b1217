# SPDX-License-Identifier: GPL-3.0-or-later
"""Thin operators, one per module; each module exports ``classes``."""
