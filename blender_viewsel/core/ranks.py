# SPDX-License-Identifier: GPL-3.0-or-later
"""Views by their entropy rank among all the views scored: what ``--render-views 1,64,128`` renders to compare."""

from __future__ import annotations

import numpy as np

from .errors import ViewselError


def entropy_order(result) -> list[int]:
    """The views' indices from the highest entropy to the lowest (ties: the lower index first)."""
    entropy = np.array([view.entropy for view in result.views])
    return np.lexsort((np.arange(len(entropy)), -entropy)).tolist()


def views_at_ranks(result, spec: str) -> list[tuple[int, int]]:
    """(rank, view index) for each rank of ``spec`` ("1,64,128"; "last" is the worst), in the order given."""
    count = len(result.views)
    picked = []
    for item in (part.strip() for part in spec.split(",")):
        rank = count if item.lower() == "last" else int(item) if item.isdigit() else None
        if rank is None or not 1 <= rank <= count:
            raise ViewselError(
                f"--render-views takes ranks from 1 (the best) to {count} (the worst, or 'last') "
                f"separated by commas, got {item!r}"
            )
        picked.append(rank)
    order = entropy_order(result)
    return [(rank, order[rank - 1]) for rank in dict.fromkeys(picked)]
