# SPDX-License-Identifier: GPL-3.0-or-later
"""The measures a Result gives each view, each declared once: the seam a new view measure goes in.

A ``ViewMeasure`` says what it needs and how it reduces: a sweep measure reads one view's sums
(``core.backend.ViewSummary``, which every backend streams) and adds up over a series' steps; a distance
measure reads the JS matrix between the views (``Distances``). From ``VIEW_MEASURES`` come the Result's
per-view fields (``result.ViewRecord``), the columns of the command line's table, the scene's view list
(``scene.properties``) and the panel's columns and sort keys (``ui.lists``).

A new view measure is a declaration here; a sweep measure that needs a sum the summaries do not carry yet
adds that sum to ``ViewSummary`` and to the backends that make it: the numpy backend (and its compiled
kernel), and the GLSL of the GL backends (``gpu/shaders``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import measures


@dataclass(frozen=True)
class Distances:
    """What a distance measure reads: the JS matrix (bits), each view's neighbours, the likelihood threshold."""

    js: np.ndarray
    neighbours: list[np.ndarray]
    threshold: float


@dataclass(frozen=True)
class ViewMeasure:
    """One number per view. ``label``/``help``: the panel's; ``heading``, ``width``, ``digits``: the table's
    column (the panel shows one digit fewer); ``ranking``: the panel's sort ("Highest entropy first").

    ``of_summary`` (a sweep measure) or ``of_distances`` (a distance measure) computes it; ``may_be_none``: a
    view may have none (NaN while computed, null in the JSON, "-" in the table, -1 in the scene's list).
    """

    name: str
    label: str
    help: str
    heading: str
    width: int
    digits: int
    ranking: str
    of_summary: Callable | None = None
    of_distances: Callable[[Distances], np.ndarray] | None = None
    may_be_none: bool = False

    def __post_init__(self):
        if (self.of_summary is None) == (self.of_distances is None):
            raise ValueError(f"view measure {self.name!r}: give one of of_summary and of_distances")

    def shown(self, value: float | None, digits: int | None = None) -> str:
        """The value as the table (or, with fewer ``digits``, the panel) shows it."""
        if value is None or (self.may_be_none and value < 0):
            return "-"
        return f"{value:.{self.digits if digits is None else digits}f}"


VIEW_MEASURES = (
    ViewMeasure(
        "entropy", "Entropy", "View entropy in bits: higher is better (a series: the total over its steps)",
        "entropy", 8, 4, "Highest entropy first", of_summary=lambda summary: summary.entropy,
    ),
    ViewMeasure(
        "likelihood", "Likelihood", "Fraction of views that look alike", "likely", 7, 3, "Most likely first",
        of_distances=lambda d: measures.likelihood(d.js, d.threshold),
    ),
    ViewMeasure(
        "instability", "Instability", "Largest JS distance to a neighbouring view", "unstable", 8, 4,
        "Most unstable first: good places to start exploring",
        of_distances=lambda d: measures.instability(d.js, d.neighbours), may_be_none=True,
    ),
)  # fmt: skip
SWEPT = tuple(m for m in VIEW_MEASURES if m.of_summary is not None)
FROM_DISTANCES = tuple(m for m in VIEW_MEASURES if m.of_distances is not None)
