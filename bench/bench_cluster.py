# SPDX-License-Identifier: GPL-3.0-or-later
"""A 20-step series on one process and on a Dask cluster of worker processes here (``local:2``).

    .venv/bin/python bench/bench_cluster.py [--steps 20] [--size 128] [--views 128] [--workers 2]

The steps are written as .npy files (workers read them from the path, as on a cluster with a shared
file system). Prints, for each: the wall time (reading included); for the cluster: the tasks, their
busy time, the scheduler's overhead per task (a no-op task's round trip, and the time the workers sat
idle per task), the bytes sent between processes (task results and scattered data the client took or
sent; worker-to-worker transfers from Dask's own counters), and an estimate of how the time scales
with N workers worked out from those figures.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_timevarying import moving_blobs  # noqa: E402

from blender_viewsel.core import series, timevarying  # noqa: E402
from blender_viewsel.core.pipeline import run  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import sphere_for_view_count  # noqa: E402
from blender_viewsel.gpu import NumpyBackend  # noqa: E402
from blender_viewsel.runs import cluster  # noqa: E402

TF = parse_transfer_function("tent:0.5")


def _noop(x):
    return x


def one_process(folder: Path, sphere) -> tuple[float, object]:
    clock = time.perf_counter()
    steps = series.read_series(folder)
    result = run(timevarying.evaluate_series(steps, TF, sphere, NumpyBackend()))
    return time.perf_counter() - clock, result


def _transferred(client) -> int:
    return sum(client.run(lambda dask_worker: dask_worker.transfer_outgoing_bytes_total).values())


def on_cluster(folder: Path, sphere, workers: int) -> dict:
    import distributed

    clock = time.perf_counter()
    with cluster.connect(f"local:{workers}") as connection:
        started = time.perf_counter() - clock
        client = connection.client
        between = _transferred(client)
        with distributed.get_task_stream(client=client) as stream:
            clock = time.perf_counter()
            result = run(cluster.evaluate_series(connection, cluster.series_sources(folder), TF, sphere))
            wall = time.perf_counter() - clock
        between = _transferred(client) - between
        clock = time.perf_counter()
        client.gather(client.map(_noop, range(200), pure=False))
        noop = (time.perf_counter() - clock) / 200
        threads = connection.task_threads
        counters = dict(connection.counters)
    return dict(start=started, wall=wall, result=result, stream=stream.data, noop=noop, threads=threads,
                between=between, counters=counters)  # fmt: skip


def _passes(stream: list[dict]) -> dict[str, list[float]]:
    """Compute seconds of each task, by the pass it belongs to (the task key's second word)."""
    passes = defaultdict(list)
    for task in stream:
        busy = sum(s["stop"] - s["start"] for s in task["startstops"] if s["action"] == "compute")
        passes[str(task["key"]).split("-")[1]].append(busy)
    return passes


def report_cluster(figures: dict, local_wall: float, steps: int, file_bytes: int) -> None:
    passes = _passes(figures["stream"])
    tasks = sum(len(times) for times in passes.values())
    busy = sum(sum(times) for times in passes.values())
    wall, threads = figures["wall"], figures["threads"]
    print(
        f"local:{threads}: {wall:.1f} s ({local_wall / wall:.2f}x one process), cluster start {figures['start']:.1f} s"
    )
    for name, times in passes.items():
        print(f"  {name:<7} {len(times):4d} tasks, {sum(times):7.2f} s busy, {1000 * np.mean(times):8.1f} ms each")
    idle = (wall * threads - busy) / tasks
    print(f"  scheduler overhead: {1000 * figures['noop']:.1f} ms per no-op task (200 of them in flight); workers idle "
          f"{1000 * idle:.0f} ms per task ({tasks} tasks, {busy:.1f} s busy of {wall * threads:.1f} s)")  # fmt: skip
    sent, taken = figures["counters"]["bytes to workers"], figures["counters"]["bytes from workers"]
    print(f"  bytes between processes: {sent / 2**20:.1f} MiB client -> workers (atoms), {taken / 2**20:.1f} MiB "
          f"workers -> client (sums), {figures['between'] / 2**20:.1f} MiB worker -> worker (Dask's counters); "
          f"{5 * file_bytes / 2**20:.0f} MiB read from files (5 reads a step)")  # fmt: skip
    estimate(passes, wall, figures["stream"], figures["noop"])


def _covered(stream: list[dict]) -> float:
    """Seconds in which at least one task was computing (the union of their intervals)."""
    spans = sorted((s["start"], s["stop"]) for task in stream for s in task["startstops"] if s["action"] == "compute")
    covered, end = 0.0, -math.inf
    for start, stop in spans:
        covered += max(0.0, stop - max(start, end))
        end = max(end, stop)
    return covered


def estimate(passes: dict[str, list[float]], wall: float, stream: list[dict], noop: float) -> None:
    """T(N) = the serial part (no task computing) + each pass's tasks in rounds of N (the passes wait in turn)."""
    serial = max(0.0, wall - _covered(stream))
    print(f"  scaling estimate for N workers like these (and a file system that keeps up): {serial:.1f} s serial "
          "(no task computing) + each pass's tasks in rounds of N at their mean time")  # fmt: skip
    for n in (1, 2, 4, 8, 16, 32):
        time_n = serial + sum(math.ceil(len(t) / n) * (np.mean(t) + noop) for t in passes.values())
        print(f"    N = {n:2d}: {time_n:6.1f} s")
    widest = max(len(t) for t in passes.values())
    print(f"  past N = {widest} (the steps) a pass takes one round: only the steps' own time and the serial part are "
          f"left ({100 * serial / wall:.0f}% of this run)")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--views", type=int, default=128)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    sphere = sphere_for_view_count(args.views)
    machine = platform.processor() or platform.machine()
    print(f"{args.steps} steps x {sphere.count} views of {args.size}^3; machine: {machine}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as folder:
        for step in moving_blobs(args.steps, args.size):
            np.save(Path(folder) / f"{step.name}.npy", step.data)
        file_bytes = sum(f.stat().st_size for f in Path(folder).iterdir())
        local_wall, local = one_process(Path(folder), sphere)
        print(f"one process: {local_wall:.1f} s (numpy backend, {NumpyBackend().threads} threads)")
        figures = on_cluster(Path(folder), sphere, args.workers)
    report_cluster(figures, local_wall, args.steps, file_bytes)
    same = [v.entropy for v in local.views] == [v.entropy for v in figures["result"].views]
    print(f"  the same entropies as one process: {same}")


if __name__ == "__main__":
    main()
