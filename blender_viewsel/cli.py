# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``python -m blender_viewsel evaluate ...`` and ``blender -b --command viewsel ...``.

One parser serves both. ``main(argv)`` returns the exit code: 0 on success,
2 on bad input (a one-line message on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import sys
import time

from .core.errors import USER_ERRORS, ViewselError, user_error

EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    from .core.formats import volume_help
    from .core.noteworthiness import DEFAULT_BINS, DEFAULT_OPACITY_THRESHOLD, IMPORTANCE_MODES
    from .core.partition import REPRESENTATIVES
    from .core.transfer_function import PRESET_HELP
    from .core.view_sphere import DEFAULT_SPHERE
    from .gpu import BACKENDS

    parser = argparse.ArgumentParser(
        prog="blender_viewsel", description="Suggest camera views for volume rendering (Bordoloi & Shen 2005)."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    ev = commands.add_parser("evaluate", help="score views of a volume (or a time series)")
    ev.add_argument("volume", nargs="+", help=volume_help())

    read = ev.add_argument_group("reading")
    read.add_argument("--grid", help="VDB grid (default 'density' or the only float grid); NetCDF variable")
    read.add_argument("--step", type=int, help="take one step of a 4D file")
    read.add_argument("--shape", help="X,Y,Z of a .raw file")
    read.add_argument("--dtype", help="element type of a .raw file (uint8, <u2, float32, ...)")
    read.add_argument("--nan-as-zero", action="store_true", help="treat NaN/Inf voxels as empty")
    read.add_argument("--max-resolution", type=int, help="score a copy downsampled to this longest axis")

    tf = ev.add_argument_group("transfer function and noteworthiness")
    tf.add_argument("--tf", default="ramp", help=f"V:A,V:A,... over [0,1], or a preset: {PRESET_HELP}")
    tf.add_argument("--tf-range", help="LO,HI: data values mapped to 0 and 1 (default: min,max)")
    tf.add_argument("--bins", type=int, default=DEFAULT_BINS, help="histogram bins for value information")
    tf.add_argument("--opacity-threshold", type=float, default=DEFAULT_OPACITY_THRESHOLD)
    tf.add_argument("--importance", help="importance volume on the same grid")
    tf.add_argument("--importance-mode", choices=IMPORTANCE_MODES, default="multiply")

    views = ev.add_argument_group("views")
    where = views.add_mutually_exclusive_group()
    where.add_argument("--sphere", help=f"octahedron:N or icosahedron:N (default {DEFAULT_SPHERE})")
    where.add_argument("--views", type=int, help="pick the tessellation nearest this many views")
    where.add_argument("--directions", help=".npy (V, 3) array of directions toward the camera")
    views.add_argument("--backend", choices=BACKENDS, default="auto")

    regions = ev.add_argument_group("measures and regions")
    regions.add_argument("--partitions", type=int, help="number of view regions K (default 5, or one per view)")
    regions.add_argument("--representative", choices=REPRESENTATIVES, default="entropy")
    regions.add_argument("--likelihood-threshold", type=float, help="JS bits (default: 10th percentile)")
    regions.add_argument("--separation", type=float, help="JS bits between representatives (default: as above)")
    regions.add_argument("--angular-weight", type=float, default=0.0, help="blend of angle into the distance")
    regions.add_argument(
        "--atom-budget", type=int, help="most atoms in the JS matrix (default: 2^18, 2^19 past 2^24 voxels)"
    )

    series = ev.add_argument_group("time series")
    series.add_argument("--k", type=float, default=0.9, help="weight of change in noteworthiness (0 < k < 1)")
    series.add_argument("--segments", type=int, help="best view per segment (default: where the best changes)")
    series.add_argument("--path-penalty", type=float, default=0.5, help="bits per radian of camera motion")
    series.add_argument("--max-turn", type=float, default=30.0, help="degrees of camera motion per step")
    series.add_argument("--plot", help="PNG of conditional entropy over time")

    out = ev.add_argument_group("output")
    out.add_argument("--json", help="write the result here")
    out.add_argument("--no-timings", action="store_true", help="leave timings out (byte-for-byte reproducible)")
    out.add_argument("--quiet", action="store_true", help="no progress bar")
    out.add_argument("--blend", help="(needs bpy) import, make cameras and save this .blend")
    out.add_argument("--render", help="(needs bpy) render stills of the cameras into this folder")
    out.add_argument("--map", help="(needs bpy) write the view-sphere map PNG here")
    out.add_argument("--resolution", type=int, default=128, help="still size in pixels")
    out.add_argument("--samples", type=int, default=8, help="Cycles samples per still")
    out.add_argument("--engine", choices=("CYCLES", "BLENDER_EEVEE_NEXT", "EEVEE"), default="CYCLES")
    return parser


class ProgressBar:
    """A one-line bar on stderr, redrawn at most ten times a second."""

    def __init__(self, stream=None, enabled: bool = True, width: int = 30):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.width = width
        self._last = 0.0
        self._start = time.perf_counter()

    def update(self, fraction: float, message: str, force: bool = False) -> None:
        now = time.perf_counter()
        if not self.enabled or (not force and now - self._last < 0.1):
            return
        self._last = now
        filled = int(round(self.width * min(max(fraction, 0.0), 1.0)))
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r[{bar}] {100 * fraction:5.1f}% {now - self._start:6.1f}s {message[:40]:<40}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(1.0, "done", force=True)
            self.stream.write("\n")
            self.stream.flush()


def drain(generator, bar: ProgressBar):
    """Run a pipeline generator to the end, feeding the bar; return its result."""
    while True:
        try:
            progress = next(generator)
        except StopIteration as stop:
            bar.close()
            return stop.value
        bar.update(progress.fraction, progress.message)


def load_sphere(args):
    from .core.view_sphere import DEFAULT_SPHERE, load_directions, parse_sphere, sphere_for_view_count

    if args.directions:
        return load_directions(args.directions)
    if args.views is not None:
        return sphere_for_view_count(args.views)
    return parse_sphere(args.sphere or DEFAULT_SPHERE)


def read_kwargs(args) -> dict:
    return dict(grid=args.grid, shape=args.shape, dtype=args.dtype, nan_as_zero=args.nan_as_zero)


def evaluate_command(args, log=print) -> int:
    from .core.formats import read_importance
    from .core.pipeline import evaluate
    from .core.settings import Settings
    from .core.transfer_function import parse_transfer_function, parse_value_range
    from .gpu import select_backend

    tf = parse_transfer_function(args.tf, parse_value_range(args.tf_range))
    sphere = load_sphere(args)
    settings = Settings.from_options(args)
    if len(args.volume) > 1 or _is_series(args):
        return _evaluate_series(args, tf, sphere, settings, log)
    volume = _read_one(args)
    importance = read_importance(args.importance, volume, **read_kwargs(args)) if args.importance else None
    backend, reason = select_backend(args.backend, log=lambda m: log(m, file=sys.stderr))
    log(f"backend: {reason}", file=sys.stderr)
    result = drain(evaluate(volume, tf, sphere, backend, settings, importance), ProgressBar(enabled=not args.quiet))
    return _finish(args, result, log)


def _read_one(args):
    """The volume to score: a file, or one --step of a 4D file or of a NetCDF variable."""
    from .core import series
    from .core.formats import is_series_file, read_volume

    path = args.volume[0]
    if args.step is not None and is_series_file(path):
        steps = series.read_series(path, **read_kwargs(args))
        if not 0 <= args.step < len(steps):
            raise ViewselError(f"--step {args.step} is out of range: the series has steps 0..{len(steps) - 1}", path)
        return steps[args.step]
    return read_volume(path, step=args.step, **read_kwargs(args))


def _is_series(args) -> bool:
    from .core import series

    return args.step is None and series.is_series(args.volume[0], grid=args.grid)


def _evaluate_series(args, tf, sphere, settings, log) -> int:
    from .core import drawing, series, timevarying
    from .core.settings import SeriesOptions
    from .gpu import select_backend

    if args.importance:
        raise ViewselError("--importance is for a single volume; a time series weighs voxels by their change")
    steps = series.read_series(args.volume, **read_kwargs(args))
    backend, reason = select_backend(args.backend, log=lambda m: log(m, file=sys.stderr))
    log(f"backend: {reason}", file=sys.stderr)
    options = SeriesOptions(k=args.k, segments=args.segments, path_penalty=args.path_penalty, max_turn=args.max_turn)
    generator = timevarying.evaluate_series(steps, tf, sphere, backend, settings, options)
    result = drain(generator, ProgressBar(enabled=not args.quiet))
    if args.plot:
        drawing.write_entropy_plot(result, args.plot)
    return _finish(args, result, log)


def _finish(args, result, log) -> int:
    for note in result.notes:
        log(f"note: {note}", file=sys.stderr)
    log(format_table(result))
    if args.json:
        result.write(args.json, timings=not args.no_timings)
        log(f"wrote {args.json}", file=sys.stderr)
    if args.blend or args.render or args.map:
        from .scene import headless

        headless.build_scene(args, result, log)
    return 0


def format_table(result) -> str:
    """The representatives, best first: what a user reads after a run."""
    sizes = result.region_sizes()
    lines = [
        f"{result.source}  {'x'.join(map(str, result.shape))}  {len(result.views)} views  backend {result.backend}",
        f"{'rank':>4} {'view':>5}  {'direction (x, y, z)':<26} {'entropy':>8} {'likely':>7} "
        f"{'unstable':>8} {'size':>5}",
    ]
    for rank, index in enumerate(result.representatives, 1):
        view = result.views[index]
        direction = "(" + ", ".join(f"{c:+.3f}" for c in view.direction) + ")"
        unstable = "-" if view.instability is None else f"{view.instability:.4f}"
        lines.append(
            f"{rank:>4} {index:>5}  {direction:<26} {view.entropy:>8.4f} {view.likelihood:>7.3f} "
            f"{unstable:>8} {sizes[view.partition]:>5}"
        )
    lines.append(f"best view: {result.best} (entropy {result.views[result.best].entropy:.4f} bits)")
    return "\n".join(lines)


def main(argv: list[str] | None = None, log=print) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "evaluate":
            return evaluate_command(args, log)
    except USER_ERRORS as error:
        log(f"error: {user_error(error)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        log("error: out of memory; try --max-resolution with a smaller size", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        log("cancelled", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command}")
    return EXIT_BAD_INPUT


def blender_command(argv: list[str]) -> int:
    """Handler for ``bpy.utils.register_cli_command('viewsel', ...)``."""
    return main(argv)
