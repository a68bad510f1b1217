# SPDX-License-Identifier: GPL-3.0-or-later
"""The view-measure seam: a measure declared once is a Result field, a JSON key and a column of the table."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from blender_viewsel.core.result import ViewRecord
from blender_viewsel.core.view_measure import VIEW_MEASURES, ViewMeasure

ROOT = Path(__file__).resolve().parents[2]

# A new sweep measure in one declaration: the visual mass sigma = sum of v/W over the kept voxels.
NEW_MEASURE = """
import sys
from blender_viewsel.core import view_measure as vm

mass = vm.ViewMeasure("visual_mass", "Mass", "Sum of visibility over noteworthiness", "mass", 10, 2,
                      "Largest mass first", of_summary=lambda summary: summary.sigma)
vm.VIEW_MEASURES = (*vm.VIEW_MEASURES, mass)
vm.SWEPT = (*vm.SWEPT, mass)
from blender_viewsel import cli

sys.exit(cli.main(sys.argv[1:]))
"""


def test_every_declared_measure_is_a_field_of_each_view():
    names = [f.name for f in dataclasses.fields(ViewRecord)]
    assert names == ["direction", *(m.name for m in VIEW_MEASURES), "partition", "conditional_entropy",
                     "total_entropy"]  # fmt: skip
    assert [m.name for m in VIEW_MEASURES] == ["entropy", "likelihood", "instability"]


def test_a_measure_says_how_it_is_computed():
    with pytest.raises(ValueError, match="give one of"):
        ViewMeasure("both", "Both", "", "both", 4, 2, "", of_summary=len, of_distances=len)
    instability = next(m for m in VIEW_MEASURES if m.name == "instability")
    assert instability.shown(None) == "-" and instability.shown(-1.0) == "-" and instability.shown(0.25, 2) == "0.25"


def test_a_new_sweep_measure_is_one_declaration(tmp_path):
    """Declared (here, in the script), it is swept, written and tabled."""
    out = tmp_path / "tooth.json"
    argv = [str(ROOT / "data" / "tooth.nrrd"), "--sphere", "octahedron:0", "--partitions", "2", "--backend", "numpy",
            "--quiet", "--json", str(out)]  # fmt: skip
    done = subprocess.run([sys.executable, "-c", NEW_MEASURE, "evaluate", *argv], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    header = next(line for line in done.stdout.splitlines() if line.startswith("rank")).split()
    assert header[header.index("unstable") + 1 :][:2] == ["mass", "size"]  # after the declared ones, in order
    from_end = len(header) - header.index("mass")
    views = json.loads(out.read_text())["views"]
    assert all(view["visual_mass"] > 0 for view in views)
    rows = [line.split() for line in done.stdout.splitlines()[2:] if line.split()[0].isdigit()]
    assert float(rows[0][-from_end]) == pytest.approx(views[int(rows[0][1])]["visual_mass"], abs=0.01)
