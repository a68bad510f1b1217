# SPDX-License-Identifier: GPL-3.0-or-later
"""Every option of the work, described once (``core.options``): what the command line, the panel and Python take.

``Settings`` for every evaluation and ``SeriesOptions`` for time series check themselves (``check``)
before any work is done, so bad options never cost a sweep. ``ViewOptions`` (which views, on which
backend), ``ReadingOptions`` (how a file is read), ``StillsOptions`` (how stills are rendered),
``TourOptions`` (how the tour turns), ``LookOptions`` (how the volume is shown), ``PresetOptions``
(the panel's transfer-function presets) and ``ExploreOptions`` (projection, refinement, starting points,
live scores) are the other front-end options.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .backend import BACKEND_CHOICES
from .errors import ViewselError
from .framing import DEFAULT_LENS, field_of_view, fit_distance
from .looks import DEFAULT_LOOK, LOOKS
from .noteworthiness import DEFAULT_BINS, DEFAULT_OPACITY_THRESHOLD, IMPORTANCE_MODES
from .options import OPTION_MARK, Choice, OptionError, Options, choices_of, option
from .partition import MAX_COVER_REGIONS, REPRESENTATIVES
from .transfer_function import PRESETS
from .units import UNIT_CHOICES
from .view_sphere import BASE_FACES, BASES, DEFAULT_SPHERE
from .visibility import Eye

DEFAULT_PARTITIONS = 5
DEFAULT_COVER = 0.9  # --partitions auto: the fewest cameras that see 90% of what all views see
MIN_ATOM_BUDGET = 64

REPRESENTATIVE_CHOICES = choices_of(
    REPRESENTATIVES,
    {
        "coverage": ("Covering", "The region's good view that, beside the others, sees most of what matters"),
        "entropy": ("Best", "The region's highest-entropy view"),
        "likely": ("Typical", "The region's most likely view"),
        "unlikely": ("Rare", "The region's least likely view"),
    },
)
IMPORTANCE_CHOICES = choices_of(
    IMPORTANCE_MODES,
    {
        "multiply": ("Multiply", "Importance multiplies noteworthiness"),
        "replace": ("Replace", "Importance replaces noteworthiness"),
    },
)


@dataclass(frozen=True)
class Settings(Options):
    """Every option of an evaluation; recorded in the Result as given and as resolved."""

    bins: int = option(DEFAULT_BINS, "Bins", "histogram bins for value information", minimum=2, ui={"max": 65536})
    opacity_threshold: float = option(
        DEFAULT_OPACITY_THRESHOLD, "Opacity Threshold", "voxels less opaque than this take no part in the scores",
        minimum=0.0, maximum=1.0, ui={"precision": 4},
    )  # fmt: skip
    importance_mode: str = option(
        "multiply", "Importance Mode", "how an importance volume weighs noteworthiness", choices=IMPORTANCE_CHOICES
    )
    partitions: int | None = option(
        None, "Regions", "number of view regions K; auto: the fewest whose cameras reach --cover", minimum=1,
        automatic=0, automatic_means=f"{DEFAULT_PARTITIONS}, or one per view when there are fewer",
        words=("auto",), ui={"soft_max": 64},
    )  # fmt: skip
    cover: float | None = option(
        None, "Cover", "pick the fewest regions whose cameras together see this share of what all views see",
        greater_than=0.0, maximum=1.0, automatic=0.0,
        automatic_means=f"off (with --partitions auto: {DEFAULT_COVER:g}; at most {MAX_COVER_REGIONS} cameras)",
        ui={"precision": 2},
    )  # fmt: skip
    representative: str = option(
        "coverage", "Representative", "which view of each region stands for it", choices=REPRESENTATIVE_CHOICES
    )
    likelihood_threshold: float | None = option(
        None, "Likelihood Threshold", "JS distance under which two views look alike", minimum=0.0, unit="bits",
        automatic=0.0, automatic_means="the 10th percentile of the JS distances", ui={"max": 2.0, "precision": 4},
    )  # fmt: skip
    separation: float | None = option(
        None, "Separation", "JS distance representatives keep between them", minimum=0.0, unit="bits",
        automatic_means="the likelihood threshold", panel=False,
    )  # fmt: skip
    angular_weight: float = option(
        0.0, "Angular Weight", "blend of angle into the view distance", minimum=0.0, maximum=1.0, panel=False
    )
    max_resolution: int | None = option(
        None, "Max Resolution", "score a copy downsampled to this longest axis", minimum=2, automatic=0,
        automatic_means="the volume as it is",
    )  # fmt: skip
    atom_budget: int | None = option(
        None, "Atom Budget", "most atoms in the JS matrix; fewer cannot tell views apart",
        minimum=MIN_ATOM_BUDGET, automatic_means="2^18, 2^19 past 2^24 voxels", panel=False,
    )  # fmt: skip

    def __post_init__(self):
        if self.partitions == "auto":  # as many regions as --cover asks for
            object.__setattr__(self, "partitions", None)
            object.__setattr__(self, "cover", DEFAULT_COVER if self.cover is None else self.cover)

    def regions(self, views: int) -> int:
        """How many regions to split ``views`` views into."""
        return self.partitions if self.partitions is not None else min(DEFAULT_PARTITIONS, views)

    def check(self, views: int, series: bool = False) -> None:
        """Refuse impossible settings before any work is done (``series``: for a time series)."""
        self.check_values()
        if self.cover is not None and series:
            raise OptionError(
                self.described_option("cover"), f"{OPTION_MARK} needs a single volume: a time series has no coverage"
            )
        if self.cover is not None and self.partitions is not None:
            raise OptionError(
                self.described_option("cover"),
                f"{OPTION_MARK} picks the number of regions: leave the number of regions automatic",
            )
        if self.cover is not None and self.representative != "coverage":
            raise OptionError(
                self.described_option("cover"),
                f"{OPTION_MARK} picks the cameras by what they see: it takes --representative coverage, "
                f"not {self.representative}",
            )
        if self.partitions is not None and self.partitions > views:
            raise OptionError(
                self.described_option("partitions"), f"{OPTION_MARK} {self.partitions} is more than the {views} views"
            )


def default_atom_budget(voxels: int, views: int = 0, kept: int = 0) -> int:
    """Atoms for the JS matrix when the user names no budget, from the time they take beside the sweep.

    An atom costs its share of the JS matrix and about as much again in the sweep, which reports its mass
    for every view. The least budget, 2^18 (2^19 past 2^24 voxels), keeps blocks about as small, next to the
    volume's features, as at 128^3; a run may take twice what it takes with that: the budget is twice the
    least and as many atoms again as cost one sweep. Every kept voxel where they fit in that (exact), else
    blocks that fine; never more than 1 GiB of masses. ``views`` and ``kept`` unknown (0): the least alone.
    """
    least = min(MAX_DEFAULT_ATOMS, max(MIN_DEFAULT_ATOMS, voxels // 32))
    if views < 2 or kept <= 0:
        return least
    # The sweep: voxels x views x SWEEP_PER_JS units; an atom: twice its views (views - 1) / 2 pairs of them.
    affordable = 2 * least + int(voxels * SWEEP_PER_JS / (views - 1))
    most = MAX_DEFAULT_MASS_BYTES // (views * 8)
    return max(least, min(most, kept if kept <= affordable else affordable))


MIN_DEFAULT_ATOMS = 1 << 18
MAX_DEFAULT_ATOMS = 1 << 19
MAX_DEFAULT_MASS_BYTES = 1 << 30  # the default's masses (float32, views x atoms, and the views in flight)
# One voxel of one view's sweep against one atom of one pair of views of the JS matrix, on the compiled
# kernels: 0.75 ns against 0.15 ns on a quiet machine (issue 11's figures; bench/bench_atom_plan.py measures
# both in one run).
SWEEP_PER_JS = 5.0


@dataclass(frozen=True)
class SeriesOptions(Options):
    """The time-varying options."""

    k: float = option(
        0.9, "Change Weight k", "weight of a voxel's change of opacity against its opacity in the noteworthiness",
        greater_than=0.0, less_than=1.0, ui={"min": 0.01, "max": 0.99, "precision": 2},
    )  # fmt: skip
    segments: int | None = option(
        None, "Segments", "a best view per this many equal runs of steps", minimum=1, automatic=0,
        automatic_means="cut where the per-step best view changes",
    )  # fmt: skip
    path_penalty: float = option(
        0.5, "Motion Penalty", "cost of camera motion on the path", minimum=0.0, unit="bits per radian",
        ui={"precision": 3},
    )  # fmt: skip
    max_turn: float = option(
        30.0, "Max Turn", "how far the camera may turn at most", greater_than=0.0, maximum=180.0,
        unit="degrees per step", ui={"min": 1.0},
    )  # fmt: skip
    change_threshold: float | None = None  # None: the opacity threshold
    # Most atoms in the JS matrix (also capped by Settings.atom_budget). Every step pays for the atoms'
    # masses, and a one-voxel atom grid makes each view's sweep about twice as slow as 2^3 blocks.
    atom_budget: int = 1 << 16

    def check(self, steps: int) -> None:
        self.check_values()
        if self.segments is not None and self.segments > steps:
            raise OptionError(
                self.described_option("segments"), f"{OPTION_MARK} {self.segments} is more than the {steps} steps"
            )
        if self.change_threshold is not None and self.change_threshold < 0:
            raise ViewselError(f"the change threshold must be >= 0, got {self.change_threshold}")


def _sphere_choices() -> tuple[Choice, ...]:
    """The tessellations the panel lists, fewest views first."""
    times = {1: "once", 2: "twice", 3: "three times"}
    choices = []
    for level, how_often in times.items():
        for base in BASES:
            spec = f"{base}:{level}"
            default = " (the method's default)" if spec == DEFAULT_SPHERE else ""
            count = BASE_FACES[base] * 4**level
            choices.append(Choice(spec, f"{count} views", f"{base.title()} subdivided {how_often}{default}"))
    return tuple(choices)


@dataclass(frozen=True)
class ViewOptions(Options):
    """Which views are scored, and on which visibility backend."""

    sphere: str = option(
        DEFAULT_SPHERE, "Views", "candidate views: octahedron:N or icosahedron:N", choices=_sphere_choices(),
        open_choices=True,
    )  # fmt: skip
    backend: str = option(
        "auto", "Backend", "where visibility is computed", choices=tuple(Choice(*c) for c in BACKEND_CHOICES)
    )


@dataclass(frozen=True)
class ReadingOptions(Options):
    """How a volume file is read (``formats.read_volume``'s keywords)."""

    grid: str | None = option(
        None, "Grid", "VDB grid or NetCDF variable", automatic="", automatic_means="'density' or the only float grid"
    )
    step: int | None = option(None, "Step", "take one step of a 4D file", minimum=0, panel=False)
    shape: str | None = option(None, "Raw Shape", "X,Y,Z of a .raw file", automatic="")
    dtype: str | None = option(None, "Raw Type", "element type of a .raw file (uint8, <u2, float32, ...)", automatic="")
    nan_as_zero: bool = option(False, "NaN as Empty", "treat NaN/Inf voxels as empty")
    channel: int | None = option(
        None, "Channel", "channel of an OME-Zarr or TIFF with several", minimum=0, automatic=-1,
        automatic_means="the first",
    )  # fmt: skip
    level: int | None = option(
        None, "Pyramid Level", "pyramid level of an OME-Zarr (0: the finest)", minimum=0, automatic=-1,
        automatic_means="the coarsest at least --max-resolution, else the finest",
    )  # fmt: skip
    crop: str | None = option(
        None, "Crop", "score and render only this box: X0,X1,Y0,Y1,Z0,Z1 in voxels (the end excluded) or fractions "
        "of each axis (0.1,0.9,...), e.g. to cut away a scanner's headrest", automatic="",
    )  # fmt: skip


ENGINE_CHOICES = (
    Choice("CYCLES", "Cycles", "Path tracing on the CPU or GPU"),
    # NOTE: EEVEE is BLENDER_EEVEE_NEXT on 4.x and BLENDER_EEVEE on 5.x (scene.stills.engine_id).
    Choice("EEVEE", "EEVEE", "Blender's real-time engine", aliases=("BLENDER_EEVEE_NEXT", "BLENDER_EEVEE")),
)


ASPECT_CHOICES = tuple(
    Choice(ratio, ratio, help)
    for ratio, help in (
        ("16:9", "Wide: slides and video"),
        ("3:2", "Photographs"),
        ("4:3", "Classic screens"),
        ("1:1", "Square"),
        ("4:5", "Upright"),
        ("9:16", "Tall: phones"),
    )
)
BACKGROUND_CHOICES = (
    Choice("look", "Look", "The look's backdrop, as the world shows it"),
    Choice("transparent", "Transparent", "Transparent PNGs (alpha), to lay over a slide"),
)
DENOISE_CHOICES = (
    Choice("auto", "Denoise", "OpenImageDenoise where this Blender has it (Cycles)"),
    Choice("off", "Off", "The samples as they are"),
)


MOST_PIXELS = 65536  # the largest render resolution Blender takes, a side

QUALITIES = {"standard": (1280, 32), "full": (1920, 64)}  # (width, samples) of the stills where those are auto
QUALITY_CHOICES = (
    Choice("standard", "Standard", "1280 px wide, 32 samples denoised: minutes on a CPU"),
    Choice("full", "Full", "1920 px wide, 64 samples: about 4 times as long"),
)


@dataclass(frozen=True)
class StillsOptions(Options):
    """How the stills of the viewpoint cameras (and the tour's frames) are rendered: presentation quality."""

    quality: str = option(
        "standard", "Quality", "the stills' width and samples where those are auto", choices=QUALITY_CHOICES
    )
    resolution: int | None = option(
        None, "Width", "still width in pixels (the aspect sets the height)", minimum=8, maximum=MOST_PIXELS,
        automatic=0, automatic_means="the quality's: 1280, full 1920", ui={"max": 16384},
    )  # fmt: skip
    aspect: str = option("16:9", "Aspect", "width:height of the stills", choices=ASPECT_CHOICES, open_choices=True)
    samples: int | None = option(
        None, "Samples", "render samples per still", minimum=1, automatic=0,
        automatic_means="the quality's: 32, full 64", ui={"max": 4096},
    )  # fmt: skip
    engine: str = option("CYCLES", "Engine", "render engine of the stills", choices=ENGINE_CHOICES)
    denoise: str = option("auto", "Denoise", "denoising of Cycles stills", choices=DENOISE_CHOICES)
    background: str = option(
        "look", "Background", "what shows behind the volume: the look's backdrop, transparent, or a colour #RRGGBB",
        choices=BACKGROUND_CHOICES, open_choices=True,
    )  # fmt: skip
    sheet_map: bool = option(False, "Map on Sheet", "add the view-sphere map to the contact sheet")
    blender_output: bool = option(
        False, "Blender's Output", "let Blender's own render lines through (held back in the background but for "
        "its errors)", panel=False,
    )  # fmt: skip
    render_views: str | None = option(
        None, "Render Views", "render the views of these entropy ranks among all views instead of the regions' "
        "cameras, to compare: 1,64,128 (1 is the best; 'last' the worst)", automatic="",
    )  # fmt: skip

    def check_values(self) -> None:
        super().check_values()
        self.size()
        self.background_colour()
        items = [] if self.render_views is None else [i.strip().lower() for i in self.render_views.split(",")]
        if any(not (item.isdigit() and int(item) >= 1 or item == "last") for item in items):
            raise OptionError(
                self.described_option("render_views"),
                f"{OPTION_MARK} takes ranks from 1 (the best) separated by commas, 'last' the worst: "
                f"got {self.render_views!r}",
            )

    def size(self) -> tuple[int, int]:
        """(width, height) in pixels: the width (the quality's when auto), and the height its aspect gives (>= 8)."""
        width, height = _ratio(self.described_option("aspect"), self.aspect)
        pixels = self.resolution or QUALITIES[self.quality][0]
        tall = max(8, round(pixels * height / width))
        if tall > MOST_PIXELS:  # Blender would clamp it without a word
            raise OptionError(
                self.described_option("aspect"),
                f"{OPTION_MARK} {self.aspect} makes stills {pixels}x{tall}: Blender renders at most "
                f"{MOST_PIXELS} pixels a side",
            )
        return pixels, tall

    def faster(self) -> str:
        """Settings that would render these stills faster, as the command line spells them."""
        width, samples = self.size()[0], self.sample_count()
        ways = [f"--resolution {max(8, width // 2)}"] if width > 640 else []
        ways += [f"--samples {max(1, samples // 2)}"] if samples > 8 else []
        ways += ["--engine CYCLES"] if self.engine == "EEVEE" else []
        return ", ".join(ways) or "fewer views (--render-views) or a GPU"

    def sample_count(self) -> int:
        """Render samples per still: the quality's when auto."""
        return self.samples or QUALITIES[self.quality][1]

    def background_colour(self) -> tuple[int, int, int] | None:
        """The backdrop as 8-bit sRGB for ``#RRGGBB``; None for the look's backdrop or a transparent one."""
        if self.background in ("look", "transparent"):
            return None
        if re.fullmatch(r"#[0-9a-fA-F]{6}", self.background) is None:
            raise OptionError(
                self.described_option("background"),
                f"{OPTION_MARK} must be look, transparent or a colour #RRGGBB, got {self.background!r}",
            )
        text = self.background[1:]
        return tuple(int(text[i : i + 2], 16) for i in (0, 2, 4))


def _ratio(described, text: str) -> tuple[float, float]:
    """(width, height) of an aspect ``W:H``, both positive, or an OptionError."""
    try:
        width, height = (float(v) for v in text.split(":"))
    except ValueError:
        width = height = 0.0
    if not (math.isfinite(width) and math.isfinite(height) and width > 0 and height > 0):
        raise OptionError(described, f"{OPTION_MARK} must be WIDTH:HEIGHT (16:9, 4:3, 1:1), got {text!r}")
    return width, height


@dataclass(frozen=True)
class TourOptions(Options):
    """How the tour turns from view to view (``core.tour``)."""

    tour_hold: int = option(36, "Hold", "frames the tour stays at each view", minimum=1, ui={"soft_max": 240})
    tour_quarter_turn: int = option(
        48, "Quarter Turn", "frames the tour takes to turn 90 degrees between views", minimum=1,
        ui={"soft_max": 480},
    )  # fmt: skip
    tour_loop: bool = option(False, "Loop", "come back to the best view at the end (a video that loops)")


LOOK_CHOICES = tuple(Choice(look.name, look.label, look.help) for look in LOOKS.values())


@dataclass(frozen=True)
class LookOptions(Options):
    """How the volume is shown: colours, lights, world and colour management (``core.looks``); never what is scored."""

    look: str = option(DEFAULT_LOOK, "Look", "colours, lights and render settings of the scene", choices=LOOK_CHOICES)
    interpolation: str = option(
        "linear", "Interpolation", "how Cycles reads the voxels between their centres",
        choices=(Choice("linear", "Linear", "Trilinear: quick; thick slices can show contour rings"),
                 Choice("cubic", "Cubic", "Tricubic: smooth across thick slices; about as quick as linear on the "
                        "tooth here (renders took 32-49 s either way at 256 px, 8 samples, on a busy 2-core CPU)")),
        panel=False,
    )  # fmt: skip
    unit: str = option(
        "auto", "Unit", "length unit of the file's spacing, so the scene is at real size in metres: auto (the file's "
        "own; millimetres where it gives none), m, cm, mm, um, nm",
        choices=tuple(Choice(u, u) for u in UNIT_CHOICES), panel=False,
    )  # fmt: skip


_PRESET_LABELS = {
    "ramp": ("Ramp", "Opacity grows linearly with the value"),
    "tent": ("Tent", "One band of values around the parameter"),
    "step": ("Step", "Everything above the parameter, opaque"),
    "high": ("High", "A ramp starting at the parameter"),
    "opaque": ("Opaque", "Every voxel opaque"),
}


def _preset_choices() -> tuple[Choice, ...]:
    """A choice per preset of ``transfer_function.PRESETS``; an alias (the same points) is listed once."""
    seen, names = set(), []
    for name, points in PRESETS.items():
        if points(None) not in seen:
            seen.add(points(None))
            names.append(name)
    return choices_of(names, _PRESET_LABELS)


@dataclass(frozen=True)
class PresetOptions(Options):
    """The panel's transfer-function preset (the command line's ``--tf`` names presets in its own text)."""

    preset: str = option("ramp", "Preset", "shape of the opacity ramp", choices=_preset_choices(), cli=False)
    preset_parameter: float = option(
        0.5, "Parameter", "where the preset's band, step or ramp sits", minimum=0.0, maximum=1.0, cli=False,
        ui={"subtype": "FACTOR"},
    )  # fmt: skip


# Where Create Cameras puts a camera by default, in bounding-sphere radii from the volume's centre: Blender's
# default camera (50 mm lens, 36 x 24 mm sensor, fit AUTO) framing the sphere at the default render size,
# 1920 x 1080 (16:9). About 5.29.
DEFAULT_CAMERA_DISTANCE = fit_distance(1.0, field_of_view(aspect=16 / 9, **DEFAULT_LENS))
PROJECTION_CHOICES = (
    Choice("orthographic", "Orthographic", "Parallel rays: the camera far away (the method's choice)"),
    Choice("perspective", "Perspective", "Rays that meet at the camera, at its distance"),
)


@dataclass(frozen=True)
class ExploreOptions(Options):
    """How views are seen (orthographic or from a camera at a distance) and what a run adds for exploring them:
    refined representatives, the most unstable views as starting points, live scores of the viewport."""

    projection: str = option(
        "orthographic", "Projection", "how the views are seen when they are scored", choices=PROJECTION_CHOICES
    )
    distance: float | None = option(
        None, "Distance", "perspective: the camera's distance from the volume's centre", greater_than=1.0,
        unit="bounding-sphere radii", automatic=0.0,
        automatic_means=f"{DEFAULT_CAMERA_DISTANCE:.2f}, where Create Cameras puts them "
        f"(a {DEFAULT_LENS['lens']:g} mm lens at 16:9)",
    )  # fmt: skip
    refine: bool = option(
        False, "Refine", "search past the samples for a better view around each representative", panel=False
    )
    starting_points: int = option(
        0, "Starting Points", "add the N most unstable views: starting points for exploring", minimum=0, panel=False
    )
    starting_count: int = option(
        5, "Starting Points", "how many of the most unstable views to list", minimum=1, cli=False, ui={"soft_max": 32}
    )
    starting_cameras: bool = option(
        False, "Make Cameras", "also put a camera at each starting point (in their own collection)", cli=False
    )
    live: bool = option(False, "Live", "score the view again whenever it stops moving", cli=False)

    def check_values(self) -> None:
        super().check_values()
        if self.distance is not None and not self.perspective:
            raise OptionError(self.described_option("distance"), f"{OPTION_MARK} is for the perspective projection")

    @property
    def perspective(self) -> bool:
        return self.projection == "perspective"

    @property
    def camera_distance(self) -> float:
        """The perspective camera's distance in bounding-sphere radii, the default resolved."""
        return DEFAULT_CAMERA_DISTANCE if self.distance is None else self.distance

    def seen(self, directions, radius: float):
        """The views as a backend takes them: the directions themselves (orthographic), or an ``Eye`` per direction
        at the camera distance (``radius``: the volume's bounding sphere, in object units)."""
        if not self.perspective:
            return directions
        return [Eye(tuple(d), self.camera_distance * radius) for d in directions]

    def resolved(self) -> dict:
        """What the Result's ``settings`` adds for these options: nothing for the method's orthographic views, so
        that orthographic results read as they always did."""
        if not self.perspective:
            return {}
        return {"projection": self.projection, "distance": self.camera_distance}
