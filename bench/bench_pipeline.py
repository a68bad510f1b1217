# SPDX-License-Identifier: GPL-3.0-or-later
"""Engine benchmark: whole command-line runs against the memory floor measured in the same run, and JS accuracy.

1. Three volumes side by side at 128^3, 128 views (octahedron:2), numpy backend: the bundled tooth CT
   (sparse, resampled), a dense smooth random field (generated, seeded) and the bundled bonsai CT
   (downsampled). Each is one ``python -m blender_viewsel evaluate`` process, timed from its start to its
   exit (the best of ``--repeat``), with its peak RSS and the split the Result records. The floor is one
   read and write pass over the same number of float32 voxels (``np.multiply(a, 1.0001, out=b)``, the best
   of 20, over a 256^3 buffer and scaled: from memory, not a cache), measured here: a run of 128 views is
   compared with 128 such passes (targets: the dense field within 10x its floor). Each volume runs on the
   compiled kernels (numba, loaded from their cache) and on numpy's own passes (``VIEWSEL_COMPILED=0``: the
   figures before the kernels); the dense one also with an empty kernel cache (its first compile). Then the
   parts of numba's start, each in a fresh process.
2. The dense field at 256^3 (targets: within 6x its floor, and 2 GiB).
3. One view of the dense 256^3 field, on a backend already opened (target: under 50 ms).
4. The default JS matrix against the exact one (single-voxel atoms), with the error the run estimates, on
   the bonsai at 256^3 (1.9 M kept voxels), the dense field at 128^3 and the tooth: on every ``every``-th
   view, all pairs of them.

    .venv/bin/python bench/bench_pipeline.py [--repeat 5] [--no-accuracy] [--dense-size 256]

The machine's load (``os.getloadavg``) is printed beside the figures: on a shared machine, judge by the
ratios to the floor, which is measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from blender_viewsel.core import measures  # noqa: E402
from blender_viewsel.core.atoms import ViewMasses, plan_atoms  # noqa: E402
from blender_viewsel.core.backend import VolumeFields  # noqa: E402
from blender_viewsel.core.formats import read_volume  # noqa: E402
from blender_viewsel.core.pipeline import run  # noqa: E402
from blender_viewsel.core.preparation import prepare_fields  # noqa: E402
from blender_viewsel.core.settings import Settings, default_atom_budget  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import tessellate  # noqa: E402
from blender_viewsel.core.volume import VolumeData, downsample  # noqa: E402
from blender_viewsel.gpu.numpy_backend import NumpyBackend  # noqa: E402

SPHERE = "octahedron:2"
VIEWS = 128
# name: (transfer function, what it is)
VOLUMES = {
    "tooth": ("0.3:0,0.5:0.6,1:0.9", "bundled tooth CT resampled to N^3 (sparse)"),
    "dense": ("0.45:0,0.6:0.3,1:0.8", "smooth random field, gaussian sigma N/32, seed 0 (dense)"),
    "bonsai": ("0.12:0,0.3:0.3,1:0.8", "bundled bonsai CT, block-averaged to N^3"),
}


def volume(name: str, size: int) -> VolumeData:
    from scipy import ndimage

    if name == "dense":
        rng = np.random.default_rng(0)
        field = ndimage.gaussian_filter(rng.standard_normal((size,) * 3).astype(np.float32), size / 32)
        field = (field - field.min()) / (field.max() - field.min())
        return VolumeData(field.astype(np.float32), name=f"dense@{size}")
    if name == "bonsai":
        return downsample(read_volume(ROOT / "data" / "bonsai.nrrd"), size)
    tooth = read_volume(ROOT / "data" / "tooth.nrrd")
    zoom = [size / n for n in tooth.shape]
    return tooth.with_data(ndimage.zoom(tooth.data, zoom, order=1, prefilter=False).astype(np.float32))


FLOOR_VOXELS = 256**3  # NOTE: the floor's pass runs over at least this many (64 MiB, past the caches), scaled


def memory_floor(voxels: int) -> float:
    """Seconds of one read and write pass over ``voxels`` float32 values, from memory: the best of 20 passes over
    at least ``FLOOR_VOXELS`` values, scaled to ``voxels`` (a smaller buffer would sit in a cache)."""
    count = max(voxels, FLOOR_VOXELS)
    a = np.random.default_rng(0).random(count, dtype=np.float32)
    b = np.empty_like(a)
    best = np.inf
    for _ in range(20):
        start = time.perf_counter()
        np.multiply(a, np.float32(1.0001), out=b)
        best = min(best, time.perf_counter() - start)
    return best * voxels / count


def cli_run(path: Path, tf: str, repeat: int, package: Path = ROOT, env: dict | None = None) -> dict:
    """The best of ``repeat`` command-line runs of the package in ``package`` (``env``: more environment): wall
    seconds from process start to exit, peak RSS, timings."""
    best = None
    for _ in range(repeat):
        out = path.with_suffix(".json")
        argv = [sys.executable, "-m", "blender_viewsel", "evaluate", str(path), "--tf", tf, "--sphere", SPHERE,
                "--partitions", "5", "--backend", "numpy", "--quiet", "--json", str(out)]  # fmt: skip
        start = time.perf_counter()
        process = subprocess.Popen(argv, cwd=package, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   env=_environment(env))  # fmt: skip
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
        process.returncode = os.waitstatus_to_exitcode(status)
        if process.returncode:
            raise RuntimeError(f"{' '.join(argv)} failed: {process.stderr.read().decode()}")
        process.stderr.close()
        result = json.loads(out.read_text())
        row = {"wall": wall, "peak_mib": usage.ru_maxrss / 1024, "timings": result["timings"],
               "atoms": result["settings"]["atoms"], "js": result["settings"]["js_method"],
               "js_error": result["settings"].get("js_error"), "shape": result["shape"]}  # fmt: skip
        if best is None or wall < best["wall"]:
            best = row
    return best


def _environment(more: dict | None) -> dict:
    """This environment plus ``more``, with Python's bytecode cache on, as a user's Python (and Blender) has it:
    a shell that turns it off (PYTHONDONTWRITEBYTECODE) would have each run compile the package again."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"} | (more or {})


def print_runs(rows: dict, floor: float, size: int) -> None:
    voxels, pairs = size**3, VIEWS * (VIEWS - 1) // 2
    print(f"floor: one pass over {size}^3 float32 = {floor * 1e3:.3f} ms; {VIEWS} passes = {VIEWS * floor:.3f} s")
    print(f"{'volume':>16} {'total s':>8} {'x floor':>8} {'start+read':>10} {'prepare':>8} {'visib.':>7} {'JS':>6} "
          f"{'regions':>7} {'peak MiB':>9} {'ns/voxel-view':>13} {'ns/pair-atom':>12} {'atoms':>7} "
          f"{'JS error':>8}")  # fmt: skip
    for name, r in rows.items():
        t = r["timings"]
        start = r["wall"] - t["total"]
        print(f"{name:>16} {r['wall']:>8.2f} {r['wall'] / (VIEWS * floor):>8.1f} {start:>10.2f} {t['prepare']:>8.2f} "
              f"{t['visibility']:>7.2f} {t['js_matrix']:>6.2f} {t['regions']:>7.2f} {r['peak_mib']:>9.0f} "
              f"{t['visibility'] / (VIEWS * voxels) * 1e9:>13.2f} {t['js_matrix'] / (pairs * r['atoms']) * 1e9:>12.2f} "
              f"{r['atoms']:>7} {r['js_error']!s:>8}")  # fmt: skip
    for name, r in rows.items():
        t = r["timings"]
        share = {k: t[k] / r["wall"] for k in ("visibility", "js_matrix")}
        print(f"  {name}: sweep {share['visibility']:.0%}, JS {share['js_matrix']:.0%} of the run ({r['js']})")


def single_view(size: int) -> tuple[float, float]:
    """(ms of the first view, right after the backend is opened; ms of the next, best of 5) on the dense field."""
    data = volume("dense", size)
    tf = parse_transfer_function(VOLUMES["dense"][0])
    opacity, inverse = prepare_fields(data, tf, Settings())
    plan = plan_atoms(inverse, default_atom_budget(data.data.size))
    direction = tessellate("octahedron", 2).directions[5]
    with NumpyBackend() as backend:
        backend.open(VolumeFields(opacity, data.spacing, inverse, plan.block, plan.samples))
        start = time.perf_counter()
        backend.summary(direction)
        first = time.perf_counter() - start
        best = np.inf
        for _ in range(5):
            start = time.perf_counter()
            backend.summary(direction)
            best = min(best, time.perf_counter() - start)
    return first * 1e3, best * 1e3


_START = """
import json, time
start = time.perf_counter()
import numpy
import blender_viewsel.gpu.numpy_backend as numpy_backend
package = time.perf_counter()
import numba
imported = time.perf_counter()
import blender_viewsel.gpu.cpu_kernels
module = time.perf_counter()
numpy_backend.load_kernels_in_background().result()
print(json.dumps({"package": package - start, "numba": imported - package, "module": module - imported,
                  "kernels": time.perf_counter() - module}))
"""


def numba_start(repeat: int) -> dict:
    """Seconds of each part of numba's start in a fresh process (the best of ``repeat``): importing numba, the
    kernels' module (numba's typing of its decorators), and loading each kernel from the cache (``cpu_kernels``'
    first calls), beside the package's own imports with numpy."""
    best: dict = {}
    for _ in range(repeat):
        done = subprocess.run([sys.executable, "-c", _START], cwd=ROOT, env=_environment(None), capture_output=True,
                              text=True, check=True)  # fmt: skip
        for key, seconds in json.loads(done.stdout.splitlines()[-1]).items():
            best[key] = min(best.get(key, np.inf), seconds)
    return best


def masses_for(opacity, inverse, spacing, plan, directions) -> ViewMasses:
    masses = ViewMasses(plan, len(directions))
    with NumpyBackend() as backend:
        backend.open(VolumeFields(opacity, spacing, inverse, plan.block, plan.samples, plan.kept_blocks))
        order = backend.sweep_order(directions)
        for view, summary in zip(order, backend.summaries(directions[order]), strict=True):
            masses.add(view, summary)
    return masses


def accuracy(data: VolumeData, tf: str, every: int, budgets) -> dict:
    """Max |JS - exact JS| over all pairs of every ``every``-th view, with the error each run estimates."""
    opacity, inverse = prepare_fields(data, parse_transfer_function(tf), Settings())
    sphere = tessellate("octahedron", 2)
    directions = sphere.directions[::every]
    kept = int((inverse > 0).sum())
    exact_masses = masses_for(opacity, inverse, data.spacing, plan_atoms(inverse, kept), directions)
    start = time.perf_counter()
    exact = run(measures.js_matrix_steps(exact_masses.masses))
    out = {"kept": kept, "views": len(directions), "exact_s": time.perf_counter() - start,
           "median": float(np.median(exact[np.triu_indices(len(exact), 1)])), "rows": []}  # fmt: skip
    del exact_masses
    for budget in budgets:
        plan = plan_atoms(inverse, budget)
        masses = masses_for(opacity, inverse, data.spacing, plan, directions)
        start = time.perf_counter()
        js = run(masses.js_steps())
        seconds = time.perf_counter() - start
        out["rows"].append((budget, plan.method, plan.atoms, float(np.abs(js - exact).max()), masses.error, seconds))
    return out


def print_accuracy(name: str, data: VolumeData, tf: str, every: int, budgets) -> None:
    acc = accuracy(data, tf, every, budgets)
    shape = "x".join(map(str, data.shape))
    print(f"{name} {shape}, --tf {tf}: {acc['kept']} kept voxels, {acc['views']} views (every {every}th), "
          f"median JS {acc['median']:.3f} bits; exact JS of these views {acc['exact_s']:.1f} s")  # fmt: skip
    for budget, method, atoms, error, estimated, seconds in acc["rows"]:
        verdict = "ok" if error <= 1e-3 else "over 1e-3"
        print(f"  --atom-budget {budget:>7}: {method}, {atoms} atoms: max |JS - exact| {error:.1e} bits ({verdict}), "
              f"estimated {estimated:.1e}; JS of these views {seconds:.1f} s")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5, help="runs of each volume; the fastest counts")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--dense-size", type=int, default=256, help="the large dense run (0: none)")
    parser.add_argument("--no-accuracy", action="store_true")
    parser.add_argument("--compare", type=Path, help="also run the package in this folder (a checkout before a change)")
    args = parser.parse_args()
    import scipy

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; Python "
          f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}")  # fmt: skip
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{VIEWS} views ({SPHERE}), numpy backend ({NumpyBackend().renderer}), whole runs: "
          "python -m blender_viewsel evaluate ... --partitions 5")  # fmt: skip
    for name, (tf, what) in VOLUMES.items():
        print(f"  {name}: {what}, --tf {tf}")
    with tempfile.TemporaryDirectory() as folder:
        paths = {}
        for name in VOLUMES:
            paths[name] = Path(folder) / f"{name}.npy"
            np.save(paths[name], volume(name, args.size).data)
        rows = {}
        cli_run(paths["tooth"], VOLUMES["tooth"][0], 1)  # fills the kernel and bytecode caches, should they be empty
        for name in VOLUMES:
            rows[name] = cli_run(paths[name], VOLUMES[name][0], args.repeat)
            rows[f"{name} numpy"] = cli_run(paths[name], VOLUMES[name][0], args.repeat, env={"VIEWSEL_COMPILED": "0"})
            if args.compare:
                rows[f"{name} (compare)"] = cli_run(paths[name], VOLUMES[name][0], args.repeat, args.compare)
        with tempfile.TemporaryDirectory() as cache:
            rows["dense compile"] = cli_run(paths["dense"], VOLUMES["dense"][0], 1, env={"NUMBA_CACHE_DIR": cache})
        floor = memory_floor(args.size**3)
        print_runs(rows, floor, args.size)
        print("  (numpy: on numpy's own passes, VIEWSEL_COMPILED=0; compile: with an empty kernel cache)")
        print(f"  dense {args.size}^3: {rows['dense']['wall'] / (VIEWS * floor):.1f} x its floor (target 10 at 128^3)")
        start = numba_start(args.repeat)
        print(f"  numba's start in a fresh process: import {start['numba']:.2f} s, the kernels' module "
              f"{start['module']:.2f} s, loading the kernels from the cache {start['kernels']:.2f} s (the package "
              f"and numpy: {start['package']:.2f} s); a run loads them on a thread of its own, beside its reading "
              "and preparing")  # fmt: skip
        if args.dense_size:
            path = Path(folder) / "dense-large.npy"
            np.save(path, volume("dense", args.dense_size).data)
            large = cli_run(path, VOLUMES["dense"][0], min(args.repeat, 3))
            large_floor = memory_floor(args.dense_size**3)
            print_runs({"dense": large}, large_floor, args.dense_size)
            print(f"  dense {args.dense_size}^3: {large['wall'] / (VIEWS * large_floor):.1f} x its floor (target 6 at "
                  "256^3)")  # fmt: skip
            print(f"  dense {args.dense_size}^3: {large['wall']:.1f} s (target < 15 s), "
                  f"peak {large['peak_mib']:.0f} MiB (target < 2048)")  # fmt: skip
            path.unlink()
    if args.dense_size:
        first, warm = single_view(args.dense_size)
        print(f"one view of the dense {args.dense_size}^3 field: {warm:.0f} ms (the first, right after the backend "
              f"is opened in this process, with the kernels' load and the layouts being built: {first:.0f} ms; target "
              "< 50 ms)")  # fmt: skip
    if not args.no_accuracy:
        print("JS accuracy: the default plan (and twice its budget) against single-voxel atoms")
        bonsai = read_volume(ROOT / "data" / "bonsai.nrrd")
        default = default_atom_budget(int(np.prod(bonsai.shape)))
        print_accuracy("bonsai", bonsai, VOLUMES["bonsai"][0], 8, (default, 2 * default))
        dense = volume("dense", 128)
        default = default_atom_budget(128**3)
        print_accuracy("dense", dense, VOLUMES["dense"][0], 4, (default, 2 * default))
        tooth = read_volume(ROOT / "data" / "tooth.nrrd")
        print_accuracy("tooth", tooth, VOLUMES["tooth"][0], 2, (default_atom_budget(0),))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
