# SPDX-License-Identifier: GPL-3.0-or-later
"""Time-varying evaluation speed: 50 steps x 128 views of 128^3 moving blobs on the numpy backend.

    .venv/bin/python bench/bench_timevarying.py [--steps 50] [--size 128] [--views 128]

Prints the wall time and the breakdown the Result records (fields, visibility sweeps, JS, regions
and path), and the time per view per step.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from blender_viewsel.core import timevarying  # noqa: E402
from blender_viewsel.core.pipeline import run  # noqa: E402
from blender_viewsel.core.settings import SeriesOptions, Settings  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import sphere_for_view_count  # noqa: E402
from blender_viewsel.core.volume import VolumeData  # noqa: E402
from blender_viewsel.gpu import NumpyBackend  # noqa: E402


def moving_blobs(steps: int, size: int) -> list[VolumeData]:
    """Three Gaussian blobs on circular orbits, one turn over the series."""
    g = (np.arange(size, dtype=np.float32) + 0.5) / size
    x, y, z = g[:, None, None], g[None, :, None], g[None, None, :]
    series = []
    for i in range(steps):
        phase = 2 * np.pi * i / steps
        data = np.zeros((size, size, size), dtype=np.float32)
        for k, radius in enumerate((0.12, 0.09, 0.07)):
            angle = phase + 2 * np.pi * k / 3
            cx, cy, cz = 0.5 + 0.25 * np.cos(angle), 0.5 + 0.25 * np.sin(angle), 0.5 + 0.15 * np.sin(2 * angle)
            data += np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / (2 * radius**2))
        series.append(VolumeData(data, source=f"blobs_{i:04d}", name=f"blobs_{i:04d}"))
    return series


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--views", type=int, default=128)
    args = parser.parse_args()

    steps = moving_blobs(args.steps, args.size)
    sphere = sphere_for_view_count(args.views)
    tf = parse_transfer_function("tent:0.5")
    backend = NumpyBackend()
    print(f"{args.steps} steps x {sphere.count} views of {args.size}^3, numpy backend, {backend.threads} threads")
    machine = platform.processor() or platform.machine()
    print(f"machine: {machine}, {os.cpu_count()} cores, Python {platform.python_version()}")
    clock = time.perf_counter()
    result = run(timevarying.evaluate_series(steps, tf, sphere, backend, Settings(), SeriesOptions()))
    wall = time.perf_counter() - clock
    t = result.timings
    print(f"total {wall:.1f} s")
    for key in ("prepare", "visibility", "js_matrix", "regions"):
        print(f"  {key:<11} {t[key]:7.2f} s  {100 * t[key] / wall:5.1f}%")
    per_view = 1000 * t["visibility"] / (args.steps * sphere.count)
    print(f"  {per_view:.1f} ms per view per step (sweep + summary); fields recomputed per step: 2 passes")
    series = result.series
    print(f"best fixed view {series.best_fixed.view}, {len(series.segments)} segments, "
          f"path moves {series.path_summary.motion_radians:.2f} rad")  # fmt: skip


if __name__ == "__main__":
    main()
