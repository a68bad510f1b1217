# SPDX-License-Identifier: GPL-3.0-or-later
"""Scoring latency: one view at a time on a volume prepared once (``core.scoring.ViewScorer``), numpy backend.

For each volume (the tooth, sparse; the dense field) at each size:

1. In a fresh process, as when Blender opens a file: the preparation (transfer function, noteworthiness, the
   backend opened, which loads the kernels and lays out the volume's three axes on threads of their own);
   the first score once that is done (and, in another fresh process, right after the preparation) against a
   later one. Target: the first within 2x a later one.
2. One score of each of
   - a perspective camera where Create Cameras puts one (the whole volume in frame: one sweep);
   - a perspective camera with a long lens (part of the volume outside its frame: summed in the sweep);
   - an orthographic direction;
   on the compiled kernels and on numpy's passes (``compiled=False``: the figures before them), each the best
   and the median of ``--repeat``. Targets: a perspective score of 256^3 within 50 ms, of 128^3 within 8 ms.

Then Refine on the bundled tooth (its five representatives, 128 views, orthographic and perspective), on the
kernels and on numpy's passes. Every time is printed beside the floor measured in the same run: one read and
write pass over the volume's float32 voxels, timed over a 256^3 buffer and scaled (so that it is memory's,
not a cache's).

    .venv/bin/python bench/bench_scoring.py [--repeat 7] [--sizes 128,256] [--no-refine]

The machine's load (``os.getloadavg``) is printed: on a shared machine, judge by the ratios to the floor.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_pipeline import VOLUMES, memory_floor, volume  # noqa: E402

from blender_viewsel.core import framing, scoring  # noqa: E402
from blender_viewsel.core.pipeline import run  # noqa: E402
from blender_viewsel.core.settings import Settings  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.gpu.numpy_backend import NumpyBackend  # noqa: E402

DIRECTION = np.array([0.62, -0.55, 0.56]) / np.linalg.norm([0.62, -0.55, 0.56])


def timed(call, repeat: int) -> tuple[float, float, float]:
    """(best, median) milliseconds of ``repeat`` calls, and the least processor time one took (on all threads: on
    a machine whose cores are taken by other work, what the call itself costs)."""
    times, cpu = [], []
    for _ in range(repeat):
        start, processor = time.perf_counter(), time.process_time()
        call()
        times.append(1e3 * (time.perf_counter() - start))
        cpu.append(1e3 * (time.process_time() - processor))
    return min(times), statistics.median(times), min(cpu)


def cameras(data) -> dict:
    placed = framing.PlacedVolume.of(data.center, data.extent)
    wide = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 16 / 9)
    shot = framing.camera_shot(placed, DIRECTION, wide)
    narrow = math.radians(8.0)
    return {
        "perspective, whole in frame": scoring.Camera.looking_at(shot.location, data.center, wide, 16 / 9),
        "perspective, 8 deg lens": scoring.Camera.looking_at(shot.location, data.center, narrow, 16 / 9),
        "orthographic direction": DIRECTION,
    }


def prepared(name: str, data, compiled: bool = True) -> scoring.ViewScorer:
    tf = parse_transfer_function(VOLUMES[name][0])
    return run(scoring.ViewScorer.prepare(data, tf, Settings(), NumpyBackend(compiled=compiled)))


def first_score(name: str, size: int, ready: bool) -> dict:
    """In this (fresh) process: ms of the preparation, of the background work after it (``ready``: waited for),
    of the first perspective score and of a later one (the best of 5)."""
    data = volume(name, size)
    camera = cameras(data)["perspective, whole in frame"]
    start = time.perf_counter()
    scorer = prepared(name, data)
    out = {"prepare": 1e3 * (time.perf_counter() - start)}
    if ready:
        start = time.perf_counter()
        scorer.backend.laid_out.result()
        out["ready"] = 1e3 * (time.perf_counter() - start)
    start = time.perf_counter()
    scorer.score(camera)
    out["first"] = 1e3 * (time.perf_counter() - start)
    out["later"] = timed(lambda: scorer.score(camera), 5)[0]
    scorer.close()
    return out


def first_in_a_process(name: str, size: int, ready: bool) -> dict:
    code = f"import json, bench_scoring; print(json.dumps(bench_scoring.first_score({name!r}, {size}, {ready})))"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "bench")}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.splitlines()[-1])


def bench_first(name: str, size: int) -> None:
    ready, now = first_in_a_process(name, size, True), first_in_a_process(name, size, False)
    print(f"  first perspective score in a fresh process (preparation {ready['prepare']:.0f} ms, then "
          f"{ready['ready']:.0f} ms more on threads of its own): {ready['first']:.1f} ms once they are done, "
          f"{ready['first'] / ready['later']:.2f} x a later one ({ready['later']:.1f} ms; target < 2); right after "
          f"the preparation {now['first']:.0f} ms ({now['later']:.1f} later)")  # fmt: skip


def bench_volume(name: str, size: int, repeat: int, floor: float) -> None:
    data = volume(name, size)
    start = time.perf_counter()
    scorer = prepared(name, data)
    preparation = 1e3 * (time.perf_counter() - start)
    print(f"{name}@{size}^3: {scorer.kept} kept voxels; floor {floor:.2f} ms; preparation {preparation:.0f} ms")
    bench_first(name, size)
    passes = prepared(name, data, compiled=False)
    with scorer, passes:
        for backend in (scorer.backend, passes.backend):  # NOTE: nothing laying out on other threads meanwhile
            backend.laid_out.result()
        for label, view in cameras(data).items():
            for what, on in (("kernels", scorer), ("numpy's passes", passes)):
                on.score(view)
                best, median, cpu = timed(lambda view=view, on=on: on.score(view), repeat if on is scorer else 3)
                score = on.score(view)
                print(f"  {label:<28} {what:<15} {best:7.1f} ms best, {median:7.1f} median ({best / floor:5.1f} x "
                      f"floor; processor {cpu:6.1f} ms); {score.entropy:.4f} bits, {100 * score.framed:.0f}% in "
                      "frame")  # fmt: skip


def bench_refine() -> None:
    """Refine the tooth's five representatives, on the kernels and on numpy's passes."""
    from blender_viewsel.core import refine
    from blender_viewsel.core.formats import read_volume
    from blender_viewsel.core.pipeline import evaluate
    from blender_viewsel.core.settings import ExploreOptions
    from blender_viewsel.core.view_sphere import tessellate

    tooth = read_volume(ROOT / "data" / "tooth.nrrd")
    tf = parse_transfer_function(VOLUMES["tooth"][0])
    floor = memory_floor(tooth.data.size) * 1e3
    shape = "x".join(map(str, tooth.shape))
    print(f"Refine: the bundled tooth ({shape}, {tooth.data.size} voxels, floor {floor:.2f} ms), 128 views, its "
          "five representatives")  # fmt: skip
    for explore in (ExploreOptions(), ExploreOptions(projection="perspective")):
        sphere = tessellate("octahedron", 2)
        result = run(evaluate(tooth, tf, sphere, NumpyBackend(), Settings(partitions=5), None, explore))
        for what, compiled in (("kernels", True), ("numpy's passes", False)):
            backend = NumpyBackend(compiled=compiled)
            seen = scoring.explore_of(result)
            with run(scoring.ViewScorer.prepare(tooth, tf, Settings(), backend, explore=seen)) as scorer:
                backend.laid_out.result()
                start, processor = time.perf_counter(), time.process_time()
                refined = run(refine.refine_representatives(scorer, result))
                seconds, cpu = time.perf_counter() - start, time.process_time() - processor
            calls = sum(r.evaluations for r in refined)
            gain = sum(r.gain for r in refined)
            print(f"  {explore.projection:<12} {what:<15} {seconds:6.2f} s for {calls} views scored "
                  f"({1e3 * seconds / calls:5.1f} ms each, {1e3 * seconds / calls / floor:5.1f} x floor; processor "
                  f"{cpu:.2f} s); {gain:.4f} bits gained")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--sizes", default="128,256")
    parser.add_argument("--no-refine", action="store_true")
    args = parser.parse_args()
    print(f"load average (1, 5, 15 min) {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores; "
          f"{NumpyBackend().renderer}")  # fmt: skip
    for size in (int(s) for s in args.sizes.split(",")):
        floor = memory_floor(size**3) * 1e3
        for name in ("tooth", "dense"):
            bench_volume(name, size, args.repeat, floor)
    if not args.no_refine:
        bench_refine()
    print(f"load average after {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
