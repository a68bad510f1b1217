# SPDX-License-Identifier: GPL-3.0-or-later
"""One view at a time: the entropy of what a camera (or a direction) shows, on a volume prepared once.

``ViewScorer`` holds a volume's opacity and 1/W opened on a backend, so that scoring another view costs
one sweep and no preparation. A view is a direction (seen as the scorer's ``ExploreOptions`` say:
orthographic, or from a camera at their distance), an ``Eye`` (a camera's position), or a ``Camera``
(position, orientation and field of view: voxels outside its frame count as unseen). ``compare`` places
a score among the sampled views of a Result; ``setting_differences`` says what would make that unfair.

Coordinates are the volume's object space, the Result's ``center``/``extent`` frame.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Generator
from dataclasses import asdict, dataclass

import numpy as np

from . import framing
from .backend import VisibilityBackend, check_perspective
from .errors import ViewselError
from .preparation import PreparedRun, SingleVolume, check_memory, volume_radius
from .progress import Progress
from .result import Result, _clean
from .settings import ExploreOptions, Settings
from .transfer_function import TransferFunction
from .visibility import Eye, perspective_geometry
from .volume import VolumeData

_POINT_TOLERANCE = 1e-6  # transfer-function points and ranges this close are the same (JSON keeps 6 decimals)


@dataclass(frozen=True, eq=False)
class Camera:
    """A camera in the volume's object space.

    ``to_camera`` (4x4) maps object space into the camera's frame, in which it looks down -Z with +Y up;
    ``tangents`` are tan(half the field of view) across its picture's x and y, None for no frame (all seen).
    """

    to_camera: np.ndarray
    tangents: tuple[float, float] | None = None

    @classmethod
    def looking_at(cls, position, target, fov: float | None = None, aspect: float = 1.0) -> Camera:
        """A camera at ``position`` looking at ``target`` (+Y as near +Z as it can, as Create Cameras aims them);
        ``fov``: its narrower field of view in radians, for a picture ``aspect`` = width / height."""
        position = np.asarray(position, dtype=np.float64)
        back = position - np.asarray(target, dtype=np.float64)
        if not np.all(np.isfinite(back)) or np.linalg.norm(back) == 0:
            raise ViewselError(f"a camera at {tuple(position)} cannot look at {tuple(target)}: they coincide")
        pose = np.eye(4)
        pose[:3, :3] = framing.rotation_matrix(framing.look_at(back / np.linalg.norm(back)))
        pose[:3, 3] = position
        return cls.from_pose(pose, None, fov, aspect)

    @classmethod
    def from_pose(cls, pose, object_matrix=None, fov: float | None = None, aspect: float = 1.0) -> Camera:
        """A camera of world pose ``pose`` (camera to world: a ``matrix_world``, or a viewport's inverted view
        matrix), seeing a volume placed by ``object_matrix`` (object to world; None: the identity)."""
        matrix = np.eye(4) if object_matrix is None else np.asarray(object_matrix, dtype=np.float64)
        try:
            to_camera = np.linalg.inv(np.asarray(pose, dtype=np.float64)) @ matrix
        except np.linalg.LinAlgError:
            raise ViewselError("the camera's transform is flat (a scale of 0): it sees nothing") from None
        return cls(to_camera, None if fov is None else frame_tangents(fov, aspect))

    @property
    def position(self) -> np.ndarray:
        """Where the camera stands, in object space."""
        return np.linalg.solve(self.to_camera, np.array([0.0, 0.0, 0.0, 1.0]))[:3]


@dataclass(frozen=True)
class Aim:
    """A camera at ``position`` looking at ``target``: None for the volume's centre, known once it is read."""

    position: tuple[float, float, float]
    target: tuple[float, float, float] | None = None
    fov: float | None = None  # as ``Camera.looking_at`` takes it
    aspect: float = 16 / 9

    def camera(self, centre) -> Camera:
        return Camera.looking_at(self.position, centre if self.target is None else self.target, self.fov, self.aspect)


def frame_tangents(fov: float, aspect: float) -> tuple[float, float]:
    """tan(half the field of view) across x and y of a picture ``aspect`` = width / height whose narrower
    field of view is ``fov`` (radians)."""
    if not (0 < fov < math.pi) or not (aspect > 0 and math.isfinite(aspect)):
        raise ViewselError(f"a field of view must be in (0, 180) degrees and an aspect positive, got "
                           f"{math.degrees(fov):g} and {aspect:g}")  # fmt: skip
    narrow = math.tan(0.5 * fov)
    return (narrow * aspect, narrow) if aspect >= 1 else (narrow, narrow / aspect)


@dataclass(frozen=True)
class ViewScore:
    """The entropy of one view and what it was measured on.

    ``direction`` is the object-space unit vector from the volume's centre toward the camera (the view
    sphere's convention), ``distance`` the camera's in bounding-sphere radii (None: orthographic);
    ``kept`` the voxels taking part, ``framed`` the share of them inside the camera's frame.
    """

    entropy: float
    direction: tuple[float, float, float]
    distance: float | None
    kept: int
    framed: float = 1.0

    @property
    def most(self) -> float:
        """The highest entropy any view of this volume could have: every kept voxel seen in proportion to W."""
        return math.log2(self.kept) if self.kept else 0.0


class ViewScorer:
    """Views of one volume scored one at a time on an opened backend (``prepare`` makes one from a volume).

    ``explore`` says how a bare direction is seen; ``facts`` what the run resolved (``settings`` of a
    Result: transfer function, its range, bins, ...), for ``setting_differences``.
    """

    def __init__(self, prepared, backend: VisibilityBackend, explore: ExploreOptions = ExploreOptions()):
        """``prepared``: a ``preparation.PreparedRun`` of one volume (its plan is not used)."""
        provider = prepared.provider
        if len(provider.scored) != 1:
            raise ViewselError("views are scored one at a time on one volume, not a time series")
        (volume,) = prepared.volumes(atoms=False)
        self.backend, self.explore = backend, explore
        self.fields = volume.fields
        self.original, self.scored = provider.originals[0], provider.scored[0]
        self.radius = volume_radius(self.original)
        self.kept = int(np.count_nonzero(self.fields.inverse_weight))
        self.facts = {
            "transfer_function": provider.tf.text,
            "tf_points": [list(p) for p in provider.tf.points],
            "tf_range": list(provider.value_range),
            "importance": getattr(getattr(provider, "importance", None), "source", None),
            "shape": list(self.original.shape),
        }
        for key in ("bins", "opacity_threshold", "importance_mode", "max_resolution"):
            self.facts[key] = getattr(provider.settings, key)
        backend.open(self.fields)

    @classmethod
    def prepare(
        cls, volume: VolumeData, tf: TransferFunction, settings: Settings, backend: VisibilityBackend,
        importance: VolumeData | None = None, explore: ExploreOptions = ExploreOptions(),
    ) -> Generator[Progress, None, ViewScorer]:  # fmt: skip
        """A scorer for ``volume`` (a generator: its progress, then the scorer)."""
        settings.check_values()
        explore.check_values()
        check_perspective(backend, True)  # a camera sees in perspective
        provider = SingleVolume(volume, tf, settings, backend, importance)
        check_memory(provider.scored[0].shape, 1, 1, volume.source, backend)
        yield Progress(0.0, "transfer function and noteworthiness")
        (_, inverse), = provider.fields()  # fmt: skip
        kept = int(np.count_nonzero(inverse))
        if not kept:
            raise provider.nothing_to_score()
        yield Progress(0.5, "opening the backend")
        return cls(PreparedRun(provider, 1, None, [kept]), backend, explore)

    def close(self) -> None:
        self.backend.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- views ----------------------------------------------------------------------------------------------------

    def seen(self, direction):
        """What the backend sweeps for a bare direction, as ``explore`` says: the direction, or an ``Eye``."""
        return self.explore.seen([tuple(float(c) for c in direction)], self.radius)[0]

    def entropies(self, directions) -> np.ndarray:
        """The entropy of each direction, seen as ``explore`` says (one batch: the backend stacks what it can)."""
        views = [self.seen(d) for d in directions]
        order = self.backend.sweep_order(views)
        out = np.empty(len(views))
        for j, summary in zip(order, self.backend.summaries([views[j] for j in order]), strict=True):
            out[j] = summary.entropy
        return out

    def score(self, view) -> ViewScore:
        """The score of a direction, an ``Eye`` or a ``Camera``."""
        if isinstance(view, Camera):
            return self._score_camera(view)
        if not isinstance(view, Eye):
            view = self.seen(view)
        entropy = self.backend.summary(view).entropy
        return ViewScore(entropy, *self.where(view), self.kept)

    def where(self, view) -> tuple[tuple[float, float, float], float | None]:
        """(the direction toward the camera, its distance in radii or None for orthographic) of any view."""
        if isinstance(view, Camera):
            view = Eye.at(view.position, self.original.center)
        elif not isinstance(view, Eye):
            view = self.seen(view)
        if isinstance(view, Eye):
            return view.direction, view.distance / self.radius
        d = np.asarray(view, dtype=np.float64)
        return tuple(float(c) for c in d / np.linalg.norm(d)), None

    def _score_camera(self, camera: Camera) -> ViewScore:
        eye = Eye.at(camera.position, self.original.center)
        if self._all_in_frame(camera):
            return ViewScore(self.backend.summary(eye).entropy, *self.where(eye), self.kept)
        axis = perspective_geometry(eye, self.scored.shape, self.scored.spacing).axis
        columns = self.frame_columns(camera, axis)
        # NOTE: a backend that sums the frame's voxels in its sweep (numpy's compiled kernels) spares the whole
        # visibility volume and the mask.
        in_frame = getattr(self.backend, "summary_in_frame", None)
        found = None if in_frame is None else in_frame(eye, columns)
        if found is not None:
            summary, kept_in_frame = found
            return ViewScore(summary.entropy, *self.where(eye), self.kept, kept_in_frame / self.kept)
        mask = columns_mask(columns, axis, self.scored.shape)
        u = self.probabilities_of(eye, mask)
        kept_in_frame = int(np.count_nonzero(mask & (self.fields.inverse_weight > 0)))
        return ViewScore(_entropy(u), *self.where(eye), self.kept, kept_in_frame / self.kept)

    def _all_in_frame(self, camera: Camera) -> bool:
        if camera.tangents is None:
            return True
        half = 0.5 * self.scored.extent
        corners = self.original.center + np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
        return bool(_in_frame(camera, corners).all())  # the box is convex: its corners in frame put it all in

    def frame_mask(self, camera: Camera) -> np.ndarray | None:
        """Which voxels lie inside the camera's frame (a bool [x, y, z]), or None when all of them do."""
        if self._all_in_frame(camera):
            return None
        eye = Eye.at(camera.position, self.original.center)
        axis = perspective_geometry(eye, self.scored.shape, self.scored.spacing).axis
        return columns_mask(self.frame_columns(camera, axis), axis, self.scored.shape)

    def frame_columns(self, camera: Camera, axis: int) -> np.ndarray:
        """The voxels inside the camera's frame, as runs: for each slice across ``axis`` and each row of it (along
        the first other axis), the columns [lo, hi) along the second that the frame holds: (slices, rows, 2).

        Camera coordinates are affine in the voxel indices, so along a row each of the frame's five conditions
        (in front of the camera, within its four sides) holds on one side of a bound: a run of columns.
        """
        first, second = (a for a in range(3) if a != axis)
        grid = self.scored
        centres = [float(o) + np.arange(n) * s for o, n, s in zip(grid.origin, grid.shape, grid.spacing, strict=True)]
        linear, shift = camera.to_camera[:3, :3], camera.to_camera[:3, 3]
        # Each camera coordinate c at (slice, row, column k) is offset[c][slice, row] + slope[c] * k.
        offset = [linear[c, axis] * centres[axis][:, None] + linear[c, first] * centres[first][None, :]
                  + linear[c, second] * centres[second][0] + shift[c] for c in range(3)]  # fmt: skip
        slope = [linear[c, second] * grid.spacing[second] for c in range(3)]
        (x, y, z), (dx, dy, dz) = offset, slope
        tx, ty = camera.tangents
        n = grid.shape[second]
        lo, hi = np.zeros(x.shape), np.full(x.shape, float(n))
        # z < 0 and |x| <= -z tx, |y| <= -z ty: offset + slope * k <= 0 (< 0 for z)
        for a, b, strict in ((z, dz, True), (x + tx * z, dx + tx * dz, False), (tx * z - x, tx * dz - dx, False),
                             (y + ty * z, dy + ty * dz, False), (ty * z - y, ty * dz - dy, False)):  # fmt: skip
            lo, hi = _bounded(a, b, strict, lo, hi, n)
        return np.stack([lo, np.maximum(lo, hi)], axis=-1).astype(np.intp)

    def probabilities_of(self, view, mask: np.ndarray | None = None) -> np.ndarray:
        """u = v / W of every voxel for a view (a direction, an Eye), 0 outside ``mask``: float64 [x, y, z]."""
        if not isinstance(view, Eye):
            view = self.seen(view)
        u = self.backend.visibility(view).astype(np.float64)
        u *= self.fields.inverse_weight
        if mask is not None:
            u *= mask
        return u

    def distance(self, first, second) -> float:
        """The JS divergence in bits between two views (directions, Eyes or Cameras), voxel by voxel."""
        a, b = (self._u(view) for view in (first, second))
        return js_divergence(a, b)

    def _u(self, view) -> np.ndarray:
        if isinstance(view, Camera):
            return self.probabilities_of(Eye.at(view.position, self.original.center), self.frame_mask(view))
        return self.probabilities_of(view)

    def place(self, view, score: ViewScore, result: Result, distance: bool = True) -> Comparison:
        """Where ``score`` (of ``view``) stands among ``result``'s sampled views, ranked as they were seen: a
        camera's line of sight, or a direction seen otherwise than the samples, is scored once more as the
        samples were (a camera's own lens and distance do not compare). ``distance``: with the JS distance
        to the nearest sample (one sweep more)."""
        samples = explore_of(result)
        as_sampled = lambda direction: samples.seen([tuple(float(c) for c in direction)], self.radius)[0]  # noqa: E731
        same = not isinstance(view, Camera) and samples == self.explore
        ranked = score if same else self.score(as_sampled(score.direction))
        js = None
        if distance:
            nearest, _ = nearest_view(result, score.direction)
            js = self.distance(view, as_sampled(result.views[nearest].direction))
        return compare(score, result, js, ranked.entropy)

    def setting_differences(self, result: Result) -> list[str]:
        """What this scorer does otherwise than ``result`` was evaluated (see the module function)."""
        return setting_differences(self.facts, result)


def _bounded(a: np.ndarray, b: float, strict: bool, lo: np.ndarray, hi: np.ndarray, n: int):
    """(lo, hi) narrowed to the columns k in [0, n] where a + b k <= 0 (< 0 when ``strict``)."""
    if b == 0:
        outside = a >= 0 if strict else a > 0
        return lo, np.where(outside, 0.0, hi)
    with np.errstate(over="ignore", invalid="ignore"):
        root = np.clip(-a / b, -1.0, n + 1.0)
    if b > 0:  # k <= root (k < root)
        return lo, np.minimum(hi, np.ceil(root) if strict else np.floor(root) + 1)
    return np.maximum(lo, np.floor(root) + 1 if strict else np.ceil(root)), hi  # k >= root (k > root)


def columns_mask(columns: np.ndarray, axis: int, shape) -> np.ndarray:
    """The bool [x, y, z] volume of ``frame_columns``' runs along the slices across ``axis``."""
    k = np.arange(shape[max(a for a in range(3) if a != axis)])
    mask = (k >= columns[..., :1]) & (k < columns[..., 1:])
    return np.moveaxis(mask, 0, axis)


def _in_frame(camera: Camera, points: np.ndarray) -> np.ndarray:
    local = points @ camera.to_camera[:3, :3].T + camera.to_camera[:3, 3]
    depth = -local[:, 2]
    tx, ty = camera.tangents
    return (depth > 0) & (np.abs(local[:, 0]) <= depth * tx) & (np.abs(local[:, 1]) <= depth * ty)


def _entropy(u: np.ndarray) -> float:
    """The view entropy of unnormalised probabilities u >= 0 (0 for none)."""
    positive = u[u > 0]
    sigma = float(positive.sum())
    if sigma <= 0:
        return 0.0
    return max(0.0, math.log2(sigma) - float(np.dot(positive, np.log2(positive))) / sigma)


def js_divergence(a: np.ndarray, b: np.ndarray) -> float:
    """JS in bits between two views' unnormalised probabilities (any shape, >= 0)."""
    p, q = a.ravel() / a.sum(), b.ravel() / b.sum()
    m = 0.5 * (p + q)
    total = 0.0
    for part in (p, q):
        seen = part > 0
        total += float(np.dot(part[seen], np.log2(part[seen] / m[seen])))
    return min(2.0, max(0.0, total))


# ----------------------------------------------------------------------------- against a Result


@dataclass(frozen=True)
class Comparison:
    """Where a score stands among a Result's sampled views.

    ``better_than`` is the share of sampled views with a lower entropy, ``rank`` 1 + how many score
    higher; ``nearest`` the sampled view nearest in direction, ``angle`` the degrees to it;
    ``projection`` how the samples were seen; ``js`` the distance to the nearest sample, when measured;
    ``ranked`` the entropy that was ranked: the score's, seen as the samples were.
    """

    views: int
    better_than: float
    rank: int
    nearest: int
    angle: float
    nearest_entropy: float
    region: int
    projection: str
    js: float | None = None
    ranked: float | None = None


def nearest_view(result: Result, direction) -> tuple[int, float]:
    """(index, degrees away) of the Result's sampled view nearest to ``direction``."""
    directions = np.asarray([v.direction for v in result.views], dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    index = int(np.argmax(directions @ d))
    return index, angle_between(directions[index], d)


def angle_between(a, b) -> float:
    """Degrees between two directions (by atan2: exact near 0, where acos of a cosine is not)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))


def explore_of(result: Result | None) -> ExploreOptions:
    """How ``result`` saw its views (orthographic unless it says otherwise)."""
    if result is None or result.settings.get("projection") != "perspective":
        return ExploreOptions()
    return ExploreOptions(projection="perspective", distance=result.settings.get("distance"))


def compare(score: ViewScore, result: Result, js: float | None = None, ranked: float | None = None) -> Comparison:
    """Place ``score`` among ``result``'s sampled views (``js``: its distance to the nearest, if measured), by
    ``ranked``: its entropy seen as the samples were (None: ``score``'s own)."""
    entropies = np.asarray([v.entropy for v in result.views])
    nearest, angle = nearest_view(result, score.direction)
    projection = result.settings.get("projection", "orthographic")
    ranked = score.entropy if ranked is None else ranked
    tie = _POINT_TOLERANCE  # a Result keeps 6 decimals: a sample that close scores the same
    return Comparison(
        len(entropies), float(np.mean(entropies < ranked - tie)), 1 + int(np.sum(entropies > ranked + tie)),
        nearest, angle, float(entropies[nearest]), result.views[nearest].partition, projection, js, ranked,
    )  # fmt: skip


def describe(score: ViewScore, comparison: Comparison | None = None) -> str:
    """One line a person reads: "13.82 bits: better than 71% of the 128 sampled views, nearest sample #41 (6.2 deg
    away)"."""
    text = f"{score.entropy:.2f} bits"
    if comparison is None:
        return text
    c = comparison
    if c.ranked is not None and f"{c.ranked:.2f}" != f"{score.entropy:.2f}":
        text += f" ({c.ranked:.2f} seen as the samples were, {c.projection})"
    text += (f": better than {100 * c.better_than:.0f}% of the {c.views} sampled views, nearest sample #{c.nearest} "
             f"({c.angle:.1f} deg away")  # fmt: skip
    text += f", JS {c.js:.3f} bits)" if c.js is not None else ")"
    return text


SCORE_SCHEMA = "blender_viewsel.score/1"


def score_json(score: ViewScore, comparison: Comparison | None, given: dict) -> str:
    """The JSON of a score (schema ``blender_viewsel.score/1``): ``given`` (what was asked), the score, and its
    comparison (null without a result)."""
    data = {"schema": SCORE_SCHEMA, **given, **asdict(score), "most": score.most}
    data["against"] = None if comparison is None else asdict(comparison)
    return json.dumps(_clean(data), indent=1, allow_nan=False) + "\n"


def setting_differences(facts: dict, result: Result) -> list[str]:
    """Each setting that makes ``result`` score the volume otherwise than ``facts`` say (``ViewScorer.facts``),
    as "transfer function (ramp here, 0.3:0,1:1 in the result)"; empty when they agree."""
    theirs = result.settings | {"shape": list(result.shape)}
    out = []

    def differ(key: str, label: str, same) -> None:
        mine, other = facts.get(key), theirs.get(key)
        if not same(mine, other):
            out.append(f"{label} ({_shown(key, facts)} here, {_shown(key, theirs)} in the result)")

    differ("tf_points", "transfer function", _same_function)
    differ("tf_range", "tf range", _close)
    differ("bins", "bins", _equal)
    differ("opacity_threshold", "opacity threshold", _close)
    differ("importance", "importance", lambda a, b: _base(a) == _base(b))
    if facts.get("importance") is not None:
        differ("importance_mode", "importance mode", _equal)
    differ("max_resolution", "max resolution", _equal)
    differ("shape", "volume shape", _equal)
    return out


def _equal(a, b) -> bool:
    return a == b


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=_POINT_TOLERANCE, atol=_POINT_TOLERANCE))


def _same_function(a, b) -> bool:
    """Two transfer functions' (value, opacity) points give the same opacities: compared where the one with more
    points has them (a material's ramp is read back as 256 samples of the spec a command line gave)."""
    if a is None or b is None:
        return a is b
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    xs = (a if len(a) >= len(b) else b)[:, 0]
    return _close(np.interp(xs, a[:, 0], a[:, 1]), np.interp(xs, b[:, 0], b[:, 1]))


def _base(path) -> str | None:
    return None if path is None else os.path.basename(str(path))


def _shown(key: str, values: dict) -> str:
    value = values.get(key)
    if key == "tf_points":
        return values.get("transfer_function") or "?"
    if value is None:
        return "none"
    if isinstance(value, list):
        return "x".join(map(str, value)) if key == "shape" else ",".join(f"{v:g}" for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)
