# SPDX-License-Identifier: GPL-3.0-or-later
"""GLSL shared by the GL backends; ``load`` resolves ``#include "name"`` lines from this folder."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

_HERE = Path(__file__).resolve().parent
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.MULTILINE)


@cache
def load(name: str) -> str:
    """The text of shader ``name`` with its includes inlined (each file once)."""
    seen: set[str] = set()

    def expand(file: str) -> str:
        if file in seen:
            return ""
        seen.add(file)
        text = (_HERE / file).read_text(encoding="utf-8")
        return _INCLUDE.sub(lambda m: expand(m.group(1)), text)

    return expand(name)
