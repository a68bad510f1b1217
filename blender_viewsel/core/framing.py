# SPDX-License-Identifier: GPL-3.0-or-later
"""Camera framing: where a camera stands to see the scored volume, and what a given camera sees.

Plain numbers and numpy arrays in and out (no bpy, no mathutils): the scene code turns them into
Blender cameras, rigs and viewports, and reads cameras back through ``seen_view``.

Conventions, as in Blender: a camera looks down its own -Z with +Y up; rotations are quaternions
(w, x, y, z); a 4x4 matrix maps column vectors (``matrix @ (x, y, z, 1)``), as ``np.array(obj.matrix_world)``
gives it. A view direction is a unit vector in the volume's object space from the volume centre toward
the camera (the view sphere's convention). Fields of view are in radians, lenses and sensors in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ViewselError

OUTLINE_BLOCKS = 24  # blocks a side of the kept voxels' box the framing outline is drawn on
MARGIN = 1.05  # the bounding sphere fills 1 / MARGIN of the narrower field of view
SENSOR_FITS = ("AUTO", "HORIZONTAL", "VERTICAL")
# A new Blender camera's lens: what Create Cameras frames with by default (``field_of_view``'s keywords).
DEFAULT_LENS = {"lens": 50.0, "sensor_width": 36.0, "sensor_height": 24.0, "sensor_fit": "AUTO"}
# NOTE: the 3D viewport frames as a 36 mm sensor (fit AUTO) with a zoom of 2: wider than a camera of the
# same lens (BKE_camera_params_from_view3d, CAMERA_PARAM_ZOOM_INIT_PERSP).
VIEWPORT_SENSOR = 72.0
_IDENTITY = np.eye(4)
_CORNERS = np.array([(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])  # times the extent


@dataclass(frozen=True, eq=False)
class PlacedVolume:
    """The scored volume's box (``center`` +- ``extent`` / 2 in object space) as its object's ``matrix`` places it.

    ``world_centre`` and ``radius`` are the box's circumscribed sphere in world space: centred on the
    box's centre (the box stays a parallelepiped, symmetric about it) through its farthest corner, so it
    holds under rotation, non-uniform scale and shear alike.
    """

    matrix: np.ndarray
    center: np.ndarray
    extent: np.ndarray
    world_centre: np.ndarray
    radius: float

    @classmethod
    def of(cls, center, extent, matrix=None) -> PlacedVolume:
        """The placed box of a Result's ``center`` and ``extent``; ``matrix`` None puts object space at the origin."""
        matrix = _IDENTITY if matrix is None else np.asarray(matrix, dtype=np.float64)
        center = np.asarray(center, dtype=np.float64)
        extent = np.asarray(extent, dtype=np.float64)
        linear = matrix[:3, :3]
        world_centre = linear @ center + matrix[:3, 3]
        radius = float(np.max(np.linalg.norm((_CORNERS * extent) @ linear.T, axis=1)))
        return cls(matrix, center, extent, world_centre, radius)

    def direction(self, direction) -> np.ndarray:
        """Object-space direction(s) (3,) or (N, 3) as unit world vectors: where the camera stands for that view."""
        world = np.asarray(direction, dtype=np.float64) @ self.matrix[:3, :3].T
        return world / np.linalg.norm(world, axis=-1, keepdims=True)

    def point(self, direction, distance: float) -> np.ndarray:
        """World point(s) at ``distance`` from the centre toward object-space direction(s)."""
        return self.world_centre + distance * self.direction(direction)

    def points(self, local) -> np.ndarray:
        """Object-space points (N, 3) in the world."""
        local = np.asarray(local, dtype=np.float64)
        return local @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def object_direction(self, world_vector) -> np.ndarray:
        """A world vector as a unit object-space direction (the inverse of ``direction``)."""
        local = self._inverse()[:3, :3] @ np.asarray(world_vector, dtype=np.float64)
        return local / np.linalg.norm(local)

    def contains(self, world_point) -> bool:
        """Whether a world point lies inside the volume's box."""
        local = (self._inverse() @ np.append(np.asarray(world_point, dtype=np.float64), 1.0))[:3]
        return bool(np.all(np.abs(local - self.center) <= 0.5 * self.extent))

    def _inverse(self) -> np.ndarray:
        try:
            return np.linalg.inv(self.matrix)
        except np.linalg.LinAlgError:
            raise ViewselError("the volume object's transform is flat (a scale of 0): no view reaches it") from None


def field_of_view(lens: float, sensor_width: float, sensor_height: float, sensor_fit: str, aspect: float) -> float:
    """The narrower of a camera's two fields of view (radians) for a picture ``aspect`` = width / height.

    As Blender fits the sensor: AUTO spans the longer side with the sensor width, HORIZONTAL the width
    with the sensor width, VERTICAL the height with the sensor height.
    """
    if sensor_fit not in SENSOR_FITS:
        raise ViewselError(f"sensor fit must be one of {', '.join(SENSOR_FITS)}, got {sensor_fit!r}")
    if lens <= 0 or aspect <= 0:
        raise ViewselError(f"lens and aspect must be positive, got lens {lens} and aspect {aspect}")
    sensor = sensor_height if sensor_fit == "VERTICAL" else sensor_width
    if sensor_fit == "AUTO":
        sensor_fit = "HORIZONTAL" if aspect >= 1.0 else "VERTICAL"
    # The other side spans the fitted one times its share of the picture.
    other = 1.0 / aspect if sensor_fit == "HORIZONTAL" else aspect
    return 2.0 * math.atan(0.5 * sensor * min(1.0, other) / lens)


def viewport_field_of_view(lens: float, aspect: float) -> float:
    """The narrower field of view (radians) of a perspective 3D viewport of ``lens`` (``space.lens``) and aspect."""
    return field_of_view(lens, VIEWPORT_SENSOR, VIEWPORT_SENSOR, "AUTO", aspect)


def fit_distance(radius: float, fov: float, margin: float = MARGIN) -> float:
    """Distance from a sphere's centre at which it fills 1 / ``margin`` of a field of view ``fov``."""
    return margin * radius / math.sin(0.5 * fov)


def clip_planes(distance: float, radius: float) -> tuple[float, float]:
    """(clip start, clip end) for a camera ``distance`` from the centre of a sphere of ``radius``.

    Start at 1% of the gap to the sphere (room to move in), end at twice the sphere's far side (room to
    move out), never closer than a thousandth of the radius.
    """
    return max(0.01 * (distance - radius), 1e-3 * radius), 2.0 * (distance + radius)


def guide_radius(radius: float, distance: float) -> float:
    """Radius of a guide sphere around the volume (the view-sphere map): between the volume and the cameras.

    The geometric mean of the bounding sphere's radius and the cameras' distance, so the guide stays
    nearer the volume when a long lens puts the cameras far away.
    """
    return math.sqrt(radius * distance)


def look_at(direction) -> np.ndarray:
    """The rotation (w, x, y, z) of a camera standing toward ``direction`` from its target and looking back at it.

    The camera's -Z points along -``direction`` and its +Y as near world +Z as it can: a turn by the polar
    angle about X, then by the azimuth plus 90 degrees about Z. The same rotation as mathutils'
    ``(-direction).to_track_quat('-Z', 'Y')``, including at the poles.
    """
    x, y, z = (float(c) for c in direction)
    across = math.hypot(x, y)
    polar = math.atan2(across, z)
    # Straight above or below the target, mathutils keeps +Y on world -Y (above) or +Y (below).
    azimuth = math.atan2(y, x) if across > 0.0 else 0.5 * math.pi
    turn = 0.5 * (azimuth + 0.5 * math.pi)
    c, s = math.cos(turn), math.sin(turn)
    cp, sp = math.cos(0.5 * polar), math.sin(0.5 * polar)
    return np.array([c * cp, c * sp, s * sp, s * cp])


def rotation_matrix(quaternion) -> np.ndarray:
    """The 3x3 rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The quaternion product a b (b's rotation first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _turn(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``start`` to unit vector ``end``."""
    cosine = float(start @ end)
    if cosine < -1.0 + 1e-12:  # opposite: half a turn about any axis across ``start``
        helper = np.eye(3)[int(np.argmin(np.abs(start)))]
        axis = np.cross(start, helper)
        return np.concatenate([[0.0], axis / np.linalg.norm(axis)])
    quaternion = np.concatenate([[1.0 + cosine], np.cross(start, end)])
    return quaternion / np.linalg.norm(quaternion)


def orbit_rotations(directions) -> np.ndarray:
    """(N, 4) rotations taking +Z to each direction, for a rig whose camera sits on its +Z looking at its centre.

    The first is ``look_at`` of the first direction; each next is the smallest turn from the one before
    (no roll flips). That turn's w is cos(angle / 2) >= 0, and it is also the dot product of the two
    keys, so consecutive quaternions agree in sign and interpolating between them goes the short way.
    """
    targets = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    targets = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    rotations = np.empty((len(targets), 4))
    for i, target in enumerate(targets):
        rotation = look_at(target) if i == 0 else _multiply(_turn(targets[i - 1], target), rotations[i - 1])
        rotations[i] = rotation / np.linalg.norm(rotation)
    return rotations


@dataclass(frozen=True, eq=False)
class Shot:
    """Where a camera stands (world ``location``, ``rotation`` (w, x, y, z)), how far from the centre, and its clips."""

    location: np.ndarray
    rotation: np.ndarray
    distance: float
    clip_start: float
    clip_end: float
    shift: tuple[float, float] = (0.0, 0.0)  # the lens shift (Blender's shift_x, shift_y) centring the picture


def camera_shot(volume: PlacedVolume, direction, fov: float, fit: Fit | None = None) -> Shot:
    """The camera for object-space view ``direction``: looking at the volume's centre, its sphere fitting ``fov``;
    with ``fit``, looking along the same line of sight at what the transfer function keeps, framed tight."""
    world = volume.direction(direction)
    rotation = look_at(world)
    if fit is not None and fit.outline is not None and len(fit.outline):
        distance, shift = _fitted(volume.points(fit.outline) - volume.world_centre, rotation_matrix(rotation), fov, fit)
        location = volume.world_centre + distance * world
        return Shot(location, rotation, distance, *clip_planes(distance, volume.radius), shift)
    distance = fit_distance(volume.radius, fov)
    return Shot(volume.world_centre + distance * world, rotation, distance, *clip_planes(distance, volume.radius))


@dataclass(frozen=True)
class Fit:
    """Tight framing: the outline of what the transfer function keeps (object space, ``kept_outline``), the
    picture's width over height, and the share of the frame left free around the outline on its tighter side."""

    outline: np.ndarray | None
    aspect: float = 16 / 9
    margin: float = MARGIN - 1.0


def _fitted(points: np.ndarray, axes: np.ndarray, fov: float, fit: Fit) -> tuple[float, tuple[float, float]]:
    """(distance, lens shift) of a perspective camera with ``axes`` (its x, y, z columns) on the line from the
    centre (the origin of ``points``) along its z, showing every point.

    The camera keeps the view's line of sight and its place on it: the lens shift centres the points' extent,
    and the distance is the least at which that extent fits the frame less its margin (found by bisection:
    the extent only shrinks as the camera steps back).
    """
    half = math.tan(0.5 * fov)  # the narrower side's; the other is wider by the aspect
    tangents = np.array((half * fit.aspect, half) if fit.aspect >= 1.0 else (half, half / fit.aspect))
    local = points @ axes  # (across, up, toward the camera)
    depth = local[:, 2]

    def extent(distance: float) -> tuple[np.ndarray, np.ndarray]:
        seen = local[:, :2] / (distance - depth)[:, None]  # the tangents each point is seen at
        low, high = seen.min(axis=0), seen.max(axis=0)
        return 0.5 * (low + high), 0.5 * (high - low)

    def fits(distance: float) -> bool:
        return bool(np.all(extent(distance)[1] * (1.0 + fit.margin) <= tangents))

    near = float(depth.max()) + 1e-9 * (1.0 + float(np.abs(local).max()))
    far = max(2.0 * near, 1e-9)
    while not fits(far):
        far *= 2.0
    for _ in range(60):
        middle = 0.5 * (near + far)
        near, far = (near, middle) if fits(middle) else (middle, far)
    centre = extent(far)[0]
    # NOTE: Blender's shift is a fraction of the frame's larger side, which spans twice its tangent.
    return far, tuple(float(c) for c in centre / (2.0 * tangents.max()))


def kept_outline(mask: np.ndarray, spacing, origin=(0.0, 0.0, 0.0), blocks: int = OUTLINE_BLOCKS) -> np.ndarray | None:
    """Corners of a convex hull around the ``mask``ed voxels (their whole cells), object space; None: none kept.

    What tight framing fits (``Fit``). The kept voxels' box is cut into at most ``blocks`` blocks a side and
    the hull taken around the blocks that keep any: a few hundred corners at most, never inside a kept voxel,
    and at most a block (1/``blocks`` of that box) beyond them.
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    low = np.array([np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis))).min() for axis in range(3)])
    high = np.array([np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis))).max() for axis in range(3)])
    size = high - low + 1
    step = -(-size // blocks)  # voxels a block, per axis
    cropped = mask[low[0] : high[0] + 1, low[1] : high[1] + 1, low[2] : high[2] + 1]
    padded = np.zeros(tuple(-(-size // step) * step), dtype=bool)
    padded[: size[0], : size[1], : size[2]] = cropped
    counts = padded.shape // step
    coarse = padded.reshape(counts[0], step[0], counts[1], step[1], counts[2], step[2]).any(axis=(1, 3, 5))
    corners = _cell_hull(coarse)  # in blocks, from the first block's outer corner
    cells = np.clip(corners * step + low - 0.5, low - 0.5, high + 0.5)
    return cells * np.asarray(spacing, dtype=np.float64) + np.asarray(origin, dtype=np.float64)


def _cell_hull(mask: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of the ``mask``ed cells, in cell units from the grid's outer corner.

    The hull of each column's first and last kept cell holds them all; its vertices, grown by half a cell each
    way, give the cells' hull.
    """
    from scipy.spatial import ConvexHull, QhullError

    x, y = np.nonzero(mask.any(axis=2))
    first = np.argmax(mask[x, y, :], axis=1)
    last = mask.shape[2] - 1 - np.argmax(mask[x, y, ::-1], axis=1)
    centres = np.concatenate([np.stack([x, y, first], axis=1), np.stack([x, y, last], axis=1)]).astype(np.float64)
    try:
        centres = centres[ConvexHull(centres).vertices]
    except (QhullError, ValueError):  # flat or too few for a hull: their box holds them
        low, high = centres.min(axis=0), centres.max(axis=0)
        centres = low + (_CORNERS + 0.5) * (high - low)
    cells = (centres[:, None, :] + _CORNERS[None, :, :]).reshape(-1, 3)
    try:
        cells = cells[ConvexHull(cells).vertices]
    except (QhullError, ValueError):
        cells = np.unique(cells, axis=0)
    return cells + 0.5


@dataclass(frozen=True, eq=False)
class ViewportView:
    """A 3D viewport's view: ``region_3d.view_location``, ``view_rotation`` (w, x, y, z) and ``view_distance``."""

    location: np.ndarray
    rotation: np.ndarray
    distance: float


def viewport_view(
    volume: PlacedVolume, direction, lens: float, aspect: float, orthographic: bool = False
) -> ViewportView:
    """The viewport view of object-space ``direction`` for a viewport of ``lens`` (``space.lens``) and aspect.

    Perspective: the eye stands ``distance`` from the centre, as a camera would. Orthographic: the
    distance sets the scale instead, the narrower side showing ``2 * distance * tan(fov / 2)`` (Blender's
    ortho scale from view_distance and lens): the sphere's diameter times the margin.
    """
    half = 0.5 * viewport_field_of_view(lens, aspect)
    distance = MARGIN * volume.radius / (math.tan(half) if orthographic else math.sin(half))
    return ViewportView(volume.world_centre.copy(), look_at(volume.direction(direction)), distance)


@dataclass(frozen=True, eq=False)
class SeenView:
    """What a camera sees of the volume (see ``seen_view``)."""

    direction: np.ndarray  # object space, unit: opposite the line of sight (the view sphere's convention)
    distance: float  # from the volume centre to the camera, in bounding-sphere radii
    field_of_view: float  # the narrower one, radians
    framing: float  # fit_distance / the camera's distance: 1 where camera_shot stands, above 1 when closer
    off_centre: float  # radians between the line of sight and the line to the volume centre
    inside: bool  # the camera stands inside the volume's box


def seen_view(volume: PlacedVolume, pose, fov: float) -> SeenView:
    """What a camera at ``pose`` with field of view ``fov`` sees of the volume: the inverse of ``camera_shot``.

    ``pose`` is camera to world (4x4): a camera's ``matrix_world``, or a viewport's ``region_3d.view_matrix``
    inverted (with ``viewport_field_of_view`` of ``space.lens``).

    The direction follows the line of sight, as the visibility sweep does (orthographic rays): panning a
    camera sideways keeps its direction and shows in ``off_centre``. For an orthographic view only the
    direction and ``inside`` mean anything.
    """
    pose = np.asarray(pose, dtype=np.float64)
    eye = pose[:3, 3]
    sight = -pose[:3, 2] / np.linalg.norm(pose[:3, 2])
    to_centre = volume.world_centre - eye
    gap = float(np.linalg.norm(to_centre))
    off_centre = math.acos(min(1.0, max(-1.0, float(sight @ to_centre) / gap))) if gap > 0 else 0.0
    distance = gap / volume.radius if volume.radius > 0 else math.inf
    framing = fit_distance(1.0, fov) / distance if distance > 0 else math.inf
    return SeenView(volume.object_direction(-sight), distance, fov, framing, off_centre, volume.contains(eye))
