# SPDX-License-Identifier: GPL-3.0-or-later
"""Regions and representatives (issue 20): the method before against today's, on four figures.

For each volume, 128 views, 5 regions: the regions' sizes (largest / smallest), the cameras whose entropy is
at or above the median of all views, the smallest angle between two cameras, and their coverage (the share
of what all views see, ``core.coverage``) with the share of 1000 random sets of 5 views it beats. "before" is
the method up to issue 20: average-linkage clustering of sqrt(JS / 2), each region's highest-entropy view,
representatives kept a JS threshold apart. "today" is the Result's own (``core.partition``). Both on the
same JS matrix and the same coverage voxels. The time is that of choosing the regions alone.

    .venv/bin/python bench/bench_partition.py [--engine PATH.nrrd]

The engine CT is not shipped; ``../shared/data/engine.nrrd`` is used where it is there.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.cluster.hierarchy import cut_tree, linkage
from scipy.spatial.distance import squareform

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_pipeline import volume  # noqa: E402

from blender_viewsel.core import pipeline, preparation  # noqa: E402
from blender_viewsel.core.formats import read_volume  # noqa: E402
from blender_viewsel.core.settings import Settings  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import tessellate  # noqa: E402
from blender_viewsel.core.volume import VolumeData, downsample  # noqa: E402
from blender_viewsel.gpu.numpy_backend import NumpyBackend  # noqa: E402

REGIONS = 5
DEMO_TF = "0.45:0,0.55:0.015,0.75:0.03,0.85:0.7,1:0.9"


def before(js: np.ndarray, entropy: np.ndarray, separation: float) -> tuple[np.ndarray, list[int]]:
    """The regions and representatives as chosen up to issue 20 (the baseline)."""
    content = np.sqrt(np.clip(js, 0.0, 2.0) / 2.0)
    content = (content + content.T) / 2.0
    np.fill_diagonal(content, 0.0)
    labels = cut_tree(linkage(squareform(content, checks=False), method="average"), n_clusters=REGIONS).ravel()
    orders = [np.flatnonzero(labels == r)[np.argsort(-entropy[labels == r], kind="stable")] for r in range(REGIONS)]
    chosen: list[int] = []
    for r in sorted(range(REGIONS), key=lambda r: -entropy[orders[r][0]]):
        chosen.append(int(next((v for v in orders[r] if all(js[v, c] >= separation for c in chosen)), orders[r][0])))
    return labels, chosen


def figures(labels, cameras, entropy, directions, seen, rng) -> str:
    sizes = np.bincount(labels, minlength=len(cameras))
    good = int(np.count_nonzero(entropy[cameras] >= np.median(entropy)))
    cosines = directions[cameras] @ directions[cameras].T
    np.fill_diagonal(cosines, -1.0)
    angle = np.degrees(np.arccos(np.clip(cosines.max(), -1.0, 1.0)))
    share = seen.share(cameras)
    beats = np.mean([seen.share(rng.choice(len(entropy), len(cameras), replace=False)) < share for _ in range(1000)])
    return (f"{'/'.join(map(str, sorted(sizes.tolist(), reverse=True))):>18} {sizes.max() / sizes.min():>5.1f}"
            f" {good:>3}/{len(cameras)} {angle:>6.1f} {seen.relative(cameras):>6.0%} {beats:>6.0%}")  # fmt: skip


def compare(name: str, data: VolumeData, tf: str) -> None:
    sphere, backend = tessellate("octahedron", 2), NumpyBackend()
    provider = preparation.SingleVolume(data, parse_transfer_function(tf), Settings(partitions=REGIONS), backend)
    result, found, js = pipeline.measured_run(provider, sphere, backend)
    entropy = np.array([v.entropy for v in result.views])
    start = time.perf_counter()
    pipeline.view_measures(js, sphere, entropy, provider.settings, found.seen)
    today_s = time.perf_counter() - start
    start = time.perf_counter()
    labels, cameras = before(js, entropy, found.separation)
    before_s = time.perf_counter() - start
    for label, regions, chosen, seconds in (
        ("before", labels, cameras, before_s),
        ("today", found.partition.labels, found.partition.representatives.tolist(), today_s),
    ):
        row = figures(regions, chosen, entropy, sphere.directions, found.seen, np.random.default_rng(0))
        print(f"{name:>16} {label:>6} {row} {seconds * 1e3:>8.0f}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--engine", type=Path, default=ROOT.parent / "shared" / "data" / "engine.nrrd")
    args = parser.parse_args()
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{REGIONS} regions of 128 views (octahedron:2), numpy backend")
    print(f"{'volume':>16} {'method':>6} {'region sizes':>18} {'ratio':>5} {'good':>5} {'angle':>6} {'covers':>6} "
          f"{'beats':>6} {'ms':>8}")  # fmt: skip
    tooth = read_volume(ROOT / "data" / "tooth.nrrd")
    compare("tooth, demo tf", tooth, DEMO_TF)
    compare("tooth, bone tf", tooth, "0.4:0,0.6:0.6,1:0.9")
    compare("bonsai at 128", downsample(read_volume(ROOT / "data" / "bonsai.nrrd"), 128), "ramp")
    compare("dense at 128", volume("dense", 128), "0.45:0,0.6:0.3,1:0.8")
    if args.engine.is_file():
        compare("engine at 128", downsample(read_volume(args.engine), 128), "ramp")
    print(
        "ratio: largest / smallest region; good: cameras at or above the median entropy; angle: the smallest "
        "between two cameras (degrees); covers: of what all views see; beats: random sets of 5 views it beats"
    )


if __name__ == "__main__":
    main()
