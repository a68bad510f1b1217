# SPDX-License-Identifier: GPL-3.0-or-later
"""Results on the bundled volumes stay as they were recorded: before the refactoring of issue 9, and again
when issue 20 changed how regions and representatives are chosen (k-medoids around good views, cameras chosen
for coverage) and added ``coverage`` (schema ``result/2``).

Each case in ``tests/golden/cases.json`` is a command line (run with ``--backend numpy --no-timings``
from the repository root, as it was recorded); its JSON must match ``tests/golden/<case>.json``: the
same structure, every string and integer, the same representatives and regions, and every number within
1e-4. Issue 11 (scoring near memory speed) changed the order of float32 sums (hence 1e-4, not byte for
byte), added ``settings.js_error``, and estimates the merging loss of an approximate JS matrix better
(on the tooth at its default budget the old estimate missed the exact JS by 4.1e-3 bits, the new one by
3.8e-3): where the recording's JS was not exact, the numbers read from it (likelihood, instability) may
move by that much, and the atom count with the lattice of samples, and the JS note is new.
Issue 27 made the copy scored at --max-resolution a block mean (it was a linear resampling, which skips
most voxels past a factor of two): ``tooth_small`` and ``tooth_importance`` were recorded again then.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blender_viewsel.cli import main

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden"
CASES = json.loads((GOLDEN / "cases.json").read_text())

NUMBERS = 1e-4
ADDED = {"settings.js_error", "outline"}  # keys added since the recording
JS_NOTE = "the view distances (JS) are within about"
# Where the recorded JS matrix was approximate: how far what is read from it may move (bits; views).
APPROXIMATE_JS = {"instability": 1e-2, "likelihood": 2, "atoms": None}


def differences(got, want, path: str, approximate: bool, views: int) -> list[str]:
    """Where ``got`` (this run's JSON) departs from ``want`` (the recording)."""
    if isinstance(want, dict):
        if not isinstance(got, dict):
            return [f"{path}: {got!r} is not an object"]
        extra = {k for k in got.keys() - want.keys() if f"{path}{k}" not in ADDED}
        out = (
            [f"{path}: keys {sorted(extra ^ (want.keys() - got.keys()))} differ"] if extra or want.keys() - got else []
        )
        for key in want.keys() & got.keys():
            out += differences(got[key], want[key], f"{path}{key}.", approximate, views)
        return out
    if isinstance(want, list):
        if path == "notes." and approximate:  # the JS note's estimate may move with the approximate JS
            got, want = ([note for note in notes if not note.startswith(JS_NOTE)] for notes in (got, want))
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r} and {want!r} differ in length"]
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True)) for d in
                differences(g, w, f"{path}{i}.", approximate, views)]  # fmt: skip
    return _leaf(got, want, path, approximate, views)


def _leaf(got, want, path: str, approximate: bool, views: int) -> list[str]:
    field = path.rstrip(".").rsplit(".", 1)[-1]
    if approximate and field in APPROXIMATE_JS:
        bound = APPROXIMATE_JS[field]
        if bound is None or (field == "likelihood" and abs(got - want) <= bound / views + NUMBERS):
            return []
        if field != "likelihood" and abs(got - want) <= bound:
            return []
        return [f"{path}: {got} vs {want}"]
    if isinstance(want, float) and not isinstance(want, bool) and isinstance(got, (int, float)):
        return [] if abs(got - want) <= NUMBERS else [f"{path}: {got} vs {want}"]
    return [] if got == want else [f"{path}: {got!r} vs {want!r}"]


@pytest.mark.parametrize("case", sorted(CASES))
def test_result_matches_the_recorded_one(case, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / f"{case}.json"
    argv = ["evaluate", *CASES[case], "--backend", "numpy", "--no-timings", "--quiet", "--json", str(out)]
    assert main(argv, log=lambda *a, **k: None) == 0
    got, want = json.loads(out.read_text()), json.loads((GOLDEN / f"{case}.json").read_text())
    approximate = want["settings"]["js_method"] != "exact"
    found = differences(got, want, "", approximate, len(want["views"]))
    assert not found, found[:10]
    assert got["representatives"] == want["representatives"]
    assert [v["partition"] for v in got["views"]] == [v["partition"] for v in want["views"]]


def test_the_comparison_catches_what_it_must():
    want = {"settings": {"js_method": "exact", "views": 2}, "notes": [], "views": [{"entropy": 1.5, "partition": 0}]}
    same = json.loads(json.dumps(want))
    same["settings"]["js_error"] = 0.0
    same["views"][0]["entropy"] += 5e-5
    assert differences(same, want, "", False, 1) == []
    for change in ({"entropy": 1.5002}, {"partition": 1}, {"entropy": 1.5, "partition": 0, "new": 1}):
        other = json.loads(json.dumps(want))
        other["views"][0] = change
        assert differences(other, want, "", False, 1), change
    other = json.loads(json.dumps(want))
    other["notes"] = [JS_NOTE + " 0.003 bits"]
    assert differences(other, want, "", False, 1) and not differences(other, want, "", True, 1)
