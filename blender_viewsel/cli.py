# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``python -m blender_viewsel evaluate ...`` and ``blender -b --command viewsel ...``.

One parser serves both. ``main(argv)`` returns the exit code: 0 on success,
2 on bad input or an output that cannot be written (a one-line message on stderr,
never a traceback), 130 when interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings

from .core.errors import USER_ERRORS, ViewselError, user_error

EXIT_BAD_INPUT = 2
EXIT_CANCELLED = 130


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m`` and ``blender -b --command viewsel``; the options' arguments are generated."""
    parser = argparse.ArgumentParser(
        prog="blender_viewsel", description="Suggest camera views for volume rendering (Bordoloi & Shen 2005)."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    ev = commands.add_parser("evaluate", help="score views of a volume (or a time series)")
    _input_arguments(ev)
    _view_arguments(ev)
    _series_arguments(ev)
    _explore_arguments(ev)
    _output_arguments(ev)
    _scene_arguments(ev)
    _cluster_arguments(ev)
    _batch_parser(commands)
    _score_parser(commands)
    return parser


# Settings options the help lists with reading or the transfer function; the others under "measures and regions".
_SETTINGS_ELSEWHERE = ("max_resolution", "bins", "opacity_threshold", "importance_mode")


def _input_arguments(ev, one: bool = False) -> None:
    """The volume (``one``: a single file), how it is read, and its transfer function and noteworthiness."""
    from .core.formats import volume_help
    from .core.settings import ReadingOptions, Settings
    from .core.transfer_function import PRESET_HELP

    ev.add_argument("volume", nargs=1 if one else "*", help=volume_help())
    read = ev.add_argument_group("reading")
    if not one:
        read.add_argument(
            "--object",
            metavar="NAME",
            help="(in Blender: blender -b FILE.blend --command viewsel evaluate --object NAME) score this volume "
            "object of the open .blend as its material renders it, in the scene as it sits (--tf: with that "
            "transfer function instead); --blend, --render, --map and --tour then add to that scene",
        )
    add_options(read, *ReadingOptions.described(), Settings.described_option("max_resolution"))
    if not one:
        read.add_argument(
            "--no-series",
            action="store_true",
            help="score the one file given, even when numbered siblings beside it (scan1.npy, scan2.npy) make a series",
        )

    tf = ev.add_argument_group("transfer function and noteworthiness")
    tf.add_argument("--tf", help=f"V:A,V:A,... over [0,1], or a preset: {PRESET_HELP} (default: ramp)")
    tf.add_argument("--tf-range", help="LO,HI: data values mapped to 0 and 1 (default: min,max)")
    add_options(tf, Settings.described_option("bins"), Settings.described_option("opacity_threshold"))
    tf.add_argument("--importance", help="importance volume on the same grid")
    add_options(tf, Settings.described_option("importance_mode"))


def _view_arguments(ev) -> None:
    from .core.settings import Settings, ViewOptions

    views = ev.add_argument_group("views")
    where = views.add_mutually_exclusive_group()
    add_options(where, ViewOptions.described_option("sphere"))
    where.add_argument("--views", type=int, help="pick the tessellation nearest this many views")
    where.add_argument("--directions", help=".npy (V, 3) array of directions toward the camera")
    add_options(views, ViewOptions.described_option("backend"))

    regions = ev.add_argument_group("measures and regions")
    add_options(regions, *(o for o in Settings.described() if o.name not in _SETTINGS_ELSEWHERE))


def _series_arguments(ev) -> None:
    from .core.settings import SeriesOptions

    series = ev.add_argument_group("time series")
    add_options(series, *SeriesOptions.described())
    series.add_argument("--plot", help="PNG of conditional entropy over time")


def _output_arguments(ev) -> None:
    from .core.settings import StillsOptions

    out = ev.add_argument_group("output")
    out.add_argument("--json", help="write the result here")
    out.add_argument("--no-timings", action="store_true", help="leave timings out (byte-for-byte reproducible)")
    out.add_argument("--quiet", action="store_true", help="no progress bar")
    out.add_argument("--blend", help="(needs bpy) import, make cameras and save this .blend")
    out.add_argument("--render", help="(needs bpy) render stills of the cameras into this folder")
    out.add_argument("--map", help="(needs bpy) write the view-sphere map PNG here")
    add_options(out, *StillsOptions.described())


def add_options(group, *options) -> None:
    """An argparse argument per described option (``core.options.Option``) that has a command-line flag."""
    for option in options:
        if not option.cli:
            continue
        if option.kind is bool:
            group.add_argument(option.flag, action="store_true", help=option_help(option))
            continue
        closed = bool(option.choices) and not option.open_choices
        group.add_argument(
            option.flag,
            type=option.parse_choice if closed else _value_or_word(option),
            choices=option.values if closed else None,
            default=option.default,
            help=option_help(option),
        )


def _value_or_word(option):
    """argparse's type for an option: its kind, or one of its words (``Option.words``) as it is."""
    if not option.words:
        return option.kind

    def parse(text: str):
        return text if text in option.words else option.kind(text)

    parse.__name__ = option.kind.__name__  # argparse names the type in its error: "invalid int value"
    return parse


def option_help(option) -> str:
    """An option's help for ``--help``: what it is, its unit, then its range, its choices and its default."""
    text = option.help + (f", in {option.unit}" if option.unit else "")
    notes = [option.range_text()]
    if not option.open_choices:
        notes += [f"{c.value}: {c.help}" for c in option.choices if c.help]
    if option.default is None:
        notes.append(f"default: {option.automatic_means}" if option.automatic_means else "")
    elif option.kind is not bool:
        notes.append(f"default: {option.default}")
    notes = [note for note in notes if note]
    return (text + (f" ({'; '.join(notes)})" if notes else "")).replace("%", "%%")  # argparse formats help with %


class ProgressBar:
    """A one-line bar on stderr, redrawn at most ten times a second, with the time left once it can be told."""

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
        elapsed = now - self._start
        self.stream.write(f"\r[{bar}] {100 * fraction:5.1f}% {elapsed:6.1f}s {time_left(fraction, elapsed):>11} "
                          f"{message[:40]:<40}")  # fmt: skip
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.update(1.0, "done", force=True)
            self.stream.write("\n")
            self.stream.flush()


def time_left(fraction: float, elapsed: float) -> str:
    """ "~3m20s left" from the share done so far, once there is enough of it to tell (5% and 2 s); else ""."""
    if not 0.05 <= fraction < 1.0 or elapsed < 2.0:
        return ""
    seconds = round(elapsed * (1.0 - fraction) / fraction)
    return f"~{seconds // 60}m{seconds % 60:02d}s left" if seconds >= 60 else f"~{seconds}s left"


def views_of(args):
    """The views ``--directions`` (a file), ``--views`` or ``--sphere`` name, as ``api.view_sphere`` takes them."""
    from pathlib import Path

    if args.directions:
        return Path(args.directions)
    return args.views if args.views is not None else args.sphere


def _stderr(log):
    """``log`` for the API's remarks: they go to stderr, the table to stdout."""
    return lambda message: log(message, file=sys.stderr)


def _progress(args, run):
    """``run(progress)`` with the progress bar (unless ``--quiet``); its result."""
    bar = ProgressBar(enabled=not args.quiet)
    result = run(bar.update)
    bar.close()
    return result


def evaluate_command(args, log=print) -> int:
    from . import api
    from .core import drawing
    from .core.settings import ExploreOptions, ReadingOptions, SeriesOptions, Settings

    if args.object is not None:
        return evaluate_object_command(args, log)
    if not args.volume:
        raise ViewselError(
            "give the volume file(s) to score, or --object NAME in Blender (a volume of the open .blend)"
        )
    reading = ReadingOptions.from_options(args)
    sources = api.find_sources(args.volume, reading, series=False if args.no_series else None)
    check_outputs(args, (*sources.files, args.importance, args.directions))
    check_scene_options(args)  # before the work, not after it, when the scene is built
    if sources.series and args.importance:
        raise ViewselError("--importance is for a single volume; a time series weighs voxels by their change")
    if not sources.series and args.plot:
        raise ViewselError(
            f"--plot draws each step's entropy over time: it needs a time series, and {args.volume[0]} is one volume"
        )
    common = dict(tf_range=args.tf_range, views=views_of(args), settings=Settings.from_options(args),
                  explore=ExploreOptions.from_options(args), reading=reading, backend=args.backend,
                  cluster=_cluster(args), log=_stderr(log))  # fmt: skip
    if sources.series:
        result = _progress(args, lambda progress: api.evaluate_series(
            sources, args.tf, series=SeriesOptions.from_options(args), progress=progress, **common
        ))  # fmt: skip
        if args.plot:
            drawing.write_entropy_plot(result, args.plot)
            log(f"wrote {args.plot}", file=sys.stderr)
    else:
        result = _progress(args, lambda progress: api.evaluate(
            sources.paths[0], args.tf, importance=args.importance, progress=progress, **common
        ))  # fmt: skip
    return _finish(args, result, log, told=(sources.note,) if sources.note else ())


def _cluster(args):
    """The ``ClusterOptions`` of ``--scheduler``, or None without it."""
    from .runs.cluster import ClusterOptions

    return ClusterOptions.from_options(args) if args.scheduler else None


def check_outputs(args, inputs) -> None:
    """Refuse, before any work, an output that cannot be written or would overwrite one of ``inputs``."""
    from .core.paths import check_distinct, check_output

    files = (("--json", args.json), ("--plot", args.plot), ("--map", args.map), ("--blend", args.blend))
    for option, value in files:
        check_output(value, option, inputs)
    check_distinct((*files, ("--render-tour", args.render_tour)))
    check_output(args.render, "--render", inputs, folder=True)
    check_tour_output(args, inputs)


def _finish(args, result, log, told=(), scene=None) -> int:
    """Tell the notes (but ``told``, said as the run began), print the table, write the files.

    ``scene``: what builds the scene half (None: a fresh scene from the files, ``build_scene``)."""
    for note in result.notes:
        if note not in told:
            log(f"note: {note}", file=sys.stderr)
    table_failed = _print_table(format_table(result) + format_exploration(result), log)
    if args.json:
        result.write(args.json, timings=not args.no_timings)
        log(f"wrote {args.json}", file=sys.stderr)
    if wants_scene(args):
        (scene or (lambda: build_scene(args, result, log)))()
    if table_failed is not None:
        raise table_failed
    return 0


def _print_table(text: str, log) -> ViewselError | None:
    """Print on stdout; a closed or full stdout is returned, not raised, so that the files are still written."""
    try:
        log(text)
        if sys.stdout is not None:
            sys.stdout.flush()
    except OSError as error:
        return _stdout_failed(error)
    return None


def _stdout_failed(error: OSError) -> ViewselError:
    """The error to report for a stdout that cannot be written (``| head -c 0``, ``>/dev/full``).

    NOTE: stdout is then pointed at /dev/null, so that Python's own flush at exit does not fail again
    with an "Exception ignored" traceback.
    """
    with contextlib.suppress(OSError, AttributeError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return ViewselError(f"cannot write to standard output ({error.strerror or error})")


def evaluate_object_command(args, log=print) -> int:
    """``evaluate --object NAME``: a volume object of the open .blend, scored as its material renders it."""
    from . import api
    from .core.settings import ExploreOptions, SeriesOptions, Settings
    from .scene import volume

    if args.volume:
        raise ViewselError("--object scores a volume of the open .blend: give no volume files with it")
    if args.tf_range and not args.tf_given:
        raise ViewselError("--tf-range maps --tf's values: with --object and no --tf, the material says the mapping")
    check_outputs(args, (args.importance, args.directions))
    check_scene_options(args)
    explore, sphere, settings = ExploreOptions.from_options(args), views_of(args), Settings.from_options(args)
    obj, steps, tf = _object_inputs(args)
    frame = volume.current_frame(obj)
    if len(steps) > 1:
        if explore.perspective or explore.refine or args.importance:
            raise ViewselError(f"{args.object!r} is a volume sequence: --projection perspective, --refine and "
                               "--importance are for one volume")  # fmt: skip
        result = _progress(args, lambda progress: api.evaluate_series(
            steps, tf, views=sphere, settings=settings, series=SeriesOptions.from_options(args), explore=explore,
            backend=args.backend, progress=progress, log=_stderr(log),
        ))  # fmt: skip
    else:
        if args.plot:
            raise ViewselError(f"--plot draws a time series' entropy over time, and {args.object!r} is one volume")
        result = _progress(args, lambda progress: api.evaluate(
            steps[0], tf, views=sphere, settings=settings, explore=explore, importance=args.importance,
            backend=args.backend, progress=progress, log=_stderr(log),
        ))  # fmt: skip
    volume.note_frame(result, frame)
    if args.plot:
        from .core import drawing

        drawing.write_entropy_plot(result, args.plot)
        log(f"wrote {args.plot}", file=sys.stderr)
    return _finish(args, result, log, scene=lambda: _object_scene(args, obj, result, log))


def _object_inputs(args):
    """(the volume object ``--object`` names, its steps as scored, the transfer function), or a clear error."""
    import bpy

    from .scene import transfer, volume

    obj = bpy.data.objects.get(args.object)
    if obj is None or obj.type != "VOLUME":
        opened = bpy.data.filepath or "no .blend (run it as blender -b FILE.blend --command viewsel ...)"
        what = "no object" if obj is None else f"a {obj.type.lower()}, not a volume:"
        raise ViewselError(f"--object {args.object!r}: {what} {args.object!r} in {opened}")
    steps = volume.sequence_steps(obj) if volume.is_sequence(obj) else [volume.read_object_volume(obj)]
    tf = transfer.object_transfer_function(obj, steps, args.tf if args.tf_given else "", args.tf_range or "")
    return obj, steps, tf


def _object_scene(args, obj, result, log) -> None:
    """``--object``'s scene half, in the open file: the result stored, cameras, and what the options ask for."""
    from .addon import registered
    from .core.settings import StillsOptions, TourOptions
    from .scene import cameras, sphere_map, stills, stored, tour

    with registered():
        import bpy

        scene = bpy.context.scene
        stored.store_result(scene, obj, result)
        made = cameras.create_cameras(scene, obj, result)
        log(f"made {len(made)} cameras in '{cameras.COLLECTION}'", file=sys.stderr)
        if args.map:
            sphere_map.create_map(scene, obj, result, "entropy")
            sphere_map.write_png(result, args.map)
            log(f"wrote {args.map}", file=sys.stderr)
        if args.tour or args.render_tour:
            _, camera, _ = tour.create_tour(result, obj, scene, TourOptions.from_options(args))
            log(f"keyed {camera.name} through {tour.summary(camera)}", file=sys.stderr)
        if args.render:
            stills.render_stills_with_sheet(scene, os.path.abspath(args.render), StillsOptions.from_options(args),
                                            log=_stderr(log))  # fmt: skip
        if args.render_tour:
            tour.render_tour(scene, args.render_tour, StillsOptions.from_options(args), log=_stderr(log))
        if args.blend:
            saved = bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.blend), check_existing=False)
            if "FINISHED" not in saved:
                raise ViewselError("cannot save the .blend", args.blend)
            log(f"wrote {args.blend}", file=sys.stderr)


def _scene_arguments(ev) -> None:
    """The scene's look and its tour (with bpy); the stills' options are among the outputs'."""
    from .core.settings import LookOptions, TourOptions

    scene = ev.add_argument_group("look and tour (need bpy)")
    add_options(scene, *LookOptions.described())
    scene.add_argument("--tour", action="store_true", help="key a tour of the representative views into the scene")
    scene.add_argument(
        "--render-tour", metavar="FILE.mp4|FOLDER/", help="render the tour (keyed as --tour) to a video, or PNG frames"
    )
    add_options(scene, *TourOptions.described())


def wants_scene(args) -> bool:
    """Whether the run builds a scene (``--blend``, ``--render``, ``--map``, ``--tour``, ``--render-tour``)."""
    return bool(args.blend or args.render or args.map or args.tour or args.render_tour)


def check_scene_options(args) -> None:
    """Refuse bad stills, tour or look options before any work."""
    from .core.settings import LookOptions, StillsOptions, TourOptions

    for options in (StillsOptions, TourOptions, LookOptions):
        options.from_options(args).check_values()


def check_tour_output(args, inputs) -> None:
    """``--render-tour``: a video file, or a folder for its frames (``FOLDER/``)."""
    from .core.paths import check_output
    from .core.tour import is_frames_folder

    if args.render_tour is not None:
        check_output(args.render_tour, "--render-tour", inputs, folder=is_frames_folder(args.render_tour))


def build_scene(args, result, log) -> None:
    """The scene half of a run, with the add-on registered for it when it is not (the bpy module from Python)."""
    from . import api
    from .addon import registered
    from .core.settings import LookOptions, ReadingOptions, StillsOptions, TourOptions

    with registered():
        api.build_scene(
            result, args.volume, reading=ReadingOptions.from_options(args), blend=args.blend,
            render=args.render, sphere_map=args.map, stills=StillsOptions.from_options(args),
            look=LookOptions.from_options(args).look, unit=LookOptions.from_options(args).unit,
            interpolation=LookOptions.from_options(args).interpolation,
            tour=TourOptions.from_options(args) if args.tour or args.render_tour else None,
            render_tour=args.render_tour, log=_stderr(log),
        )  # fmt: skip


def format_table(result) -> str:
    """The representatives, best first: what a user reads after a run (a column per view measure)."""
    from .core.view_measure import VIEW_MEASURES

    sizes = result.region_sizes()
    columns = " ".join(f"{m.heading:>{m.width}}" for m in VIEW_MEASURES)
    lines = [
        f"{result.source}  {'x'.join(map(str, result.shape))}  {len(result.views)} views  backend {result.backend}",
        f"{'rank':>4} {'view':>5}  {'direction (x, y, z)':<26} {columns} {'size':>5}"
        + (f" {'adds':>5}" if result.coverage else ""),
    ]
    for rank, index in enumerate(result.representatives, 1):
        view = result.views[index]
        direction = "(" + ", ".join(f"{c:+.3f}" for c in view.direction) + ")"
        values = " ".join(f"{m.shown(getattr(view, m.name)):>{m.width}}" for m in VIEW_MEASURES)
        adds = f" {result.coverage.adds(rank - 1):>5.0%}" if result.coverage else ""
        lines.append(f"{rank:>4} {index:>5}  {direction:<26} {values} {sizes[view.partition]:>5}{adds}")
    if result.coverage:
        covered = result.coverage
        lines.append(f"{covered.sentence(len(result.views))} ({covered.cameras:.0%} of the noteworthiness)")
    lines.append(f"best view: {result.best} (entropy {result.views[result.best].entropy:.4f} bits)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- exploring: perspective, refine, score


def _explore_arguments(ev) -> None:
    from .core.settings import ExploreOptions

    add_options(ev.add_argument_group("projection and exploring"), *ExploreOptions.described())


def format_exploration(result) -> str:
    """What ``--refine`` and ``--starting-points`` add to the table (nothing without them)."""
    lines = []
    if result.refined:
        best = result.views[result.best].entropy
        lines.append(f"{'refined':>7} {'from':>5}  {'direction (x, y, z)':<26} {'entropy':>8} {'gain':>7} {'moved':>6}")
        for refined in result.refined:
            direction = "(" + ", ".join(f"{c:+.3f}" for c in refined.direction) + ")"
            lines.append(f"{'':>7} {refined.view:>5}  {direction:<26} {refined.entropy:>8.4f} {refined.gain:>+7.4f} "
                         f"{refined.angle_degrees:>5.1f}d")  # fmt: skip
        top = max(r.entropy for r in result.refined)
        lines.append(f"refined best: {top:.4f} bits ({top - best:+.4f} against the best sample)")
    if result.starting_points:
        views = ", ".join(f"{p.view} ({p.instability:.3f})" for p in result.starting_points)
        lines.append(f"starting points (most unstable first): {views}")
    return "".join("\n" + line for line in lines)


def _score_parser(commands) -> None:
    from .core.framing import DEFAULT_LENS
    from .core.settings import ExploreOptions, ViewOptions

    score = commands.add_parser(
        "score", help="score one view: a camera, or a direction",
        description="Score the view of one camera (or direction) on a volume. Coordinates are in the volume's "
        "object space: the frame of a result's center and extent (voxel [0, 0, 0] at the origin, unless the file "
        "says otherwise), as the volume object in Blender has them before its own transform.",
    )  # fmt: skip
    _input_arguments(score, one=True)
    view = score.add_argument_group("the view (object space)")
    where = view.add_mutually_exclusive_group(required=True)
    where.add_argument("--camera", metavar="X,Y,Z", help="where the camera stands (perspective)")
    where.add_argument("--direction", metavar="X,Y,Z", help="toward the camera from the volume's centre "
                       "(seen as --projection says: orthographic unless told)")  # fmt: skip
    view.add_argument("--target", metavar="X,Y,Z", help="what the camera looks at (default: the volume's centre)")
    lens = view.add_mutually_exclusive_group()
    default = f"on a {DEFAULT_LENS['sensor_width']:g} mm sensor (default {DEFAULT_LENS['lens']:g})"
    lens.add_argument("--lens", type=float, metavar="MM", help=f"focal length, {default}")
    lens.add_argument("--fov", type=float, metavar="DEG", help="the narrower field of view, in degrees")
    view.add_argument("--aspect", default="16:9", help="width:height of the picture (default 16:9)")
    add_options(view, ExploreOptions.described_option("projection"), ExploreOptions.described_option("distance"))
    add_options(view, ViewOptions.described_option("backend"))
    out = score.add_argument_group("output")
    out.add_argument("--against", metavar="RESULT.json", help="place the score among a result's sampled views "
                     "(refused when the result was evaluated with other settings)")  # fmt: skip
    out.add_argument("--json", help="write the score here")


def score_command(args, log=print) -> int:
    """``score``: one view's entropy; with ``--against``, where it stands among a result's sampled views."""
    from . import api
    from .core.paths import check_output
    from .core.settings import ExploreOptions, ReadingOptions, Settings

    check_output(args.json, "--json", (*args.volume, args.importance, args.against))
    settings, explore = Settings.from_options(args), ExploreOptions.from_options(args)
    camera = _camera_of(args)  # bad numbers before the volume is read
    view = camera if camera is not None else _vector(args.direction, "--direction")
    score, comparison = api.score(
        args.volume[0], view, args.tf, tf_range=args.tf_range, against=args.against, settings=settings,
        explore=explore, importance=args.importance, reading=ReadingOptions.from_options(args),
        backend=args.backend, log=_stderr(log),
    )  # fmt: skip
    failed = _print_table(_score_text(args, score, comparison), log)
    if args.json:
        _write_score(args, score, comparison)
        log(f"wrote {args.json}", file=sys.stderr)
    if failed is not None:
        raise failed
    return 0


_VECTOR_FLAGS = ("--camera", "--target", "--direction", "--tf-range")  # --tf-range -1000,3000: Hounsfield


def _joined_vectors(argv: list[str]) -> list[str]:
    """``--camera -300,0,80`` as ``--camera=-300,0,80``: argparse takes a value starting with '-' for a flag."""
    out = []
    for arg in argv:
        if out and out[-1] in _VECTOR_FLAGS and arg[:1] == "-" and (arg[1:2].isdigit() or arg[1:2] == "."):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _vector(text: str | None, flag: str):
    """Three finite numbers X,Y,Z, or a one-line error naming ``flag``."""
    import math

    try:
        values = [float(v) for v in (text or "").split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ViewselError(f"{flag} must be three numbers X,Y,Z, got {text!r}")
    return values


def _camera_of(args):
    """The ``--camera`` (None for ``--direction``): position, target, field of view and aspect."""
    import math

    from .core import framing

    if args.camera is None:
        for flag, given in (("--target", args.target), ("--lens", args.lens), ("--fov", args.fov)):
            if given is not None:
                raise ViewselError(f"{flag} describes a --camera; --direction has none")
        return None
    try:
        width, height = (float(v) for v in args.aspect.split(":"))
        aspect = width / height
    except (ValueError, ZeroDivisionError):
        aspect = -1.0
    if not (math.isfinite(aspect) and aspect > 0):
        raise ViewselError(f"--aspect must be WIDTH:HEIGHT (16:9, 4:3, 1:1), got {args.aspect!r}")
    if args.fov is not None:
        if not 0 < args.fov < 180:
            raise ViewselError(f"--fov must be in (0, 180) degrees, got {args.fov:g}")
        fov = math.radians(args.fov)
    else:
        lens = framing.DEFAULT_LENS | ({} if args.lens is None else {"lens": args.lens})
        if not (math.isfinite(lens["lens"]) and lens["lens"] > 0):
            raise ViewselError(f"--lens must be a positive number of mm, got {lens['lens']:g}")
        fov = framing.field_of_view(aspect=aspect, **lens)
    from .core.scoring import Aim

    target = None if args.target is None else _vector(args.target, "--target")
    return Aim(tuple(_vector(args.camera, "--camera")), None if target is None else tuple(target), fov, aspect)


def _score_text(args, score, comparison) -> str:
    from .core.scoring import describe

    if score.distance is None:
        seen = "orthographic"
    else:
        seen = f"from {score.distance:.2f} radii"
        if score.framed < 1:
            seen += f", {100 * score.framed:.0f}% of the kept voxels in frame"
    lines = [f"{args.volume[0]}  view toward ({', '.join(f'{c:+.3f}' for c in score.direction)}), {seen}",
             f"entropy: {score.entropy:.4f} bits (at most {score.most:.2f} for {score.kept} kept voxels)"]  # fmt: skip
    if comparison is not None:
        lines.append(describe(score, comparison))
        lines.append(f"rank {comparison.rank} of {comparison.views + 1}; nearest sample's entropy "
                     f"{comparison.nearest_entropy:.4f} bits, region {comparison.region}"
                     + (f"; the samples were seen {comparison.projection}" if comparison.projection != "orthographic"
                        or score.distance is not None else ""))  # fmt: skip
    return "\n".join(lines)


def _write_score(args, score, comparison) -> None:
    from .core.paths import write_atomically
    from .core.scoring import score_json

    given = {"source": args.volume[0], "camera": args.camera, "target": args.target, "direction_given": args.direction}
    text = score_json(score, comparison, given | {"result": args.against}).encode("utf-8")
    write_atomically(args.json, lambda handle: handle.write(text), "score")


# ----------------------------------------------------------------------------- on a Dask cluster, and batches


def _cluster_arguments(parser) -> None:
    from .runs.cluster import ClusterOptions

    add_options(parser.add_argument_group("cluster (needs dask[distributed])"), *ClusterOptions.described())


def _batch_parser(commands) -> None:
    from .core.settings import ReadingOptions, Settings
    from .core.transfer_function import PRESET_HELP

    batch = commands.add_parser("evaluate-batch", help="score every volume of a folder, each on its own")
    batch.add_argument("folder", help="a folder of volume files (each one volume, not a series)")
    batch.add_argument("--out", required=True, help="folder for one result JSON per volume and summary.tsv")
    read = batch.add_argument_group("reading")
    add_options(read, *ReadingOptions.described(), Settings.described_option("max_resolution"))
    tf = batch.add_argument_group("transfer function and noteworthiness")
    tf.add_argument("--tf", default="ramp", help=f"V:A,V:A,... over [0,1], or a preset: {PRESET_HELP}")
    tf.add_argument("--tf-range", help="LO,HI: data values mapped to 0 and 1 (default: each volume's min,max)")
    add_options(tf, Settings.described_option("bins"), Settings.described_option("opacity_threshold"))
    _view_arguments(batch)
    out = batch.add_argument_group("output")
    out.add_argument("--no-timings", action="store_true", help="leave timings out (byte-for-byte reproducible)")
    out.add_argument("--quiet", action="store_true", help="no progress bar")
    _cluster_arguments(batch)


def batch_command(args, log=print) -> int:
    """``evaluate-batch``: a Result per volume, the summary table on stdout and in ``--out``; 2 if any failed."""
    from . import api
    from .core.settings import ReadingOptions, Settings
    from .runs import batch

    entries = _progress(args, lambda progress: api.evaluate_batch(
        args.folder, args.out, args.tf, tf_range=args.tf_range, views=views_of(args),
        settings=Settings.from_options(args), reading=ReadingOptions.from_options(args), backend=args.backend,
        cluster=_cluster(args),
        timings=not args.no_timings, progress=progress, log=_stderr(log),
    ))  # fmt: skip
    failed = _print_table(batch.summary_text(entries, not args.no_timings, separator="  "), log)
    done = sum(entry.result is not None for entry in entries)
    log(f"wrote {done} of {len(entries)} results and {batch.SUMMARY} in {args.out}", file=sys.stderr)
    if failed is not None:
        raise failed
    return 0 if done == len(entries) else EXIT_BAD_INPUT


def main(argv: list[str] | None = None, log=print) -> int:
    _keep_standard_streams()
    with warnings.catch_warnings():
        warnings.showwarning = _warning_as_note(log)
        try:
            parser = build_parser()  # inside the try: its imports take most of the start-up, and Ctrl-C may come
            args = _parse(parser, argv)
            if args.command == "evaluate":
                return evaluate_command(args, log)
            if args.command == "evaluate-batch":
                return batch_command(args, log)
            if args.command == "score":
                return score_command(args, log)
            parser.error(f"unknown command {args.command}")
        except USER_ERRORS as error:
            log(f"error: {user_error(error)}", file=sys.stderr)
        except MemoryError:
            log("error: out of memory; try --max-resolution with a smaller size", file=sys.stderr)
        except KeyboardInterrupt:
            log("cancelled", file=sys.stderr)
            return EXIT_CANCELLED
    return EXIT_BAD_INPUT


def _parse(parser, argv):
    try:
        args = parser.parse_args(_joined_vectors(sys.argv[1:] if argv is None else argv))
    except OSError as error:  # --help into a closed or full stdout
        raise _stdout_failed(error) from None
    # Whether --tf was given: with --object, it replaces the transfer function the material renders.
    args.tf_given = getattr(args, "tf", None) is not None
    if hasattr(args, "tf") and args.tf is None:
        args.tf = "ramp"
    return args


def _keep_standard_streams() -> None:
    """Point a closed stdout or stderr (``2>&-``) at /dev/null.

    Messages then go nowhere instead of failing (the exit code still tells), and no file opened later
    takes the free descriptor: C libraries would write their warnings into it.
    """
    for fd, name in ((1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            if devnull != fd:
                os.dup2(devnull, fd)
                os.close(devnull)
        if getattr(sys, name) is None:
            setattr(sys, name, open(fd, "w", closefd=False))  # noqa: SIM115 -- lives as long as the process


def _warning_as_note(log):
    """``warnings.showwarning`` for a run: a library's warning becomes one ``note:`` line, not two with code."""

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).strip().split("\n")[0].split())
        log(f"note: {category.__name__}: {text}", file=sys.stderr)

    return show


def blender_command(argv: list[str]) -> int:
    """Handler for ``bpy.utils.register_cli_command('viewsel', ...)``."""
    return main(argv)
