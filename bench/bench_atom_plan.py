# SPDX-License-Identifier: GPL-3.0-or-later
"""The default atom plan, chosen from the time its JS matrix takes beside the sweep (issue 20).

1. The two costs the default budget weighs (``settings.SWEEP_PER_JS``): one voxel of one view's sweep, and one
   atom of one pair of views of the JS matrix, both on the compiled kernels, from one run on the dense field
   at 128^3; beside them the memory floor (one read and write pass over a 256^3 float32 buffer, per voxel).
2. Dense volumes at their native size, 128 views: a whole evaluation (``api.evaluate``) with today's least
   budget (2^18, 2^19 past 2^24 voxels: the default before issue 20) and with the default, each with its
   time split and the error it estimates; and each JS matrix against the exact one (single-voxel atoms) on
   every 8th view (``bench_pipeline.accuracy``).

    .venv/bin/python bench/bench_atom_plan.py [--engine PATH.nrrd]

The engine CT is not shipped; ``../shared/data/engine.nrrd`` is used where it is there.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_pipeline import accuracy, memory_floor, volume  # noqa: E402

from blender_viewsel import api  # noqa: E402
from blender_viewsel.core.formats import read_volume  # noqa: E402
from blender_viewsel.core.settings import SWEEP_PER_JS, Settings, default_atom_budget  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402

VIEWS = 128


def unit_costs(data: VolumeData, tf: str) -> tuple[float, float]:
    """Seconds per voxel and view of the sweep, and per atom and pair of the JS matrix, in one run (the second:
    the first loads the kernels)."""
    for _ in range(2):
        result = api.evaluate(data, tf, backend="numpy")
    sweep = result.timings["visibility"] / (int(np.prod(data.shape)) * VIEWS)
    return sweep, result.timings["js_matrix"] / (result.settings["atoms"] * VIEWS * (VIEWS - 1) / 2)


def compare(name: str, data: VolumeData, tf: str) -> None:
    voxels = int(np.prod(data.shape))
    least = default_atom_budget(voxels)
    runs = {}
    for label, budget in (("before (least)", least), ("default", None)):
        result = api.evaluate(data, tf, settings=Settings(atom_budget=budget), backend="numpy")
        runs[label] = result
    kept = runs["default"].coverage.kept if runs["default"].coverage else 0
    chosen = runs["default"].settings["atom_budget"]
    print(f"{name} {'x'.join(map(str, data.shape))}, --tf {tf}: {kept} kept voxels; default budget {chosen}")
    errors = accuracy(data, tf, 8, (least, chosen))["rows"]
    for (label, result), row in zip(runs.items(), errors, strict=True):
        t = result.timings
        print(f"  {label:>15}: {result.settings['js_method']}, {result.settings['atoms']} atoms; "
              f"total {t['total']:.2f} s"
              f" (sweep {t['visibility']:.2f}, JS {t['js_matrix']:.2f}); estimated {result.settings['js_error']}, "
              f"max |JS - exact| on every 8th view {row[3]:.1e} bits")  # fmt: skip
    before, after = runs["before (least)"].timings["total"], runs["default"].timings["total"]
    print(f"  default / before: {after / before:.2f}x the time (target at most 2)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--engine", type=Path, default=ROOT.parent / "shared" / "data" / "engine.nrrd")
    args = parser.parse_args()
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    floor = memory_floor(256**3) / 256**3
    sweep, js = unit_costs(volume("dense", 128), "0.45:0,0.6:0.3,1:0.8")
    print(f"floor {floor * 1e9:.2f} ns a voxel; sweep {sweep * 1e9:.2f} ns a voxel and view "
          f"({sweep / floor:.1f} x floor); JS {js * 1e9:.3f} ns an atom and pair: sweep / JS {sweep / js:.1f} "
          f"(the default assumes {SWEEP_PER_JS:g})")  # fmt: skip
    compare("bonsai", read_volume(ROOT / "data" / "bonsai.nrrd"), "ramp")
    compare("dense", volume("dense", 128), "0.3:0,0.6:0.3,1:0.8")
    compare("dense", volume("dense", 256), "0.3:0,0.6:0.3,1:0.8")
    if args.engine.is_file():
        compare("engine", read_volume(args.engine), "ramp")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
