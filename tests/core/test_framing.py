# SPDX-License-Identifier: GPL-3.0-or-later
"""Camera framing without Blender: bounding sphere, fields of view, distances, look-at, orbit keys, the inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blender_viewsel.core import framing
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.framing import PlacedVolume

CENTER = (3.0, -1.0, 2.5)
EXTENT = (4.0, 2.0, 6.0)
FITS_AND_ASPECTS = [(fit, aspect) for fit in framing.SENSOR_FITS for aspect in (0.3, 0.75, 1.0, 16 / 9, 4.0)]


def _rotation(angles) -> np.ndarray:
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _affine(linear, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = translation
    return matrix


def _sheared() -> np.ndarray:
    """A child's rotation under a parent's non-uniform scale: the box becomes a slanted parallelepiped."""
    return _affine(np.diag([3.0, 0.5, 1.0]) @ _rotation((0.4, -0.9, 0.7)), (5.0, 1.0, -2.0))


MATRICES = {
    "identity": np.eye(4),
    "moved and turned": _affine(_rotation((0.3, -0.7, 1.1)), (3.0, -2.0, 1.0)),
    "scaled unevenly": _affine(_rotation((1.0, 0.2, -0.4)) @ np.diag([0.5, 2.0, 1.5]), (0.0, 4.0, 0.0)),
    "sheared": _sheared(),
}


def _corners(volume: PlacedVolume) -> np.ndarray:
    """The box's 8 corners in world space."""
    signs = np.array(np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], indexing="ij")).reshape(3, -1).T
    local = volume.center + signs * volume.extent
    return local @ volume.matrix[:3, :3].T + volume.matrix[:3, 3]


def _half_tangents(lens, sensor_width, sensor_height, fit, aspect) -> tuple[float, float]:
    """tan of the horizontal and vertical half fields of view, written out from Blender's sensor-fit rules."""
    if fit == "AUTO":
        if aspect >= 1.0:
            horizontal = sensor_width / (2 * lens)
            return horizontal, horizontal / aspect
        vertical = sensor_width / (2 * lens)
        return vertical * aspect, vertical
    if fit == "HORIZONTAL":
        horizontal = sensor_width / (2 * lens)
        return horizontal, horizontal / aspect
    vertical = sensor_height / (2 * lens)
    return vertical * aspect, vertical


def _in_camera(shot_rotation, shot_location, points) -> np.ndarray:
    """Points in the camera's frame (it looks down its -Z)."""
    return (np.asarray(points) - shot_location) @ framing.rotation_matrix(shot_rotation)


def _pose(shot: framing.Shot) -> np.ndarray:
    return _affine(framing.rotation_matrix(shot.rotation), shot.location)


def _directions(count: int, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# The bounding sphere


def test_bounding_sphere_of_an_unplaced_box_is_half_its_diagonal():
    volume = PlacedVolume.of(CENTER, EXTENT)
    assert volume.world_centre == pytest.approx(CENTER)
    assert volume.radius == pytest.approx(0.5 * math.sqrt(16 + 4 + 36))


@pytest.mark.parametrize("name", MATRICES)
def test_bounding_sphere_passes_through_the_farthest_corner(name):
    matrix = MATRICES[name]
    volume = PlacedVolume.of(CENTER, EXTENT, matrix)
    assert volume.world_centre == pytest.approx(matrix[:3, :3] @ CENTER + matrix[:3, 3])
    distances = np.linalg.norm(_corners(volume) - volume.world_centre, axis=1)
    assert volume.radius == pytest.approx(distances.max())
    # Every point of the box is inside (the farthest points of a box are corners).
    inside = np.random.default_rng(1).uniform(-0.5, 0.5, size=(500, 3)) * EXTENT + CENTER
    world = inside @ matrix[:3, :3].T + matrix[:3, 3]
    assert np.linalg.norm(world - volume.world_centre, axis=1).max() <= volume.radius


def test_bounding_sphere_under_shear_is_not_the_first_diagonal():
    # The old rig's radius, |linear @ extent| / 2, left corners outside under a parent's uneven scale.
    volume = PlacedVolume.of(CENTER, EXTENT, _sheared())
    first_diagonal = 0.5 * np.linalg.norm(_sheared()[:3, :3] @ np.asarray(EXTENT))
    assert volume.radius > 1.05 * first_diagonal


def test_bounding_sphere_invariances():
    base = PlacedVolume.of(CENTER, EXTENT, MATRICES["scaled unevenly"])
    turn = _rotation((0.5, 1.2, -2.0))
    turned = PlacedVolume.of(CENTER, EXTENT, _affine(turn) @ MATRICES["scaled unevenly"])
    assert turned.radius == pytest.approx(base.radius)
    assert turned.world_centre == pytest.approx(turn @ base.world_centre)
    scaled = PlacedVolume.of(CENTER, EXTENT, _affine(2.5 * np.eye(3)) @ MATRICES["scaled unevenly"])
    assert scaled.radius == pytest.approx(2.5 * base.radius)
    moved = PlacedVolume.of(CENTER, EXTENT, _affine(np.eye(3), (7.0, 8.0, 9.0)) @ MATRICES["scaled unevenly"])
    assert moved.radius == pytest.approx(base.radius)
    assert moved.world_centre == pytest.approx(base.world_centre + (7.0, 8.0, 9.0))
    # Uneven scale: the box's own diagonal, scaled, not the largest scale times the diagonal.
    uneven = PlacedVolume.of((0, 0, 0), (1.0, 1.0, 1.0), _affine(np.diag([2.0, 1.0, 1.0])))
    assert uneven.radius == pytest.approx(0.5 * math.sqrt(6.0))


@pytest.mark.parametrize("name", MATRICES)
def test_directions_go_to_world_and_back(name):
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES[name])
    directions = _directions(20)
    world = volume.direction(directions)
    assert np.linalg.norm(world, axis=1) == pytest.approx(1.0)
    expected = directions @ MATRICES[name][:3, :3].T
    assert np.abs(np.cross(world, expected)).max() < 1e-12  # parallel
    assert np.all(np.sum(world * expected, axis=1) > 0)  # same way
    for d, w in zip(directions, world, strict=True):
        assert volume.object_direction(w) == pytest.approx(d)
    assert volume.point(directions[0], 2.0) == pytest.approx(volume.world_centre + 2.0 * world[0])


def test_contains():
    volume = PlacedVolume.of(CENTER, EXTENT, _sheared())
    assert volume.contains(volume.world_centre)
    corners = _corners(volume)
    assert volume.contains(volume.world_centre + 0.99 * (corners[0] - volume.world_centre))
    assert not volume.contains(volume.world_centre + 1.01 * (corners[0] - volume.world_centre))


def test_a_flat_volume_object_is_explained():
    volume = PlacedVolume.of(CENTER, EXTENT, _affine(np.diag([1.0, 0.0, 1.0])))
    with pytest.raises(ViewselError, match="flat"):
        volume.object_direction((0.0, 0.0, 1.0))


# Fields of view and distances


def test_field_of_view_of_the_default_camera():
    assert framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 1.0) == pytest.approx(2 * math.atan(0.36))
    # 16:9 frames by the height: the sensor width spans the width.
    assert framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 16 / 9) == pytest.approx(2 * math.atan(0.36 * 9 / 16))


@pytest.mark.parametrize("fit,aspect", FITS_AND_ASPECTS)
def test_sphere_fits_the_frustum_exactly_at_the_fit_distance(fit, aspect):
    lens, width, height = 35.0, 36.0, 30.0
    fov = framing.field_of_view(lens, width, height, fit, aspect)
    tangents = _half_tangents(lens, width, height, fit, aspect)
    assert fov == pytest.approx(2 * math.atan(min(tangents)))
    for margin in (1.0, framing.MARGIN):
        distance = framing.fit_distance(2.0, fov, margin)
        # A sphere of radius 2 at (0, 0, -distance): its distance to each side plane of the frustum.
        clearance = [distance * t / math.hypot(1.0, t) for t in tangents]
        assert min(clearance) == pytest.approx(margin * 2.0)
        assert max(clearance) >= margin * 2.0 - 1e-9


def test_viewport_field_of_view_is_twice_the_camera_zoom():
    assert framing.viewport_field_of_view(50.0, 1.0) == pytest.approx(2 * math.atan(0.72))
    assert framing.viewport_field_of_view(50.0, 0.5) == pytest.approx(2 * math.atan(0.72 * 0.5))
    assert framing.viewport_field_of_view(25.0, 2.0) == pytest.approx(2 * math.atan(1.44 * 0.5))


@pytest.mark.parametrize("fit,lens,aspect", [("DIAGONAL", 50.0, 1.0), ("AUTO", 0.0, 1.0), ("AUTO", 50.0, 0.0)])
def test_bad_lens_is_explained(fit, lens, aspect):
    with pytest.raises(ViewselError):
        framing.field_of_view(lens, 36.0, 24.0, fit, aspect)


def test_clip_planes_hold_the_sphere_with_room():
    for distance, radius in ((3.0, 1.0), (1.06, 1.0), (500.0, 20.0)):
        start, end = framing.clip_planes(distance, radius)
        assert 0 < start < distance - radius and end >= 2 * (distance + radius) - 1e-9


def test_guide_radius_lies_between_volume_and_cameras():
    assert 1.0 < framing.guide_radius(1.0, 5.0) < 5.0
    assert framing.guide_radius(2.0, 8.0) == pytest.approx(4.0)


# Where the camera looks


def test_look_at_points_minus_z_back_and_keeps_y_up():
    for direction in _directions(200, seed=2):
        quaternion = framing.look_at(direction)
        assert np.linalg.norm(quaternion) == pytest.approx(1.0)
        rotation = framing.rotation_matrix(quaternion)
        assert rotation.T @ rotation == pytest.approx(np.eye(3), abs=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        assert -rotation[:, 2] == pytest.approx(-direction)  # looks back along the direction
        assert rotation[2, 0] == pytest.approx(0.0, abs=1e-12)  # level horizon: camera X stays horizontal
        assert rotation[2, 1] >= 0.0  # Y up as far as it can
        assert rotation[2, 1] == pytest.approx(math.hypot(direction[0], direction[1]))


def test_look_at_at_the_poles_is_mathutils():
    # (-d).to_track_quat('-Z', 'Y') gives these straight above and below (checked against bpy in the Blender tier).
    assert framing.look_at((0.0, 0.0, 1.0)) == pytest.approx([0.0, 0.0, 0.0, 1.0], abs=1e-12)
    below = framing.rotation_matrix(framing.look_at((0.0, 0.0, -1.0)))
    assert below == pytest.approx(np.diag([-1.0, 1.0, -1.0]), abs=1e-12)


def test_orbit_rotations_take_the_short_way_around():
    directions = np.array([(1, 0, 0), (0, 1, 0), (-1, 0, 0), (0, -1, 0), (1, 0, 0), (0, 0, 1), (0, 0, -1), (0, 0, -1)])
    rotations = framing.orbit_rotations(directions)
    assert rotations.shape == (len(directions), 4)
    assert framing.rotation_matrix(rotations[0]) == pytest.approx(framing.rotation_matrix(framing.look_at((1, 0, 0))))
    for rotation, direction in zip(rotations, directions, strict=True):
        assert framing.rotation_matrix(rotation)[:, 2] == pytest.approx(direction, abs=1e-12)
    assert np.all(np.sum(rotations[1:] * rotations[:-1], axis=1) >= 0)
    for i in range(1, len(directions)):
        # The smallest turn: the rotation from one key to the next turns by the angle between the directions.
        step = framing.rotation_matrix(rotations[i]) @ framing.rotation_matrix(rotations[i - 1]).T
        turned = math.acos(np.clip((np.trace(step) - 1) / 2, -1, 1))
        between = math.acos(np.clip(directions[i] @ directions[i - 1], -1, 1))
        assert turned == pytest.approx(between, abs=1e-7)


# A camera at a view, and back


@pytest.mark.parametrize("name", MATRICES)
@pytest.mark.parametrize("fit,aspect", [("AUTO", 16 / 9), ("VERTICAL", 0.5), ("HORIZONTAL", 1.0)])
def test_camera_shot_frames_the_whole_box(name, fit, aspect):
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES[name])
    fov = framing.field_of_view(50.0, 36.0, 24.0, fit, aspect)
    tan_h, tan_v = _half_tangents(50.0, 36.0, 24.0, fit, aspect)
    for direction in _directions(12, seed=3):
        shot = framing.camera_shot(volume, direction, fov)
        assert shot.location == pytest.approx(volume.point(direction, shot.distance))
        assert shot.distance * math.sin(fov / 2) == pytest.approx(framing.MARGIN * volume.radius)
        centre = _in_camera(shot.rotation, shot.location, [volume.world_centre])[0]
        assert centre == pytest.approx([0.0, 0.0, -shot.distance])  # straight ahead
        corners = _in_camera(shot.rotation, shot.location, _corners(volume))
        depth = -corners[:, 2]
        assert np.all(np.abs(corners[:, 0]) < tan_h * depth) and np.all(np.abs(corners[:, 1]) < tan_v * depth)
        assert np.all((shot.clip_start < depth) & (depth < shot.clip_end))


@pytest.mark.parametrize("orthographic", [False, True])
@pytest.mark.parametrize("aspect", [0.5, 1.0, 1.6])
def test_viewport_view_fits_the_sphere(orthographic, aspect):
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES["moved and turned"])
    direction = _directions(1, seed=4)[0]
    view = framing.viewport_view(volume, direction, 35.0, aspect, orthographic)
    assert view.location == pytest.approx(volume.world_centre)
    assert framing.rotation_matrix(view.rotation)[:, 2] == pytest.approx(volume.direction(direction))
    if orthographic:  # the longer side shows distance * 72 / lens, the narrower one the sphere with its margin
        narrower = view.distance * framing.VIEWPORT_SENSOR / 35.0 * min(aspect, 1 / aspect)
        assert narrower == pytest.approx(2 * framing.MARGIN * volume.radius)
    else:
        half = framing.viewport_field_of_view(35.0, aspect) / 2
        assert view.distance * math.sin(half) == pytest.approx(framing.MARGIN * volume.radius)


@pytest.mark.parametrize("name", MATRICES)
def test_seen_view_inverts_camera_shot(name):
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES[name])
    fov = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 1.5)
    for direction in _directions(10, seed=5):
        shot = framing.camera_shot(volume, direction, fov)
        seen = framing.seen_view(volume, _pose(shot), fov)
        assert seen.direction == pytest.approx(direction)
        assert seen.distance == pytest.approx(shot.distance / volume.radius)
        assert seen.framing == pytest.approx(1.0)
        assert seen.off_centre == pytest.approx(0.0, abs=1e-6)
        assert seen.field_of_view == fov and not seen.inside


def test_seen_view_of_a_panned_closer_and_inside_camera():
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES["scaled unevenly"])
    fov = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", 1.0)
    direction = _directions(1, seed=6)[0]
    shot = framing.camera_shot(volume, direction, fov)
    pose = _pose(shot)
    panned = pose.copy()
    panned[:3, 3] += 0.3 * volume.radius * pose[:3, 0]  # sideways along the camera's X
    seen = framing.seen_view(volume, panned, fov)
    assert seen.direction == pytest.approx(direction)  # same line of sight, same view
    assert seen.off_centre == pytest.approx(math.atan(0.3 * volume.radius / shot.distance))
    closer = pose.copy()
    closer[:3, 3] = volume.point(direction, 0.5 * shot.distance)
    assert framing.seen_view(volume, closer, fov).framing == pytest.approx(2.0)
    assert not framing.seen_view(volume, closer, fov).inside
    inside = pose.copy()
    inside[:3, 3] = volume.point(direction, 0.1 * volume.radius)
    seen = framing.seen_view(volume, inside, fov)
    assert seen.inside and seen.distance == pytest.approx(0.1)


def test_seen_view_turns_with_the_world():
    # Turning the volume and the camera together changes nothing the camera sees.
    volume = PlacedVolume.of(CENTER, EXTENT, MATRICES["sheared"])
    pose = _affine(_rotation((0.2, 0.4, 0.6)), (20.0, -5.0, 3.0))
    turn = _affine(_rotation((-1.0, 0.5, 2.0)), (1.0, 2.0, 3.0))
    turned = PlacedVolume.of(CENTER, EXTENT, turn @ MATRICES["sheared"])
    before, after = framing.seen_view(volume, pose, 0.8), framing.seen_view(turned, turn @ pose, 0.8)
    assert after.direction == pytest.approx(before.direction)
    assert after.distance == pytest.approx(before.distance)
    assert after.off_centre == pytest.approx(before.off_centre)
    assert after.framing == pytest.approx(before.framing)


def _lump(shape=(30, 24, 40)) -> np.ndarray:
    """An off-centre ellipsoid of kept voxels in a larger grid."""
    g = np.indices(shape).astype(np.float64)
    return ((g[0] - 8) / 6) ** 2 + ((g[1] - 15) / 5) ** 2 + ((g[2] - 22) / 12) ** 2 <= 1.0


def test_kept_outline_holds_every_kept_cell_and_little_more():
    from scipy.spatial import Delaunay

    mask, spacing, origin = _lump(), (0.5, 1.0, 1.5), (2.0, -3.0, 1.0)
    outline = framing.kept_outline(mask, spacing, origin)
    assert len(outline) <= 400
    cells = (np.argwhere(mask)[:, None, :] + framing._CORNERS[None]).reshape(-1, 3) * spacing + origin
    assert np.all(Delaunay(outline).find_simplex(cells, tol=1e-9) >= 0)  # never inside a kept voxel
    low, high = cells.min(axis=0), cells.max(axis=0)
    assert np.allclose(outline.min(axis=0), low) and np.allclose(outline.max(axis=0), high)
    assert framing.kept_outline(np.zeros((4, 4, 4), bool), spacing) is None
    single = np.zeros((4, 4, 4), bool)
    single[1, 2, 3] = True
    assert np.allclose(framing.kept_outline(single, (1, 1, 1)).min(axis=0), (0.5, 1.5, 2.5))


@pytest.mark.parametrize("aspect", [16 / 9, 1.0, 0.5])
@pytest.mark.parametrize("name", sorted(MATRICES))
def test_a_fitted_shot_frames_the_outline_tight_from_its_own_view(name, aspect):
    mask = _lump()
    volume = PlacedVolume.of(np.array([14.5, 11.5, 19.5]), np.array([30.0, 24.0, 40.0]), MATRICES[name])
    outline = framing.kept_outline(mask, (1.0, 1.0, 1.0))
    fov = framing.field_of_view(50.0, 36.0, 24.0, "AUTO", aspect)
    fit = framing.Fit(outline, aspect, 0.05)
    for direction in ((0.0, 0.0, 1.0), (0.6, -0.48, 0.64), (-1.0, 0.0, 0.0)):
        shot = framing.camera_shot(volume, direction, fov, fit)
        axes = framing.rotation_matrix(shot.rotation)
        assert np.allclose(-axes[:, 2], -volume.direction(direction))  # the line of sight of the view scored
        to_camera = shot.location - volume.world_centre
        assert np.allclose(to_camera / np.linalg.norm(to_camera), volume.direction(direction))  # on its ray
        local = (volume.points(outline) - shot.location) @ axes
        depth = -local[:, 2]
        half = math.tan(0.5 * fov)
        tangents = np.array((half * aspect, half) if aspect >= 1 else (half, half / aspect))
        seen = local[:, :2] / depth[:, None] - 2.0 * tangents.max() * np.array(shot.shift)  # in the shifted frame
        assert np.all(depth > shot.clip_start) and np.all(depth < shot.clip_end)
        assert np.max(np.abs(seen) / tangents) == pytest.approx(1 / 1.05, rel=1e-6)  # touching the margin
        assert np.allclose(seen.max(axis=0) + seen.min(axis=0), 0.0, atol=1e-9)  # centred by the lens shift
        sphere = framing.camera_shot(volume, direction, fov)
        assert shot.distance < sphere.distance  # closer than the bounding sphere's framing
