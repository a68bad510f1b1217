# SPDX-License-Identifier: GPL-3.0-or-later
"""A tour of the representative views: the visiting order, and a camera's keyed turn from view to view.

The camera stands on an orbit rig (as the series' camera path does, ``scene/camera_path.py``): an
Empty at the volume's centre whose quaternion rotation carries the camera, which sits on the Empty's
+Z at the framing distance and looks at the centre. So the framing never changes and the camera never
passes through the volume. On top of that the camera rolls about its own line of sight, so that at
each view it stands exactly as that view's camera does (``framing.look_at``: upright).

- **Order**: from the best view (the first given), the order of the rest that makes the total turning
  (the sum of the great-circle angles between consecutive views) smallest, optionally back to the
  start. Exact (Held-Karp) for up to ``EXACT_LIMIT`` views; beyond, nearest neighbour improved by 2-opt.
- **Timing**: the camera holds each view for ``hold`` frames, then turns to the next in a time
  proportional to the angle (``quarter_turn`` frames per 90 degrees, at least ``MIN_MOVE``).
- **Motion**: between two views the rig's quaternion goes from one key to the next along
  ``normalise((1 - s) q0 + s q1)``, with ``s`` the smoothstep 3u^2 - 2u^3 of the move's elapsed fraction
  ``u``: eased in and out. The two keys differ by the smallest turn between the views (their dot is
  cos(angle / 2) >= 0), so this is a turn about one axis: the camera moves along the great circle.
  That is exactly what Blender's Bezier F-curves give with flat handles a third of the move long,
  each channel on its own, once the quaternion is normalised (``scene/tour.py`` keys them so).
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass

import numpy as np

from . import framing
from .errors import ViewselError

EXACT_LIMIT = 12  # Held-Karp's 2^n n^2 steps stay well under a second up to here
MIN_MOVE = 6  # frames: the shortest turn still reads as a move


def turn_angles(directions) -> np.ndarray:
    """(N, N) great-circle angles (radians) between unit directions."""
    units = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    units = units / np.linalg.norm(units, axis=1, keepdims=True)
    return np.arccos(np.clip(units @ units.T, -1.0, 1.0))


def path_length(order, angles: np.ndarray) -> float:
    """Total turning of visiting ``order`` (indices into ``angles``) in turn."""
    return float(sum(angles[a, b] for a, b in itertools.pairwise(order)))


def tour_order(directions, loop: bool = False) -> list[int]:
    """The visiting order of ``directions`` from the first that turns least in all; ``loop`` returns to it.

    A loop's order ends with the start again.
    """
    angles = turn_angles(directions)
    count = len(angles)
    if count == 0:
        raise ViewselError("a tour needs at least one view")
    if count <= 2:
        order = list(range(count))
    elif count <= EXACT_LIMIT:
        order = _held_karp(angles, loop)
    else:
        order = _two_opt(_nearest_neighbour(angles), angles, loop)
    return order + [0] if loop and count > 1 else order


def _held_karp(angles: np.ndarray, loop: bool) -> list[int]:
    """The exact shortest path from view 0 through all others (a cycle back to 0 when ``loop``)."""
    count = len(angles)
    full = (1 << (count - 1)) - 1  # bit k - 1 stands for view k; view 0 is always first
    # cost[mask][k]: the shortest path from 0 through the views in ``mask``, ending at view k (in mask).
    cost = [dict() for _ in range(full + 1)]
    parent = [dict() for _ in range(full + 1)]
    for k in range(1, count):
        cost[1 << (k - 1)][k] = angles[0, k]
    for mask in range(1, full + 1):
        for k, so_far in cost[mask].items():
            for nxt in range(1, count):
                bit = 1 << (nxt - 1)
                if mask & bit:
                    continue
                total = so_far + angles[k, nxt]
                if total < cost[mask | bit].get(nxt, math.inf) - 1e-12:
                    cost[mask | bit][nxt] = total
                    parent[mask | bit][nxt] = k
    closing = angles[:, 0] if loop else np.zeros(count)
    last = min(cost[full], key=lambda k: (cost[full][k] + closing[k], k))
    order, mask = [], full
    while last != 0:
        order.append(last)
        last, mask = parent[mask].get(last, 0), mask & ~(1 << (last - 1))
    return [0, *reversed(order)]


def _nearest_neighbour(angles: np.ndarray) -> list[int]:
    order, left = [0], set(range(1, len(angles)))
    while left:
        nxt = min(left, key=lambda k: (angles[order[-1], k], k))
        order.append(nxt)
        left.remove(nxt)
    return order


def _two_opt(order: list[int], angles: np.ndarray, loop: bool) -> list[int]:
    """Reverse stretches of the path (never moving the start) while that shortens it."""
    route = order + [0] if loop else list(order)
    better = True
    while better:
        better = False
        for i in range(1, len(order) - 1):
            for j in range(i + 1, len(order)):
                # Reversing route[i..j] swaps two edges for two others; a path's open end has none.
                a, b, c = route[i - 1], route[i], route[j]
                after = route[j + 1] if j + 1 < len(route) else None
                gain = angles[a, b] - angles[a, c]
                if after is not None:
                    gain += angles[c, after] - angles[b, after]
                if gain > 1e-12:
                    route[i : j + 1] = route[i : j + 1][::-1]
                    better = True
    return route[: len(order)]


def is_frames_folder(target: str) -> bool:
    """Whether a tour's render target names a folder for PNG frames (it ends with a separator, or is a folder)
    rather than a video file."""
    return str(target).endswith(("/", os.sep)) or os.path.isdir(target)


def smoothstep(u):
    """3u^2 - 2u^3 of ``u`` clipped to [0, 1]: the eased fraction of a move (what flat-handled Beziers give)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def move_frames(angle: float, quarter_turn: int) -> int:
    """Frames to turn through ``angle`` radians at ``quarter_turn`` frames per 90 degrees (at least MIN_MOVE)."""
    return max(MIN_MOVE, round(quarter_turn * angle / (0.5 * math.pi)))


@dataclass(frozen=True, eq=False)
class TourPlan:
    """The keyed tour: the stops in visiting order, when the camera reaches and leaves each, and its pose there.

    ``views`` index the directions given to ``plan_tour``; ``rotations`` (S, 4) are the rig's quaternions
    (w, x, y, z) at the stops, ``rolls`` (S,) the camera's roll about its line of sight (radians, unwrapped).
    """

    views: tuple[int, ...]
    arrive: tuple[int, ...]
    leave: tuple[int, ...]
    directions: np.ndarray  # (S, 3) unit: where the camera stands at each stop, as given (world space)
    rotations: np.ndarray
    rolls: np.ndarray

    @property
    def frame_range(self) -> tuple[int, int]:
        return self.arrive[0], self.leave[-1]

    def keys(self) -> list[tuple[int, np.ndarray, float]]:
        """(frame, rig rotation, roll) of each key: the arrival and the departure of each stop (one if they meet)."""
        keys = []
        for arrive, leave, rotation, roll in zip(self.arrive, self.leave, self.rotations, self.rolls, strict=True):
            keys += [(frame, rotation, float(roll)) for frame in sorted({arrive, leave})]
        return keys

    def pose_at(self, frame: float) -> tuple[np.ndarray, float]:
        """(rig rotation, roll) at ``frame``: held at a stop, eased along the great circle between two."""
        stop = int(np.searchsorted(self.arrive, frame, side="right")) - 1
        if stop < 0:
            return self.rotations[0], float(self.rolls[0])
        if frame <= self.leave[stop] or stop == len(self.arrive) - 1:
            return self.rotations[stop], float(self.rolls[stop])
        s = float(smoothstep((frame - self.leave[stop]) / (self.arrive[stop + 1] - self.leave[stop])))
        rotation = (1.0 - s) * self.rotations[stop] + s * self.rotations[stop + 1]
        return rotation / np.linalg.norm(rotation), (1.0 - s) * self.rolls[stop] + s * self.rolls[stop + 1]

    def camera_matrix_at(self, frame: float) -> np.ndarray:
        """The camera's world rotation (3x3) at ``frame``: the rig's, then the roll about the camera's own Z."""
        rotation, roll = self.pose_at(frame)
        c, s = math.cos(roll), math.sin(roll)
        return framing.rotation_matrix(rotation) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rolls(directions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """The roll about the camera's Z after each rig rotation that makes it stand as ``look_at`` would, unwrapped.

    Both rotations take +Z to the direction, so they differ by a turn about it: the angle from the
    rig's X axis to ``look_at``'s.
    """
    rolls = np.empty(len(directions))
    for i, (direction, rotation) in enumerate(zip(directions, rotations, strict=True)):
        rig_x = framing.rotation_matrix(rotation)[:, 0]
        upright_x = framing.rotation_matrix(framing.look_at(direction))[:, 0]
        roll = math.atan2(float(direction @ np.cross(rig_x, upright_x)), float(rig_x @ upright_x))
        if i:
            roll -= 2.0 * math.pi * round((roll - rolls[i - 1]) / (2.0 * math.pi))
        rolls[i] = roll
    return rolls


def plan_tour(directions, hold: int = 24, quarter_turn: int = 48, loop: bool = False, start: int = 1) -> TourPlan:
    """The tour through world ``directions`` (best first), from frame ``start``; see the module docstring."""
    if hold < 1 or quarter_turn < 1:
        raise ViewselError(
            f"a tour holds each view at least 1 frame and turns in at least 1, got {hold}, {quarter_turn}"
        )
    units = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    units = units / np.linalg.norm(units, axis=1, keepdims=True)
    order = tour_order(units, loop)
    angles = turn_angles(units)
    arrive, leave = [start], [start + hold - 1]
    for a, b in itertools.pairwise(order):
        arrive.append(leave[-1] + move_frames(angles[a, b], quarter_turn))
        leave.append(arrive[-1] + hold - 1)
    stops = units[order]
    rotations = framing.orbit_rotations(stops)
    return TourPlan(tuple(order), tuple(arrive), tuple(leave), stops, rotations, _rolls(stops, rotations))
