# SPDX-License-Identifier: GPL-3.0-or-later
"""Engine benchmark: visibility and full-pipeline time, peak memory, and JS accuracy.

Prints, for 128 views on the numpy backend, the bundled tooth CT resampled to
64^3, 128^3 and 256^3 (each size in its own process so peak memory is its
own), then the JS matrix of the default method against the exact one (single
voxel atoms) on the tooth at its native 103 x 94 x 161.

    .venv/bin/python bench/bench_pipeline.py [--sizes 64,128,256] [--no-accuracy]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from blender_viewsel.core.atoms import ViewMasses, plan_atoms  # noqa: E402
from blender_viewsel.core.formats import read_volume  # noqa: E402
from blender_viewsel.core.pipeline import evaluate, prepare_fields, run  # noqa: E402
from blender_viewsel.core.settings import Settings, default_atom_budget  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import tessellate  # noqa: E402
from blender_viewsel.gpu.base import VolumeFields  # noqa: E402
from blender_viewsel.gpu.numpy_backend import NumpyBackend  # noqa: E402

TOOTH = ROOT / "data" / "tooth.nrrd"
TF = "0.3:0,0.5:0.6,1:0.9"


def tooth_at(size: int):
    from scipy import ndimage

    volume = read_volume(TOOTH)
    zoom = [size / n for n in volume.shape]
    data = ndimage.zoom(volume.data, zoom, order=1, prefilter=False).astype(np.float32)
    return volume.with_data(data, name=f"tooth@{size}")


def one_size(size: int) -> dict:
    volume = tooth_at(size)
    tf = parse_transfer_function(TF)
    sphere = tessellate("octahedron", 2)
    start = time.perf_counter()
    result = run(evaluate(volume, tf, sphere, NumpyBackend(), Settings()))
    total = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return {
        "size": size,
        "visibility_s": result.timings["visibility"],
        "pipeline_s": total,
        "peak_mib": peak,
        "atoms": result.settings["atoms"],
        "js": result.settings["js_method"],
    }


def accuracy(volume, budgets=None, every: int = 1) -> dict:
    """Max |JS - exact JS| over all pairs of every ``every``-th of 128 views, for the pipeline's atoms."""
    tf = parse_transfer_function(TF)
    opacity, inverse = prepare_fields(volume, tf, Settings())
    sphere = tessellate("octahedron", 2)
    sphere = replace(sphere, directions=sphere.directions[::every])
    exact_plan = plan_atoms(inverse, int((inverse > 0).sum()))
    exact, exact_seconds = _js_of_plan(volume, opacity, inverse, exact_plan, sphere)
    out = {
        "exact_s": exact_seconds,
        "kept_voxels": exact_plan.atoms,
        "js_median": float(np.median(exact[np.triu_indices(len(exact), 1)])),
    }
    rows = []
    for budget in budgets or (1 << 18, 1 << 17, 1 << 16):
        plan = plan_atoms(inverse, budget)
        corrected, seconds = _js_of_plan(volume, opacity, inverse, plan, sphere)
        plain, _ = _js_of_plan(volume, opacity, inverse, plan_atoms(inverse, budget, samples=False), sphere)
        rows.append((budget, plan.method, float(np.abs(corrected - exact).max()), seconds,
                     float(np.abs(plain - exact).max())))  # fmt: skip
    out["rows"] = rows
    return out


def _js_of_plan(volume, opacity, inverse, plan, sphere):
    """The pipeline's JS matrix for one atom plan, and the seconds it took (visibility excluded)."""
    masses = ViewMasses(plan, sphere.count)
    with NumpyBackend() as backend:
        backend.open(VolumeFields(opacity, volume.spacing, inverse, plan.block, plan.samples))
        for view, summary in enumerate(backend.summaries(sphere.directions)):
            masses.add(view, summary)
    start = time.perf_counter()
    js = run(masses.js_steps())
    return js, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", default="64,128,256")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--no-accuracy", action="store_true")
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one_size(args.one)))
        return
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"volume: bundled tooth CT resampled to N^3, --tf {TF}, 128 views (octahedron:2), numpy backend")
    print(f"{'size':>6} {'visibility s':>13} {'pipeline s':>11} {'peak MiB':>9} {'atoms':>8}  JS")
    for size in (int(s) for s in args.sizes.split(",")):
        line = (
            subprocess.run([sys.executable, __file__, "--one", str(size)], capture_output=True, text=True, check=True)
            .stdout.strip()
            .splitlines()[-1]
        )
        row = json.loads(line)
        print(
            f"{row['size']:>5}^3 {row['visibility_s']:>13.2f} {row['pipeline_s']:>11.2f} {row['peak_mib']:>9.0f} "
            f"{row['atoms']:>8}  {row['js']}"
        )
    if not args.no_accuracy:
        # At 256^3 the exact matrix of all 128 views would not fit: every 8th view, all 120 pairs of them.
        for volume, every in ((read_volume(TOOTH), 1), (tooth_at(128), 1), (tooth_at(256), 8)):
            default = default_atom_budget(int(np.prod(volume.shape)))
            acc = accuracy(volume, every=every, budgets=(default,) if every > 1 else None)
            shape = "x".join(map(str, volume.shape))
            print(f"JS accuracy, tooth at {shape}, {128 // every} views ({acc['kept_voxels']} kept voxels, "
                  f"median JS {acc['js_median']:.3f}):")  # fmt: skip
            print(f"  exact (voxel atoms): {acc['exact_s']:.1f} s")
            for budget, method, err, seconds, plain in acc["rows"]:
                print(f"  --atom-budget {budget}: {method}: max |dJS| {err:.2e} bits in {seconds:.1f} s")
                print(f"      the same blocks without the sampled correction: {plain:.2e}")


if __name__ == "__main__":
    main()
