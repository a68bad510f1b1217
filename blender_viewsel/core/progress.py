# SPDX-License-Identifier: GPL-3.0-or-later
"""Long work as generators: they yield how far they are and return their result.

The CLI and background scripts drain them with ``run``; the Blender operator
steps them from a modal timer, so the UI stays live and Esc can stop them.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass


@dataclass(frozen=True)
class Progress:
    fraction: float
    message: str


def run(generator: Generator):
    """Drain a generator and return what it returns (the background path)."""
    while True:
        try:
            next(generator)
        except StopIteration as stop:
            return stop.value


def relay(steps: Generator, transform):
    """Pass on what ``steps`` yields, through ``transform``, and return what it returns (for ``yield from``)."""
    while True:
        try:
            value = next(steps)
        except StopIteration as stop:
            return stop.value
        yield transform(value)
