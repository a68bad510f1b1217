# SPDX-License-Identifier: GPL-3.0-or-later
"""Time series of volumes (placeholder until the time-varying work lands)."""

from __future__ import annotations


def is_series(path: str, grid: str | None = None) -> bool:
    return False
