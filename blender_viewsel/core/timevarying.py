# SPDX-License-Identifier: GPL-3.0-or-later
"""View scores over time: conditional entropy, the best fixed view, segments and a camera path.

For steps t_1..t_n, the noteworthiness of voxel j at step i given step i-1 is
W_j(t_i | t_{i-1}) = (k |a_j(t_i) - a_j(t_{i-1})| + (1 - k) a_j(t_i)) I_j(t_i)
(step 1 uses the static W = a I). The visual probability q_j = v_j(t_i) / W_j,
normalised, has the entropy H_V(t_i | t_{i-1}); a view's total is their sum.
Every step shares one transfer-function value range (the series' min and max
unless the transfer function sets one), so opacities compare across steps.

``evaluate_series`` is a generator like ``pipeline.evaluate``: it yields
``Progress`` and returns a ``Result``. The Result keeps the static schema
(``views[*].entropy`` is the total over the series, ``best`` the best fixed
view, regions from JS distances between the views' time-averaged q) and adds
``Result.series`` (``steps``, ``best_fixed``, ``segments``, ``path``, ``path_summary`` in the JSON);
each view gains ``conditional_entropy`` (one per step) and ``total_entropy``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator

import numpy as np

from . import measures
from .errors import ViewselError
from .noteworthiness import inverse_noteworthiness, noteworthiness, value_information
from .pipeline import (
    Progress,
    check_memory,
    plan_atoms,
    resolved_settings,
    scored_copy,
    view_measures,
    view_records,
)
from .progress import relay
from .result import BestFixed, PathStep, PathSummary, Result, Segment, SeriesSection, SeriesStep
from .series import check_steps, frame_number
from .settings import SeriesOptions, Settings
from .transfer_function import TransferFunction
from .view_sphere import ViewSphere
from .visibility import rescaled_opacity
from .volume import VolumeData

# Angles within this of --max-turn count as allowed: sample spacings are computed in floating point.
_ANGLE_SLACK = 1e-9
MIN_SEGMENT_STEPS = 2
TIE_BITS = 1e-4  # entropies this close are the same score (symmetric views differ by rounding)


# ----------------------------------------------------------------------------- measures


def conditional_inverse_weight(
    opacity: np.ndarray,
    previous: np.ndarray | None,
    information: np.ndarray,
    k: float,
    opacity_threshold: float,
    change_threshold: float,
) -> np.ndarray:
    """1 / W_j(t_i | t_{i-1}) on kept voxels, 0 elsewhere; the static 1 / (a I) when ``previous`` is None.

    A voxel is kept when its opacity or its change of opacity reaches its threshold, and W > 0.
    With no change this keeps exactly the static voxels, and W is (1 - k) times the static W, which
    the normalisation of q cancels: a still series scores as its static step does.
    """
    if previous is None:
        return inverse_noteworthiness(opacity, noteworthiness(opacity, information), opacity_threshold)
    change = np.abs(opacity - previous)
    weight = (np.float32(k) * change + np.float32(1.0 - k) * opacity) * information
    kept = ((opacity >= opacity_threshold) | (change >= change_threshold)) & (weight > 0)
    inverse = np.zeros(weight.shape, dtype=np.float32)
    np.divide(1.0, weight, out=inverse, where=kept)
    return inverse


def angle_matrix(directions: np.ndarray) -> np.ndarray:
    """Angles in radians between all pairs of (unit) directions."""
    unit = np.asarray(directions, dtype=np.float64)
    unit = unit / np.linalg.norm(unit, axis=1, keepdims=True)
    return np.arccos(np.clip(unit @ unit.T, -1.0, 1.0))


def best_path(entropy: np.ndarray, directions: np.ndarray, penalty: float, max_turn: float) -> tuple[np.ndarray, float]:
    """The view per step maximising sum H[i, v_i] - penalty * sum angle(v_{i-1}, v_i), by dynamic programming.

    ``entropy`` is (steps, views); a move is allowed when its angle is at most ``max_turn`` degrees
    (staying is always allowed). Exact, O(steps * views^2). Ties go to the lowest view index.
    Returns (view per step, score).
    """
    entropy = np.asarray(entropy, dtype=np.float64)
    angles = angle_matrix(directions)
    # transition[u, v]: what moving from u to v costs; -inf where the turn is too fast.
    transition = np.where(angles <= math.radians(max_turn) + _ANGLE_SLACK, -penalty * angles, -np.inf)
    np.fill_diagonal(transition, 0.0)
    score = entropy[0].copy()
    back = np.zeros(entropy.shape, dtype=np.int64)
    for i in range(1, len(entropy)):
        candidates = score[:, None] + transition
        back[i] = np.argmax(candidates, axis=0)
        score = candidates[back[i], np.arange(entropy.shape[1])] + entropy[i]
    views = np.empty(len(entropy), dtype=np.int64)
    views[-1] = int(np.argmax(score))
    for i in range(len(entropy) - 1, 0, -1):
        views[i - 1] = back[i, views[i]]
    return views, float(score[views[-1]])


def path_score(entropy: np.ndarray, directions: np.ndarray, views, penalty: float) -> float:
    """Summed entropy of a path minus its motion penalty (what ``best_path`` maximises)."""
    views = np.asarray(views)
    angles = angle_matrix(directions)
    gain = float(np.asarray(entropy)[np.arange(len(views)), views].sum())
    return gain - penalty * float(angles[views[:-1], views[1:]].sum())


def find_segments(entropy: np.ndarray, count: int | None = None) -> list[tuple[int, int, int]]:
    """(first step, last step, view) per segment: the view with the highest summed entropy over it.

    ``count`` splits the steps into that many near-equal runs. Without it, a run goes on while its
    view stays within ``TIE_BITS`` of the step's best (symmetric views tie up to rounding, and a tie
    is no reason to cut); a run shorter than ``MIN_SEGMENT_STEPS`` joins the neighbour whose view
    scores higher on it, so that one odd step (often the step where the change happens) does not
    make a segment of its own; neighbours that end up with the same view merge.
    """
    entropy = np.asarray(entropy, dtype=np.float64)
    steps = len(entropy)

    def view_of(a: int, b: int) -> int:
        return int(np.argmax(entropy[a : b + 1].sum(axis=0)))

    if count is not None:
        runs = [(int(r[0]), int(r[-1])) for r in np.array_split(np.arange(steps), count)]
        return [(a, b, view_of(a, b)) for a, b in runs]
    runs, current = [[0, 0]], int(np.argmax(entropy[0]))
    for i in range(1, steps):
        if entropy[i, current] >= entropy[i].max() - TIE_BITS:
            runs[-1][1] = i
        else:
            runs.append([i, i])
            current = int(np.argmax(entropy[i]))
    while len(runs) > 1:
        short = next((r for r, (a, b) in enumerate(runs) if b - a + 1 < MIN_SEGMENT_STEPS), None)
        if short is None:
            break
        a, b = runs[short]
        neighbours = [n for n in (short - 1, short + 1) if 0 <= n < len(runs)]
        into = max(neighbours, key=lambda n: (entropy[a : b + 1, view_of(*runs[n])].sum(), -n))
        lo, hi = sorted((short, into))
        runs[lo : hi + 1] = [[runs[lo][0], runs[hi][1]]]
    segments: list[tuple[int, int, int]] = []
    for a, b in runs:
        view = view_of(a, b)
        if segments and segments[-1][2] == view:
            segments[-1] = (segments[-1][0], b, view)
        else:
            segments.append((a, b, view))
    return segments


# ----------------------------------------------------------------------------- evaluation


def series_value_range(steps: list[VolumeData], tf: TransferFunction) -> tuple[float, float]:
    """One value range for every step: the transfer function's, else the series' min and max."""
    if tf.value_range is not None:
        return tf.value_range
    return min(float(s.data.min()) for s in steps), max(float(s.data.max()) for s in steps)


def evaluate_series(
    steps: list[VolumeData],
    tf: TransferFunction,
    sphere: ViewSphere,
    backend,
    settings: Settings = Settings(),
    options: SeriesOptions = SeriesOptions(),
) -> Generator[Progress, None, Result]:
    """Score every view at every step; yields ``Progress``, returns the ``Result`` (see the module docstring)."""
    steps = check_steps(steps)
    options.check(len(steps))
    settings.check(sphere.count)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    originals = steps
    steps = [scored_copy(s, settings, backend) for s in steps]
    budget = min(settings.atom_budget or options.atom_budget, options.atom_budget)
    check_memory(steps[0].shape, sphere.count, budget, steps[0].source)
    value_range = series_value_range(originals, tf)
    threshold = settings.opacity_threshold
    change_threshold = threshold if options.change_threshold is None else options.change_threshold

    def fields():
        """(opacity, 1/W) of each step in turn: recomputed rather than held, 2 fields per step is a lot."""
        previous = None
        for step in steps:
            opacity = tf.opacity(step.data, value_range)
            if step.empty is not None:
                opacity[step.empty] = 0.0
            information = value_information(step.data, settings.bins, step.empty)
            inverse = conditional_inverse_weight(opacity, previous, information, options.k, threshold, change_threshold)
            yield opacity, inverse
            previous = opacity

    # One atom grid for every step, sized on the voxels any step keeps, so that masses add up over time.
    yield Progress(0.0, "transfer function and noteworthiness")
    ever_kept = np.zeros(steps[0].shape, dtype=bool)
    kept_counts = []
    for _, inverse in fields():
        ever_kept |= inverse > 0
        kept_counts.append(int(np.count_nonzero(inverse)))
    if not ever_kept.any():
        lo, hi = value_range
        raise ViewselError(
            f"transfer function {tf.spec or tf.points} leaves no voxel with opacity >= {threshold:g} at any step "
            f"over values {lo:g}..{hi:g}: nothing to score",
            originals[0].source or None,
        )
    # NOTE: blocks only (no sampled lattice): the JS here is between time-averaged distributions.
    plan = plan_atoms(ever_kept, budget, samples=False)
    block, occupied = plan.block, plan.kept_blocks
    del ever_kept
    timings["prepare"] = time.perf_counter() - clock

    clock = time.perf_counter()
    views = sphere.count
    entropy = np.zeros((len(steps), views))
    mean_q = np.zeros((views, len(occupied)))  # per view, q summed over each atom, summed over the steps
    with backend:
        for i, (opacity, inverse) in enumerate(fields()):
            swept = rescaled_opacity(opacity, min(originals[i].spacing), min(steps[i].spacing))
            backend.open(swept, steps[i].spacing, inverse, block)
            for j, summary in enumerate(backend.summaries(sphere.directions)):
                entropy[i, j] = summary.entropy
                if summary.sigma > 0:
                    mean_q[j] += summary.atom_mass[occupied] * (1.0 / summary.sigma)
                yield Progress(
                    0.9 * (i * views + j + 1) / (len(steps) * views), f"step {i + 1}/{len(steps)}, view {j + 1}/{views}"
                )
        backend_name = backend.name
        js_on_backend = getattr(backend, "js_matrix", None)
        timings["visibility"] = time.perf_counter() - clock

        clock = time.perf_counter()
        yield Progress(0.9, "view distances")
        probabilities = measures.atom_probabilities(mean_q[:, mean_q.any(axis=0)])
        del mean_q
        js_steps = measures.as_steps(js_on_backend) if js_on_backend else measures.js_matrix_steps
        js = yield from relay(js_steps(probabilities), lambda f: Progress(0.9 + 0.07 * f, "view distances"))
    timings["js_matrix"] = time.perf_counter() - clock

    clock = time.perf_counter()
    yield Progress(0.97, "regions, segments and path")
    total = entropy.sum(axis=0)
    found = view_measures(js, sphere, total, settings)
    best_fixed = int(np.argmax(total))
    segments = find_segments(entropy, options.segments)
    path, score = best_path(entropy, sphere.directions, options.path_penalty, options.max_turn)
    angles = angle_matrix(sphere.directions)
    timings["regions"] = time.perf_counter() - clock

    def direction(v: int) -> list[float]:
        return [float(c) for c in sphere.directions[v]]

    resolved = resolved_settings(settings, sphere, tf, value_range, found, block, int(probabilities.shape[1])) | {
        "js_method": "exact" if block == 1 else f"{block}^3-voxel blocks of the time-averaged q",
        "importance": None,
        "k": options.k,
        "segments": options.segments,
        "path_penalty": options.path_penalty,
        "max_turn": options.max_turn,
        "change_threshold": change_threshold,
        "atom_budget": budget,
    }
    # A series view's ``entropy`` is its total; the per-step conditional entropies ride along.
    records = view_records(sphere, total, found, entropy)
    moves = [0.0] + [float(angles[a, b]) for a, b in zip(path[:-1], path[1:], strict=True)]
    section = SeriesSection(
        steps=[
            SeriesStep(i, s.source, s.name, frame_number(s.source), kept_counts[i]) for i, s in enumerate(originals)
        ],
        best_fixed=BestFixed(best_fixed, direction(best_fixed), float(total[best_fixed])),
        segments=[Segment(a, b, v, direction(v), float(entropy[a : b + 1, v].sum())) for a, b, v in segments],
        path=[
            PathStep(i, int(v), direction(v), float(entropy[i, v]), math.degrees(moves[i])) for i, v in enumerate(path)
        ],
        path_summary=PathSummary(
            score, float(entropy[np.arange(len(path)), path].sum()), float(sum(moves)), math.degrees(max(moves))
        ),
    )
    representatives = found.partition.representatives.tolist()  # region order, as for a single volume
    notes = list(dict.fromkeys(n for s in steps for n in s.notes))
    empty = [i for i, c in enumerate(kept_counts) if c == 0]
    if empty:
        notes.append(f"steps with no voxel to score (entropy 0 there): {', '.join(map(str, empty))}")
    timings["total"] = sum(timings.values())
    first = originals[0]
    return Result(
        source=first.source,
        shape=list(first.shape),
        spacing=list(first.spacing),
        settings=resolved,
        backend=backend_name,
        views=records,
        representatives=representatives,
        best=best_fixed,
        timings=timings,
        scored_shape=list(steps[0].shape) if steps[0] is not first else None,
        notes=notes,
        center=[float(c) for c in first.center],
        extent=[float(e) for e in first.extent],
        series=section,
    )


# ----------------------------------------------------------------------------- reading a result back


def conditional_entropies(result: Result) -> np.ndarray:
    """(steps, views) conditional entropies of a series Result, in memory or read back from JSON."""
    if result.series is None or any(v.conditional_entropy is None for v in result.views):
        raise ViewselError("not a time-series result: its views have no conditional_entropy")
    return np.asarray([v.conditional_entropy for v in result.views], dtype=np.float64).T


def path_views(result: Result) -> list[int]:
    """The path's view per step."""
    if result.series is None:
        raise ViewselError("not a time-series result: it has no camera path")
    return [p.view for p in result.series.path]


# ----------------------------------------------------------------------------- plot


PLOT_SIZE = (720, 360)
_MARGIN = (44, 14, 16, 22)  # left, right, top, bottom
_BACKGROUND = (255, 255, 255, 255)
_AXES = (60, 60, 60, 255)
_FIXED = (31, 119, 180, 255)
_PATH = (214, 39, 40, 255)
_OTHERS = ((150, 150, 150, 255), (44, 160, 44, 255), (148, 103, 189, 255), (255, 127, 14, 255))

# A 3x5 pixel font: only what the plot writes (numbers, "FIXED", "PATH", "V").
_GLYPHS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001010010010",
    "8": "111101111101111", "9": "111101111001111", ".": "000000000000010", "-": "000000111000000",
    " ": "000000000000000", "A": "010101111101101", "D": "110101101101110", "E": "111100110100111",
    "F": "111100110100100", "H": "101101111101101", "I": "111010010010111", "P": "110101110100100",
    "T": "111010010010010", "V": "101101101101010", "X": "101101010101101",
}  # fmt: skip


def _text(image: np.ndarray, x: int, y: int, text: str, colour, scale: int = 2) -> None:
    for n, char in enumerate(text.upper()):
        bits = _GLYPHS.get(char, _GLYPHS[" "])
        for row in range(5):
            for col in range(3):
                if bits[row * 3 + col] == "1":
                    x0, y0 = x + (4 * n + col) * scale, y + row * scale
                    image[y0 : y0 + scale, x0 : x0 + scale] = colour


def _line(image: np.ndarray, points: np.ndarray, colour, width: int) -> None:
    """A polyline of (x, y) pixel points, stamped as squares of ``width`` along each segment."""
    h, w = image.shape[:2]
    half = width // 2
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        for t in np.linspace(0.0, 1.0, n + 1):
            x, y = int(round(x0 + t * (x1 - x0))), int(round(y0 + t * (y1 - y0)))
            image[max(0, y - half) : min(h, y - half + width), max(0, x - half) : min(w, x - half + width)] = colour


def entropy_plot(result: Result, others: int = 3, size: tuple[int, int] = PLOT_SIZE) -> np.ndarray:
    """RGBA image (H, W, 4) of conditional entropy over time: the best fixed view (blue), up to
    ``others`` region representatives (grey, green, ...), and the camera path (red, on top)."""
    entropy = conditional_entropies(result)
    steps = len(entropy)
    fixed = result.series.best_fixed.view if result.series is not None else result.best
    path = path_views(result)
    lines = [(f"FIXED V{fixed}", entropy[:, fixed], _FIXED, 6)]  # wide: the path often runs on it
    extra_views = [v for v in result.representatives if v != fixed][:others]
    lines += [(f"V{v}", entropy[:, v], _OTHERS[n % len(_OTHERS)], 2) for n, v in enumerate(extra_views)]
    lines.append(("PATH", entropy[np.arange(steps), path], _PATH, 2))  # last: drawn on top

    width, height = size
    left, right, top, bottom = _MARGIN
    image = np.empty((height, width, 4), dtype=np.uint8)
    image[:] = _BACKGROUND
    values = np.concatenate([line[1] for line in lines])
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    plot_w, plot_h = width - left - right, height - top - bottom

    def to_pixels(series: np.ndarray) -> np.ndarray:
        x = left + np.arange(steps) * (plot_w - 1) / max(steps - 1, 1)
        y = top + (hi - series) / (hi - lo) * (plot_h - 1)
        return np.stack([x, y], axis=1)

    image[top : top + plot_h, left] = _AXES
    image[top + plot_h - 1, left : left + plot_w] = _AXES
    for i in range(steps):  # a tick per step
        x = int(round(left + i * (plot_w - 1) / max(steps - 1, 1)))
        image[top + plot_h : top + plot_h + 3, x] = _AXES
    _text(image, 2, top, f"{hi:.2f}", _AXES)
    _text(image, 2, top + plot_h - 10, f"{lo:.2f}", _AXES)
    _text(image, left, height - 12, "0", _AXES)
    _text(image, left + plot_w - 8 * len(str(steps - 1)), height - 12, str(steps - 1), _AXES)
    for _, series, colour, line_width in lines:
        _line(image, to_pixels(series), colour, line_width)
    x = left + 10
    for label, _, colour, _ in lines:  # the legend along the top
        image[top + 2 : top + 8, x : x + 12] = colour
        _text(image, x + 16, top + 1, label, colour)
        x += 16 + 8 * len(label) + 14
    return image


def write_entropy_plot(result: Result, png_path) -> None:
    """Write ``entropy_plot`` as a PNG (pure Python: no matplotlib, no bpy)."""
    from .png import write_png

    write_png(png_path, entropy_plot(result))
