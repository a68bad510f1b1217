# SPDX-License-Identifier: GPL-3.0-or-later
"""Fixtures every tier shares."""

from __future__ import annotations

import builtins

import pytest


@pytest.fixture
def hide_module(monkeypatch):
    """``hide_module("nrrd")``: importing that module raises ModuleNotFoundError, as if not installed."""
    real_import = builtins.__import__

    def hide(name: str) -> None:
        def fake_import(wanted, *args, **kwargs):
            if wanted == name:
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return real_import(wanted, *args, **kwargs)

        monkeypatch.setattr(builtins, "__import__", fake_import)

    return hide
