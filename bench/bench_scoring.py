# SPDX-License-Identifier: GPL-3.0-or-later
"""Scoring latency: one view at a time on a volume prepared once (``core.scoring.ViewScorer``), numpy backend.

For each volume: the preparation (transfer function, noteworthiness, the backend opened), then one score of
- a perspective camera where Create Cameras puts one (the whole volume in frame: one sweep);
- a perspective camera with a long lens (part of the volume outside its frame: a sweep and a masked sum);
- an orthographic direction (the first of its axis builds that axis' layout; the figure is the next ones);
each the best and the median of ``--repeat``, beside the floor measured in the same run: one read and write
pass over the volume's float32 voxels. Also one orthographic view of the dense 256^3 field on a backend
already open (issue 11's target: under 50 ms).

    .venv/bin/python bench/bench_scoring.py [--repeat 7] [--sizes 128,256]

The machine's load (``os.getloadavg``) is printed: on a shared machine, judge by the ratios to the floor.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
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


def timed(call, repeat: int) -> tuple[float, float]:
    """(best, median) milliseconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append(1e3 * (time.perf_counter() - start))
    return min(times), statistics.median(times)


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


def bench_volume(name: str, size: int, repeat: int) -> None:
    data = volume(name, size)
    tf = parse_transfer_function(VOLUMES[name][0])
    floor = memory_floor(data.data.size) * 1e3
    start = time.perf_counter()
    scorer = run(scoring.ViewScorer.prepare(data, tf, Settings(), NumpyBackend()))
    prepared = 1e3 * (time.perf_counter() - start)
    print(f"{name}@{size}^3: {scorer.kept} kept voxels; floor {floor:.2f} ms; preparation {prepared:.0f} ms")
    with scorer:
        for label, view in cameras(data).items():
            scorer.score(view)  # the first builds the sweep axis' layout
            best, median = timed(lambda view=view: scorer.score(view), repeat)
            score = scorer.score(view)
            print(f"  {label:<30} {best:7.1f} ms best, {median:7.1f} median ({best / floor:5.1f} x floor); "
                  f"{score.entropy:.3f} bits, {100 * score.framed:.0f}% in frame")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--sizes", default="128,256")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for size in (int(s) for s in args.sizes.split(",")):
        for name in ("tooth", "dense"):
            bench_volume(name, size, args.repeat)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
