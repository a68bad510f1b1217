# SPDX-License-Identifier: GPL-3.0-or-later
"""The outcome of a view evaluation, its JSON form (schema ``blender_viewsel.result/2``), and readers of it.

``result/2`` (issue 20) added ``coverage``; under ``result/1`` a series' ``steps`` and ``best_fixed`` had
already changed type (a list of records, not a count and a view). Files of either schema are read.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass, make_dataclass

import numpy as np

from .errors import ViewselError
from .paths import write_atomically
from .view_measure import VIEW_MEASURES

SCHEMA = "blender_viewsel.result/2"
READABLE_SCHEMAS = (SCHEMA, "blender_viewsel.result/1")
_DIGITS = 6  # decimals kept in the JSON: stable across runs, far below any threshold used


# One view of a Result: its direction, a field per declared view measure (``view_measure.VIEW_MEASURES``:
# entropy, likelihood, instability), its region; a series' views add their conditional entropies
# H_V(t_i | t_(i-1)) per step and their sum.
ViewRecord = make_dataclass(
    "ViewRecord",
    [
        ("direction", list[float]),
        *[(m.name, float | None if m.may_be_none else float) for m in VIEW_MEASURES],
        ("partition", int),
        ("conditional_entropy", list[float] | None, field(default=None)),
        ("total_entropy", float | None, field(default=None)),
    ],
)
ViewRecord.__module__ = __name__  # NOTE: Python 3.11's make_dataclass does not set it; pickles need it
ViewRecord.__doc__ = "One view of a Result: direction, its view measures, its region (partition), a series' entropies."


@dataclass
class SeriesStep:
    step: int
    source: str
    name: str
    frame: int | None  # the number in the file name, None when it has none
    kept_voxels: int


@dataclass
class BestFixed:
    view: int
    direction: list[float]
    total_entropy: float


@dataclass
class Segment:
    start: int
    end: int
    view: int
    direction: list[float]
    entropy: float


@dataclass
class PathStep:
    step: int
    view: int
    direction: list[float]
    conditional_entropy: float
    turn_degrees: float


@dataclass
class PathSummary:
    score: float
    entropy: float
    motion_radians: float
    largest_turn_degrees: float


@dataclass
class SeriesSection:
    """What a time-series evaluation adds to a Result (each a top-level key of the JSON)."""

    steps: list[SeriesStep]
    best_fixed: BestFixed
    segments: list[Segment]
    path: list[PathStep]
    path_summary: PathSummary

    def to_dict(self) -> dict:
        return _clean(asdict(self))

    @classmethod
    def from_dict(cls, data: dict) -> SeriesSection:
        return cls(
            steps=[SeriesStep(**s) for s in data["steps"]],
            best_fixed=BestFixed(**data["best_fixed"]),
            segments=[Segment(**s) for s in data["segments"]],
            path=[PathStep(**p) for p in data["path"]],
            path_summary=PathSummary(**data["path_summary"]),
        )


SERIES_KEYS = tuple(f.name for f in fields(SeriesSection))


@dataclass
class RefineStep:
    """One point of a refinement's path: where it stood, its entropy, and the step (degrees) that got there."""

    direction: list[float]
    entropy: float
    step_degrees: float


@dataclass
class RefinedView:
    """A local search past the samples from sampled view ``view`` (``core.refine``), kept in its ``region``."""

    view: int
    region: int
    start: list[float]
    direction: list[float]
    start_entropy: float
    entropy: float
    gain: float  # bits over the start
    angle_degrees: float  # from the start
    evaluations: int  # views scored
    path: list[RefineStep]

    @classmethod
    def from_dict(cls, data: dict) -> RefinedView:
        return cls(**{**data, "path": [RefineStep(**p) for p in data["path"]]})


@dataclass
class StartingPoint:
    """One of the most unstable views: where a small move of the camera changes the picture most."""

    view: int
    instability: float
    direction: list[float]


@dataclass
class CoverageSummary:
    """What the representatives see together (``core.coverage``): shares of the kept voxels' noteworthiness.

    ``cameras``: sum_j W_j max_r v_j(r) / sum_j W_j over the representatives r; ``all_views``: the same over every
    sampled view; ``added``: what each representative adds to those ranked before it (they sum to ``cameras``);
    ``voxels`` of the ``kept`` voxels it was measured on (all of them, or an even spread of the sampled ones).
    """

    cameras: float
    all_views: float
    added: list[float]
    voxels: int
    kept: int

    @property
    def relative(self) -> float:
        """The share of what all views see that the representatives see."""
        return self.cameras / self.all_views if self.all_views > 0 else 1.0

    def adds(self, rank: int) -> float:
        """The share of what all views see that the representative of ``rank`` (0: best) adds to those before it."""
        return self.added[rank] / self.all_views if self.all_views > 0 else 0.0

    def sentence(self, views: int) -> str:
        """ "5 cameras see 81% of what all 128 views see", for the CLI, the panel and the contact sheet."""
        cameras = f"{len(self.added)} cameras see" if len(self.added) != 1 else "1 camera sees"
        return f"{cameras} {self.relative:.0%} of what all {views} views see"


@dataclass
class Result:
    """Everything the scene needs to make cameras, maps and reports."""

    source: str
    shape: list[int]
    spacing: list[float]
    settings: dict
    backend: str
    views: list[ViewRecord]
    representatives: list[int]
    best: int
    timings: dict = field(default_factory=dict)
    scored_shape: list[int] | None = None
    notes: list[str] = field(default_factory=list)
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    extent: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    series: SeriesSection | None = None  # set by a time-series evaluation
    refined: list[RefinedView] | None = None  # set by --refine: one per representative
    starting_points: list[StartingPoint] | None = None  # set by --starting-points N
    coverage: CoverageSummary | None = None  # a single volume's (None: a series, or blocks without samples)
    outline: list[list[float]] | None = None  # hull corners of the kept voxels, object space: what cameras frame

    def region_sizes(self) -> list[int]:
        sizes = [0] * len(self.representatives)
        for view in self.views:
            sizes[view.partition] += 1
        return sizes

    def to_dict(self, timings: bool = True) -> dict:
        data = {
            "schema": SCHEMA,
            "source": self.source,
            "shape": list(self.shape),
            "spacing": _clean(self.spacing),
            "scored_shape": self.scored_shape,
            "center": _clean(self.center),
            "extent": _clean(self.extent),
            "settings": _clean(self.settings),
            "backend": self.backend,
            "notes": list(self.notes),
            "views": [_view_dict(v) for v in self.views],
            "representatives": list(self.representatives),
            "best": self.best,
            "coverage": None if self.coverage is None else _clean(asdict(self.coverage)),
        }
        if self.series is not None:
            data.update(self.series.to_dict())
        # Only where a run asked for them: results without stay as they always were.
        for key in ("refined", "starting_points"):
            if getattr(self, key) is not None:
                data[key] = _clean([asdict(entry) for entry in getattr(self, key)])
        if self.outline is not None:
            data["outline"] = [[round(float(c), 6) for c in corner] for corner in self.outline]
        data["timings"] = _clean(self.timings) if timings else None
        return data

    def to_json(self, timings: bool = True) -> str:
        return json.dumps(self.to_dict(timings), indent=1, allow_nan=False) + "\n"

    def write(self, path: str, timings: bool = True) -> None:
        """Write the JSON, making its folder; a failed write leaves an earlier file at ``path`` as it was."""
        text = self.to_json(timings).encode("utf-8")
        write_atomically(path, lambda handle: handle.write(text), "result")

    @classmethod
    def from_dict(cls, data: dict) -> Result:
        if data.get("schema") not in READABLE_SCHEMAS:
            raise ViewselError(f"not a {SCHEMA} document (schema {data.get('schema')!r})")
        return cls(
            source=data["source"],
            shape=data["shape"],
            spacing=data["spacing"],
            settings=data["settings"],
            backend=data["backend"],
            views=[_view_record(v) for v in data["views"]],
            representatives=data["representatives"],
            best=data["best"],
            timings=data.get("timings") or {},
            scored_shape=data.get("scored_shape"),
            notes=data.get("notes", []),
            center=data.get("center", [0.0, 0.0, 0.0]),
            extent=data.get("extent", [1.0, 1.0, 1.0]),
            series=SeriesSection.from_dict(data) if "path" in data else None,
            refined=[RefinedView.from_dict(r) for r in data["refined"]] if "refined" in data else None,
            starting_points=_starting_points(data.get("starting_points")),
            coverage=CoverageSummary(**data["coverage"]) if data.get("coverage") else None,
            outline=data.get("outline"),
        )

    @classmethod
    def read(cls, path: str) -> Result:
        try:
            with open(path, encoding="utf-8") as handle:
                data = json.load(handle)
            if not isinstance(data, dict):
                raise TypeError(f"a JSON {type(data).__name__}, not an object")
            result = cls.from_dict(data)
            _check_types(result)
        except RecursionError:
            raise ViewselError("not a readable result file (nested too deeply)", path) from None
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
            raise ViewselError(f"not a readable result file ({error})", path) from None
        return result


# What a field of a result's records holds, by its annotation: a file whose numbers are strings is refused.
_NUMBER = (int, float)
_FIELD_CHECKS = {
    "float": lambda v: isinstance(v, _NUMBER) and not isinstance(v, bool),
    "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "str": lambda v: isinstance(v, str),
    "list[float]": lambda v: isinstance(v, list) and all(_FIELD_CHECKS["float"](x) for x in v),
}


def _type_name(annotation) -> str:
    """An annotation as written: a string (``from __future__ import annotations``) or a type (``make_dataclass``)."""
    return annotation.__name__ if isinstance(annotation, type) else str(annotation)


def _check_types(record) -> None:
    """Each field of ``record`` (and of the records in it) of the type its annotation names, else a TypeError."""
    for item in fields(record):
        value = getattr(record, item.name)
        if isinstance(value, list) and value and is_dataclass(value[0]):
            for entry in value:
                _check_types(entry)
        elif is_dataclass(value):
            _check_types(value)
        else:
            named = _type_name(item.type)
            kind = named.removesuffix(" | None")
            check = _FIELD_CHECKS.get(kind)
            if check is not None and not (value is None and named.endswith("| None")) and not check(value):
                raise TypeError(f"{item.name} is {value!r}, not a {kind}")


def _starting_points(entries: list | None) -> list[StartingPoint] | None:
    return None if entries is None else [StartingPoint(**entry) for entry in entries]


def conditional_entropies(result: Result) -> np.ndarray:
    """(steps, views) conditional entropies of a series Result, in memory or read back from JSON."""
    if result.series is None or any(v.conditional_entropy is None for v in result.views):
        raise ViewselError("not a time-series result: its views have no conditional_entropy")
    return np.asarray([v.conditional_entropy for v in result.views], dtype=np.float64).T


def path_views(result: Result) -> list[int]:
    """The camera path's view per step of a series Result."""
    if result.series is None:
        raise ViewselError("not a time-series result: it has no camera path")
    return [p.view for p in result.series.path]


_VIEW_FIELDS = tuple(f.name for f in fields(ViewRecord))


_MAY_BE_NONE = {m.name for m in VIEW_MEASURES if m.may_be_none}


def _view_dict(view: ViewRecord) -> dict:
    # The time-series fields only where they are set; a view measure's null is kept.
    return _clean({k: v for k, v in asdict(view).items() if v is not None or k in _MAY_BE_NONE})


def _view_record(data: dict) -> ViewRecord:
    return ViewRecord(**{k: data[k] for k in _VIEW_FIELDS if k in data})


def _clean(value):
    """Round floats and turn NaN into null so the JSON is strict and stable."""
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, _DIGITS)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return _clean(value.item())
    return value
