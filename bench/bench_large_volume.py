# SPDX-License-Identifier: GPL-3.0-or-later
"""Large-volume benchmark: a uint16 TIFF stack and an OME-Zarr store, made here on the fly, far larger than the
copy scored at --max-resolution, read chunk by chunk against the disk's own read speed measured in the same run.

1. The stores: ``--shape X,Y,Z`` uint16 (2048,2048,1024 by default: 8 GiB each), a BigTIFF written page by page
   and an OME-Zarr 0.4 store (chunks 64x256x256 z,y,x, uncompressed, so its bytes on disk are its voxels), in
   ``--folder`` (default: a temporary folder on this machine's disk, removed afterwards unless ``--keep``).
2. The disk's read speed: every byte of the store read in 64 MiB blocks, from the disk (each file's pages
   dropped from the page cache first with ``posix_fadvise(DONTNEED)``, as for every cold read here).
3. ``read_volume(store, max_resolution=N)`` in a fresh process, cold: its time, bytes read per second against
   the disk's, and its peak RSS against the size of the copy it makes (and against a process that only imports
   the readers). The memory floor of the guide is printed too: one read and write pass over the full volume
   in float32, scaled from a pass over 256^3 (it is what a dense read would at least cost).
4. ``python -m blender_viewsel evaluate STACK --max-resolution N`` in a fresh process, cold (TIFF only; the
   whole run: read, score 128 views, regions): time and peak RSS.

    .venv/bin/python bench/bench_large_volume.py [--shape 2048,2048,1024] [--max-resolution 256] [--keep]

The machine's load (``os.getloadavg``) is printed beside the figures: judge by the ratios to the disk's speed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from blender_viewsel.core.chunked import chunked_bytes, downsampled_shape  # noqa: E402

BLOCK = 64 << 20


def _pages(shape, coarse: int = 4):
    """Page k (uint16, y rows, x columns) of a volume with a few bright spherical shells on a dim background.

    NOTE: cheap on purpose, as the stores are what is measured and the machine may be shared: each page is worked
    out on a grid ``coarse`` times coarser in x and y, then each value repeated over its ``coarse`` x ``coarse``
    pixels (every page differs; within a page, blocks of 4 x 4 pixels are alike).
    """
    x, y, z = shape
    yy, xx = np.mgrid[0 : y // coarse, 0 : x // coarse].astype(np.float32)
    yy, xx = (yy + 0.5) * coarse / y, (xx + 0.5) * coarse / x
    centres = [(0.35, 0.4, 0.5, 0.18), (0.65, 0.6, 0.45, 0.12), (0.5, 0.5, 0.5, 0.3)]
    planes = [(xx - cx) ** 2 + (yy - cy) ** 2 for cx, cy, _, _ in centres]

    def page(k: int) -> np.ndarray:
        small = np.full(planes[0].shape, 300.0, dtype=np.float32)
        for plane, (_, _, cz, radius) in zip(planes, centres, strict=True):
            r = np.sqrt(plane + np.float32((k / z - cz) ** 2))
            small += 3000.0 * np.exp(-(((r - radius) / 0.02) ** 2))
        return np.repeat(np.repeat(small.astype(np.uint16), coarse, axis=0), coarse, axis=1)

    return page


def write_stores(tiff: Path, store: Path, shape) -> None:
    """The BigTIFF stack (page by page) and the OME-Zarr 0.4 store (uncompressed 64x256x256 chunks), in one pass."""
    import tifffile
    import zarr

    x, y, z = shape
    group = zarr.open_group(str(store), mode="w", zarr_format=2)
    array = group.create_array("0", shape=(z, y, x), chunks=(64, 256, 256), dtype="uint16", compressors=None,
                               config={"write_empty_chunks": True})  # fmt: skip
    axes = [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
    scale = [{"type": "scale", "scale": [2.0, 0.5, 0.5]}]
    group.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [{"path": "0",
                                   "coordinateTransformations": scale}]}]  # fmt: skip
    page = _pages(shape)
    with tifffile.TiffWriter(tiff, bigtiff=True) as tif:
        for k0 in range(0, z, 64):
            block = np.stack([page(k) for k in range(k0, min(z, k0 + 64))])
            for plane in block:
                tif.write(plane, contiguous=True, photometric="minisblack")
            array[k0 : k0 + len(block)] = block


def files_of(store: Path) -> list[Path]:
    return [store] if store.is_file() else sorted(p for p in store.rglob("*") if p.is_file())


def drop_cache(store: Path) -> None:
    """Drop the store's pages from the page cache, so the next read comes from the disk."""
    for file in files_of(store):
        fd = os.open(file, os.O_RDONLY)
        try:
            os.fsync(fd)
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def disk_read(store: Path) -> tuple[int, float]:
    """(bytes, seconds) of reading every byte of the store from the disk."""
    drop_cache(store)
    total, start = 0, time.perf_counter()
    for file in files_of(store):
        with open(file, "rb", buffering=0) as handle:
            while chunk := handle.read(BLOCK):
                total += len(chunk)
    return total, time.perf_counter() - start


def memory_pass(voxels: int) -> float:
    """Seconds of one read and write pass over ``voxels`` float32 values, scaled from the best of 10 at 256^3."""
    a = np.random.default_rng(0).random(256**3, dtype=np.float32)
    b = np.empty_like(a)
    best = min(_timed(lambda: np.multiply(a, 1.0001, out=b)) for _ in range(10))
    return best * voxels / a.size


def _timed(call) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


# NOTE: peak RSS is the process's own VmHWM: getrusage's ru_maxrss keeps the parent's peak across fork and exec.
_HWM = "int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) * 1024"
_READ = f"""
import json, sys, time
from blender_viewsel.core.formats import read_volume
start = time.perf_counter()
copy = read_volume(sys.argv[1], max_resolution=int(sys.argv[2]))
print(json.dumps({{"seconds": time.perf_counter() - start, "shape": copy.shape, "full": copy.full.shape,
                  "peak": {_HWM}}}))
"""
_IMPORTS = f"""
import json
import blender_viewsel.core.formats, scipy.sparse, tifffile, zarr
print(json.dumps({{"peak": {_HWM}}}))
"""


def child(code: str, *args: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def evaluate(store: Path, edge: int, out: Path) -> tuple[float, int]:
    """(seconds, peak RSS bytes) of one cold ``evaluate`` process (its VmHWM, polled until it ends)."""
    drop_cache(store)
    argv = [sys.executable, "-m", "blender_viewsel", "evaluate", str(store), "--max-resolution", str(edge),
            "--backend", "numpy", "--quiet", "--no-timings", "--json", str(out)]  # fmt: skip
    start = time.perf_counter()
    process = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak = 0
    while process.poll() is None:
        try:
            with open(f"/proc/{process.pid}/status") as status:
                peak = max(peak, next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmHWM")))
        except (OSError, StopIteration):  # it has just ended
            pass
        time.sleep(0.1)
    if process.returncode:
        raise SystemExit(f"evaluate failed with exit code {process.returncode}")
    return time.perf_counter() - start, peak


def mib(count: float) -> str:
    return f"{count / 2**20:,.0f} MiB"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--shape", default="2048,2048,1024")
    parser.add_argument("--max-resolution", type=int, default=256)
    parser.add_argument("--folder", default=None)
    parser.add_argument("--keep", action="store_true")
    args = parser.parse_args()
    shape = tuple(int(n) for n in args.shape.split(","))
    edge = args.max_resolution
    folder = Path(args.folder or tempfile.mkdtemp(prefix="viewsel_large_", dir="/var/tmp"))
    folder.mkdir(parents=True, exist_ok=True)
    copy_shape = downsampled_shape(shape, edge)
    copy_bytes = int(np.prod(copy_shape)) * 4
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}; Python {platform.python_version()}; store folder {folder}")  # fmt: skip
    print(f"volume {'x'.join(map(str, shape))} uint16 ({mib(np.prod(shape) * 2)}); copy scored at "
          f"--max-resolution {edge}: {'x'.join(map(str, copy_shape))} float32 ({mib(copy_bytes)}); "
          f"chunked.chunked_bytes estimate {mib(chunked_bytes(shape, edge))}")  # fmt: skip
    floor = memory_pass(int(np.prod(shape)))
    print(f"memory floor (one float32 read+write pass over the full volume, from 256^3): {floor:.1f} s")
    imports = child(_IMPORTS)["peak"]
    print(f"a process that only imports the readers: peak RSS {mib(imports)}")
    stores = {"TIFF stack": folder / "stack.tif", "OME-Zarr 0.4": folder / "store.zarr"}
    try:
        seconds = _timed(lambda: write_stores(*stores.values(), shape))
        print(f"both stores written in {seconds:.0f} s")
        for name, store in stores.items():
            size, disk_seconds = disk_read(store)
            print(f"\n{name}: {mib(size)} on disk")
            print(f"  disk read (cold, 64 MiB blocks): {disk_seconds:.1f} s = {size / disk_seconds / 1e6:.0f} MB/s")
            drop_cache(store)
            read = child(_READ, str(store), str(edge))
            rate = size / read["seconds"] / 1e6
            print(
                f"  read_volume(max_resolution={edge}), cold: {read['seconds']:.1f} s = {rate:.0f} MB/s, "
                f"{read['seconds'] / disk_seconds:.2f}x the disk read; copy {'x'.join(map(str, read['shape']))}"
            )
            print(f"  peak RSS {mib(read['peak'])} = {read['peak'] / copy_bytes:.1f}x the copy scored "
                  f"({mib(copy_bytes)}); {mib(read['peak'] - imports)} above the imports; "
                  f"{read['peak'] / size * 100:.1f}% of the store")  # fmt: skip
            if name.startswith("TIFF"):
                run_seconds, peak = evaluate(store, edge, folder / "result.json")
                result = json.loads((folder / "result.json").read_text())
                print(f"  evaluate --max-resolution {edge} (cold, 128 views): {run_seconds:.1f} s, peak RSS "
                      f"{mib(peak)}; best view {result['best']}, shape {result['shape']} scored "
                      f"{result['scored_shape']}")  # fmt: skip
            shutil.rmtree(store) if store.is_dir() else store.unlink() if not args.keep else None
    finally:
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
