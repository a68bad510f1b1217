# SPDX-License-Identifier: GPL-3.0-or-later
"""Perspective visibility (a camera at a finite distance) in the numpy backend: closed forms, the limit of a far
camera, the tooth's ranking at 2.4 radii, and the evaluation's --projection perspective."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import read_volume
from blender_viewsel.core.pipeline import evaluate, run
from blender_viewsel.core.preparation import volume_radius
from blender_viewsel.core.settings import DEFAULT_CAMERA_DISTANCE, ExploreOptions, Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.visibility import Eye, perspective_geometry, sweep_geometry
from blender_viewsel.core.volume import VolumeData, downsample
from blender_viewsel.gpu.numpy_backend import NumpyBackend

TOOTH_TF = parse_transfer_function("0.4:0,0.6:0.6,1:0.9")


def opened(opacity, spacing=(1.0, 1.0, 1.0), inverse=None) -> NumpyBackend:
    backend = NumpyBackend(threads=1)
    backend.open(VolumeFields(np.asarray(opacity, dtype=np.float32), spacing, inverse))
    return backend


def centre_index(shape) -> np.ndarray:
    return (np.asarray(shape, dtype=np.float64) - 1) / 2


@pytest.fixture(scope="module")
def tooth():
    return downsample(read_volume("data/tooth.nrrd"), 48)


def test_an_empty_volume_is_seen_whole():
    v = opened(np.zeros((6, 7, 8))).visibility(Eye((0.2, -0.3, 0.9), 12.0))
    np.testing.assert_array_equal(v, 1.0)


def test_a_constant_slab_seen_from_on_axis_follows_each_rays_path_length():
    """Camera on the +z axis: the voxel k slices behind the front sees (1 - a)^(k * L) with L the ray's step per slice
    (longer off the axis), wherever its look-back stays inside the slab."""
    a, shape = 0.1, (21, 21, 8)
    eye_distance = 20.0
    v = opened(np.full(shape, a)).visibility(Eye((0.0, 0.0, 1.0), eye_distance))
    index = np.indices(shape).astype(np.float64)
    eye = centre_index(shape) + np.array([0.0, 0.0, eye_distance])
    to_eye = eye[:, None, None, None] - index
    step = np.linalg.norm(to_eye, axis=0) / np.abs(to_eye[2])  # path length per slice along z
    behind = shape[2] - 1 - index[2]
    expected = (1 - a) ** (behind * step)
    middle = (slice(6, 15), slice(6, 15), slice(None))  # footprints inside the slab
    np.testing.assert_allclose(v[middle], expected[middle], rtol=2e-3)
    np.testing.assert_array_equal(v[:, :, -1], 1.0)  # the front slice


def test_the_shadow_of_an_opaque_square_widens_with_depth_toward_a_near_camera():
    shape = (31, 31, 12)
    opacity = np.zeros(shape)
    opacity[12:19, 12:19, 11] = 1.0  # a 7 x 7 opaque square in the front slice (camera on +z)
    near = opened(opacity).visibility(Eye((0.0, 0.0, 1.0), 12.0))
    far = opened(opacity).visibility(np.array([0.0, 0.0, 1.0]))
    # Straight behind the square: hidden from both.
    assert near[15, 15, 0] == 0.0 and far[15, 15, 0] == 0.0
    # Beside its orthographic shadow at the back: hidden from the near camera only (its rays fan out).
    assert far[19, 15, 0] == 1.0 and near[19, 15, 0] < 0.02
    # The shadow grows with the depth behind the square.
    widths = [(near[:, 15, k] < 0.5).sum() for k in (10, 5, 0)]
    assert widths[0] < widths[1] < widths[2]


def test_a_far_camera_sees_what_the_orthographic_view_sees():
    rng = np.random.default_rng(3)
    opacity = rng.random((14, 11, 17)) ** 4
    backend = opened(opacity, (1.0, 1.4, 0.8))
    for direction in [(0.3, 0.5, 0.8), (-0.9, 0.1, 0.3), (0.0, 0.0, -1.0)]:
        d = np.asarray(direction) / np.linalg.norm(direction)
        orthographic = backend.visibility(d)
        near = np.abs(backend.visibility(Eye(tuple(d), 1e2)) - orthographic).max()
        far = np.abs(backend.visibility(Eye(tuple(d), 1e5)) - orthographic).max()
        assert far < 1e-3 and far < 0.05 * near


def test_a_far_camera_sweeps_along_the_orthographic_axis():
    for direction in [(0.3, 0.5, 0.8), (0.57735, 0.57735, 0.57735), (-1.0, 1.0, 0.0)]:
        geometry = perspective_geometry(Eye(direction, 1e4), (9, 9, 9), (1.0, 1.0, 1.0))
        assert geometry.axis == sweep_geometry(direction, (1.0, 1.0, 1.0)).axis


def test_a_camera_inside_the_box_is_refused():
    with pytest.raises(ViewselError, match="inside the volume's box"):
        perspective_geometry(Eye((1.0, 0.2, 0.0), 3.0), (10, 10, 10), (1.0, 1.0, 1.0))
    backend = opened(np.zeros((10, 10, 10)))
    with pytest.raises(ViewselError, match="move it out of the volume"):
        backend.visibility(Eye((0.0, 0.0, 1.0), 4.0))


def test_a_camera_beyond_only_a_less_parallel_face_sweeps_across_that_one():
    """A long box: the camera is past its side (y) but level with its length (x), the axis most parallel."""
    shape = (40, 4, 4)
    eye = Eye((0.9, 0.436, 0.0), 15.0)  # x = 13.5 inside the 20 half-length, y = 6.5 past the 2 half-width
    geometry = perspective_geometry(eye, shape, (1.0, 1.0, 1.0))
    assert geometry.axis == 1 and geometry.reverse
    v = opened(np.full(shape, 0.2)).visibility(eye)
    np.testing.assert_array_equal(v[:, -1, :], 1.0)
    assert np.all((v >= 0) & (v <= 1)) and v[:, 0, :].max() < 1.0


def test_summaries_of_mixed_views_match_each_alone():
    rng = np.random.default_rng(5)
    opacity = (rng.random((10, 12, 9)) ** 3).astype(np.float32)
    inverse = (rng.random(opacity.shape) * (opacity > 0.02)).astype(np.float32)
    backend = NumpyBackend()
    backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
    views = [np.array([0.0, 0.6, 0.8]), Eye((0.0, 0.6, 0.8), 30.0), np.array([0.0, 0.8, 0.6]), Eye((1, 0, 0), 25.0)]
    together = list(backend.summaries(views))
    for view, summary in zip(views, together, strict=True):
        alone = backend.summary(view)
        assert summary.entropy == pytest.approx(alone.entropy, abs=1e-9)
        np.testing.assert_allclose(summary.atom_mass, alone.atom_mass, rtol=1e-6)
    order = backend.sweep_order(views)
    assert sorted(order.tolist()) == [0, 1, 2, 3]


def test_perspective_entropies_converge_to_orthographic_as_the_camera_backs_away(tooth):
    """As 1/R: the rays' spread over the volume is its radius over the distance. At 1000 radii the tooth's 128 views
    (at 48^3) are within 4e-4 bits of orthographic at the median and 1.1e-3 at most; at 10^4 radii within 1.2e-4."""
    sphere = parse_sphere("octahedron:2")
    orthographic = _entropies(tooth, sphere, ExploreOptions())
    gaps = np.array([np.abs(_entropies(tooth, sphere, ExploreOptions(projection="perspective", distance=r))
                            - orthographic) for r in (100.0, 1000.0, 1e4)])  # fmt: skip
    assert np.median(gaps[1]) < 1e-3 and gaps[1].max() < 1.5e-3 and gaps[2].max() < 1.5e-4
    rates = gaps.max(axis=1)[:-1] / gaps.max(axis=1)[1:]
    np.testing.assert_allclose(rates, 10.0, rtol=0.2)  # ten times closer per decade of distance


def test_at_2_4_radii_the_tooths_ranking_changes(tooth):
    """Near cameras rank the views otherwise than parallel rays (the figures at full size are in the README)."""
    from scipy.stats import spearmanr

    sphere = parse_sphere("octahedron:2")
    orthographic = _entropies(tooth, sphere, ExploreOptions())
    near = _entropies(tooth, sphere, ExploreOptions(projection="perspective", distance=2.4))
    rho = spearmanr(orthographic, near).statistic
    assert 0.8 < rho < 0.995
    assert np.abs(near - orthographic).max() > 0.05


def test_a_perspective_evaluation_records_its_projection_and_distance(tooth):
    result = _evaluate(tooth, parse_sphere("octahedron:1"), ExploreOptions(projection="perspective"))
    assert result.settings["projection"] == "perspective"
    assert result.settings["distance"] == pytest.approx(DEFAULT_CAMERA_DISTANCE)
    assert DEFAULT_CAMERA_DISTANCE == pytest.approx(5.2904, abs=1e-4)
    plain = _evaluate(tooth, parse_sphere("octahedron:1"), ExploreOptions())
    assert "projection" not in plain.settings and "distance" not in plain.settings


def test_each_view_is_scored_from_where_the_camera_stands(tooth):
    """The evaluation's view j is the Eye at distance R radii toward direction j."""
    sphere = parse_sphere("octahedron:1")
    result = _evaluate(tooth, sphere, ExploreOptions(projection="perspective", distance=3.0))
    from blender_viewsel.core.preparation import prepare_fields

    opacity, inverse = prepare_fields(tooth, TOOTH_TF, Settings())
    backend = NumpyBackend()
    backend.open(VolumeFields(opacity, tooth.spacing, inverse, max(tooth.shape)))
    for j in (0, 7, 19):
        eye = Eye(tuple(sphere.directions[j]), 3.0 * volume_radius(tooth))
        assert backend.summary(eye).entropy == pytest.approx(result.views[j].entropy, abs=1e-4)


def test_a_distance_inside_the_bounding_sphere_is_refused(tooth):
    with pytest.raises(ViewselError, match="--distance must be > 1"):
        _evaluate(tooth, parse_sphere("octahedron:1"), ExploreOptions(projection="perspective", distance=0.9))
    with pytest.raises(ViewselError, match="--distance is for the perspective projection"):
        _evaluate(tooth, parse_sphere("octahedron:1"), ExploreOptions(distance=3.0))


def _entropies(volume: VolumeData, sphere, explore) -> np.ndarray:
    return np.array([v.entropy for v in _evaluate(volume, sphere, explore).views])


def _evaluate(volume: VolumeData, sphere, explore):
    return run(evaluate(volume, TOOTH_TF, sphere, NumpyBackend(), Settings(atom_budget=4096), explore=explore))
