# SPDX-License-Identifier: GPL-3.0-or-later
"""Results on the bundled volumes, recorded before the refactoring of issue 9, stay as they were.

Each case in ``tests/golden/cases.json`` is a command line (run with ``--backend numpy --no-timings``
from the repository root, as it was recorded); its JSON must match ``tests/golden/<case>.json`` byte
for byte. A later numerical change may loosen this to 1e-4 on the numbers, never the structure.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blender_viewsel.cli import main

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden"
CASES = json.loads((GOLDEN / "cases.json").read_text())


@pytest.mark.parametrize("case", sorted(CASES))
def test_result_matches_the_recorded_one(case, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / f"{case}.json"
    argv = ["evaluate", *CASES[case], "--backend", "numpy", "--no-timings", "--quiet", "--json", str(out)]
    assert main(argv, log=lambda *a, **k: None) == 0
    assert out.read_text() == (GOLDEN / f"{case}.json").read_text()
