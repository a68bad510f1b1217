# SPDX-License-Identifier: GPL-3.0-or-later
"""Backend comparison: ms per view (visibility + per-view sums) for each backend at 64^3, 128^3, 256^3.

All backends run side by side in one process on the same volume and the same 128 directions. Where
timing all 128 views would take longer than the per-figure budget (software GL, large sizes) a prefix of
the views is timed and the figure extrapolated: those are marked with '*'. Also times the 128 x 128
JS matrix on each backend that has one, against core's numpy version.

    .venv/bin/python bench/bench_backends.py [--sizes 64 128 256] [--views 128] [--budget 12]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from blender_viewsel.core.backend import VolumeFields  # noqa: E402
from blender_viewsel.core.progress import run  # noqa: E402
from blender_viewsel.gpu.numpy_backend import NumpyBackend  # noqa: E402


def make_volume(n: int, seed: int = 0):
    """A smooth random field through a ramp transfer function: blobs of opacity, most voxels kept."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    field = ndimage.gaussian_filter(rng.standard_normal((n, n, n)).astype(np.float32), sigma=n / 32)
    field = (field - field.min()) / (np.ptp(field) + 1e-12)
    opacity = np.clip((field - 0.45) * 0.2, 0.0, 1.0).astype(np.float32)
    inverse = np.where(opacity > 1e-3, 1.0 / np.maximum(opacity * 8.0, 1e-6), 0.0).astype(np.float32)
    return opacity, inverse


def directions(count: int, seed: int = 1) -> np.ndarray:
    d = np.random.default_rng(seed).standard_normal((count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def backends():
    """(label, factory, is_software) for each backend that can start here."""
    out = [("numpy", NumpyBackend, False)]
    try:
        from blender_viewsel.gpu.moderngl_backend import ModernGLBackend, create_context

        ctx = create_context()
        probe = ModernGLBackend(ctx=ctx)
        out.append(("moderngl", lambda: ModernGLBackend(ctx=ctx), probe.is_software))
        print(f"moderngl: {probe.renderer}")
    except Exception as error:  # noqa: BLE001 - a backend that cannot start is left out, with the reason
        print(f"moderngl: not available ({error})")
    try:
        import bpy  # noqa: F401

        from blender_viewsel.gpu.blender_backend import BlenderGPUBackend

        probe = BlenderGPUBackend()
        out.append(("blender", BlenderGPUBackend, probe.is_software))
        print(f"blender: {probe.renderer} [{probe.setup_note}]")
    except Exception as error:  # noqa: BLE001
        print(f"blender: not available ({error})")
    return out


def time_views(backend, dirs, budget: float) -> tuple[float, bool]:
    """(ms per view, extrapolated?): after a warm-up view, 4 views estimate the cost, then as many views as fit.

    The views go in the backend's ``sweep_order``, as the pipeline asks for them.
    """
    dirs = dirs[backend.sweep_order(dirs)]
    list(backend.summaries(dirs[:1]))  # builds shaders / axis layouts
    start = time.perf_counter()
    list(backend.summaries(dirs[:4]))
    estimate = (time.perf_counter() - start) / 4
    count = len(dirs) if estimate * len(dirs) <= budget else max(8, min(len(dirs), int(budget / estimate)))
    start = time.perf_counter()
    list(backend.summaries(dirs[:count]))
    return 1e3 * (time.perf_counter() - start) / count, count < len(dirs)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--views", type=int, default=128)
    parser.add_argument("--budget", type=float, default=12.0, help="seconds per figure before extrapolating")
    args = parser.parse_args(argv)
    dirs = directions(args.views)
    found = backends()
    labels = [label + (" (software GL)" if software else "") for label, _, software in found]
    print(f"\nms per view, {args.views} views, atoms of edge n/32 ('*': timed on fewer views, extrapolated)")
    print(f"{'size':>6}  " + "  ".join(f"{label:>24}" for label in labels))
    for n in args.sizes:
        opacity, inverse = make_volume(n)
        block = max(1, n // 32)
        cells = []
        for _, factory, _ in found:
            backend = factory()
            try:
                backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, block))
                ms, extrapolated = time_views(backend, dirs, args.budget)
                cells.append(f"{ms:9.2f}{'*' if extrapolated else ' '} ({ms * args.views / 1e3:6.1f} s)")
            except Exception as error:  # noqa: BLE001 - report the failure in the table, time the rest
                cells.append(f"failed: {str(error)[:14]}")
            finally:
                backend.close()
        print(f"{n:>5}^3  " + "  ".join(f"{cell:>24}" for cell in cells), flush=True)
    if args.sizes:
        n = min(args.sizes, key=lambda size: abs(size - 128))
        reference_backend = NumpyBackend()
        opacity, inverse = make_volume(n)
        reference_backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, max(1, n // 32)))
        mass = np.stack([s.atom_mass for s in reference_backend.summaries(dirs)])
        mass = mass[:, mass.any(axis=0)]
        p = mass / mass.sum(axis=1, keepdims=True)
        print(f"\nJS matrix, {p.shape[0]} x {p.shape[0]} views over {p.shape[1]} atoms (s)")
        try:
            from blender_viewsel.core.measures import js_matrix

            start = time.perf_counter()
            reference = js_matrix(p)
            print(f"{'core (numpy)':>24}: {time.perf_counter() - start:7.2f}")
        except ImportError:
            reference = None
        for label, factory, _ in found[1:]:  # found[0] is numpy, whose JS matrix is the core's, timed above
            backend = factory()
            run(backend.js_matrix_steps(p[:2]))
            start = time.perf_counter()
            got = run(backend.js_matrix_steps(p))
            note = "" if reference is None else f"   max |diff| {np.abs(got - reference).max():.1e} bits"
            print(f"{label:>24}: {time.perf_counter() - start:7.2f}{note}")
            backend.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
