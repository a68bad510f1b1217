# SPDX-License-Identifier: GPL-3.0-or-later
"""The numpy visibility sweep against closed forms, and its per-view summaries against the reference reduction."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core.backend import VolumeFields, summarize
from blender_viewsel.core.visibility import block_shape, sweep_geometry
from blender_viewsel.gpu.numpy_backend import NumpyBackend

AXIS_DIRECTIONS = [(axis, sign) for axis in range(3) for sign in (1, -1)]


def axis_direction(axis: int, sign: int) -> np.ndarray:
    d = np.zeros(3)
    d[axis] = sign
    return d


def visibility(opacity, direction, spacing=(1.0, 1.0, 1.0)) -> np.ndarray:
    backend = NumpyBackend(threads=1)
    backend.open(VolumeFields(np.asarray(opacity, dtype=np.float32), spacing))
    try:
        return backend.visibility(np.asarray(direction, dtype=np.float64))
    finally:
        backend.close()


def slices_from_front(shape, axis: int, sign: int) -> np.ndarray:
    """k[x, y, z]: how many slices voxel lies behind the front slice (the one nearest the camera)."""
    index = np.indices(shape)[axis]
    return (shape[axis] - 1 - index) if sign > 0 else index


# ----------------------------------------------------------------------------- closed forms, axis views


@pytest.mark.parametrize("axis,sign", AXIS_DIRECTIONS)
def test_empty_volume_is_fully_visible(axis, sign):
    v = visibility(np.zeros((5, 6, 7)), axis_direction(axis, sign))
    assert v.shape == (5, 6, 7) and v.dtype == np.float32
    np.testing.assert_array_equal(v, 1.0)


@pytest.mark.parametrize("axis,sign", AXIS_DIRECTIONS)
@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (1.0, 2.0, 0.5)])
def test_constant_slab_follows_beer_lambert(axis, sign, spacing):
    a = 0.2
    shape = (6, 7, 8)
    v = visibility(np.full(shape, a), axis_direction(axis, sign), spacing)
    k = slices_from_front(shape, axis, sign)
    expected = (1 - a) ** (k * spacing[axis] / min(spacing))
    np.testing.assert_allclose(v, expected, rtol=1e-5, atol=1e-6)
    front = k == 0
    np.testing.assert_array_equal(v[front], 1.0)


def test_anisotropic_spacing_uses_the_smallest_spacing_as_the_reference_length():
    # Along x the step is 1, along y 2, along z 0.5, the reference 0.5: a voxel one slice behind
    # the front sees (1 - a) ** (step / 0.5).
    a = 0.3
    spacing = (1.0, 2.0, 0.5)
    opacity = np.full((4, 4, 4), a)
    for axis, exponent in ((0, 2.0), (1, 4.0), (2, 1.0)):
        v = visibility(opacity, axis_direction(axis, 1), spacing)
        behind = [slice(None)] * 3
        behind[axis] = 2  # one slice behind the front (index 3)
        np.testing.assert_allclose(v[tuple(behind)], (1 - a) ** exponent, rtol=1e-5)


def oblique_interior(shape, axis, sign, offset) -> np.ndarray:
    """Voxels whose look-back footprint stays inside the grid all the way to the front slice.

    A voxel k slices behind the front reads, j slices in front of it, the cells
    c + j * floor(o) .. c + j * floor(o) + j of each other axis (the bilinear footprint grows by one per step).
    """
    k = slices_from_front(shape, axis, sign)
    grid = np.indices(shape)
    inside = np.ones(shape, dtype=bool)
    others = [a for a in range(3) if a != axis]
    for other, o in zip(others, offset, strict=True):
        c = grid[other]
        n = shape[other]
        for j in (1, k):  # linear in j: the ends suffice
            low = c + j * np.floor(o)
            high = low + (0 if o == np.floor(o) else j)
            inside &= (low >= 0) & (high <= n - 1)
    return inside & (k > 0)


@pytest.mark.parametrize(
    "direction,spacing",
    [
        ((1.0, 0.5, 0.0), (1.0, 1.0, 1.0)),
        ((-1.0, 0.5, 0.0), (1.0, 1.0, 1.0)),
        ((1.0, -0.5, 0.25), (1.0, 1.0, 1.0)),
        ((0.3, -0.2, -1.0), (1.0, 1.0, 1.0)),
        ((0.5, 1.0, 0.5), (1.0, 2.0, 0.5)),
        ((1.0, 0.5, 0.0), (1.0, 2.0, 0.5)),
    ],
)
def test_oblique_slab_interior_follows_path_length(direction, spacing):
    a = 0.15
    shape = (12, 14, 16)
    d = np.asarray(direction) / np.linalg.norm(direction)
    axis = int(np.argmax(np.abs(d) / np.asarray(spacing)))  # most parallel in index space
    sign = 1 if d[axis] > 0 else -1
    geometry = sweep_geometry(d, spacing)
    assert geometry.axis == axis and geometry.reverse == (sign > 0)
    v = visibility(np.full(shape, a), d, spacing)
    k = slices_from_front(shape, axis, sign)
    expected = (1 - a) ** (k / abs(d[axis]) * spacing[axis] / min(spacing))
    interior = oblique_interior(shape, axis, sign, geometry.offset)
    assert interior.sum() > 50  # the test must look at something
    np.testing.assert_allclose(v[interior], expected[interior], rtol=1e-5)
    np.testing.assert_array_equal(v[k == 0], 1.0)
    # Rays that leave through the side see less material than the slab's depth: never darker.
    assert np.all(v >= expected - 1e-6)


def test_oblique_rays_leaving_the_side_count_outside_as_visible():
    # Viewed from (+1, +1, 0)/sqrt2 the ray of voxel (x, y) toward the camera leaves through
    # the +y face after (ny - 1 - y) slices: voxel (0, ny-1) sees nothing in front of it.
    shape = (8, 8, 3)
    v = visibility(np.full(shape, 0.5), (1.0, 0.999, 0.0))
    assert v[0, 7, 1] > 0.99
    assert v[0, 0, 1] < 0.5**7 + 1e-3


# ----------------------------------------------------------------------------- opaque wall and direction sign


def wall(n=8, axis=0) -> np.ndarray:
    opacity = np.zeros((n, n, n), dtype=np.float32)
    index = [slice(None)] * 3
    index[axis] = n // 2
    opacity[tuple(index)] = 1.0
    return opacity


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_opaque_wall_hides_exactly_what_is_behind_it(axis):
    n = 8
    coordinate = np.indices((n, n, n))[axis]
    # Camera on the +axis side: the half with high indices is in front of the wall.
    v = visibility(wall(n, axis), axis_direction(axis, 1))
    np.testing.assert_array_equal(v[coordinate > n // 2], 1.0)
    np.testing.assert_array_equal(v[coordinate == n // 2], 1.0)  # the wall's own centres: nothing in front
    np.testing.assert_array_equal(v[coordinate < n // 2], 0.0)
    # Camera on the -axis side: the other half is hidden.
    v = visibility(wall(n, axis), axis_direction(axis, -1))
    np.testing.assert_array_equal(v[coordinate < n // 2], 1.0)
    np.testing.assert_array_equal(v[coordinate == n // 2], 1.0)
    np.testing.assert_array_equal(v[coordinate > n // 2], 0.0)


def test_wall_on_the_plus_x_side_hides_the_minus_x_half_only_from_plus_x():
    n = 8
    opacity = np.zeros((n, n, n), dtype=np.float32)
    opacity[n - 2] = 1.0  # near x = +side
    x = np.indices(opacity.shape)[0]
    from_plus = visibility(opacity, (1.0, 0.0, 0.0))
    from_minus = visibility(opacity, (-1.0, 0.0, 0.0))
    assert np.all(from_plus[x < n - 2] == 0.0)
    assert np.all(from_plus[x >= n - 2] == 1.0)
    assert np.all(from_minus[x <= n - 2] == 1.0)
    assert np.all(from_minus[x == n - 1] == 0.0)


@pytest.mark.parametrize("sign", [1, -1])
def test_views_along_the_wall_plane_are_unaffected_off_the_plane(sign):
    n = 8
    x = np.indices((n, n, n))[0]
    for axis in (1, 2):
        v = visibility(wall(n, 0), axis_direction(axis, sign))
        np.testing.assert_array_equal(v[x != n // 2], 1.0)
        k = slices_from_front((n, n, n), axis, sign)
        in_wall = x == n // 2
        np.testing.assert_array_equal(v[in_wall & (k == 0)], 1.0)
        np.testing.assert_array_equal(v[in_wall & (k > 0)], 0.0)


def test_oblique_view_through_a_wall_is_zero_behind_it():
    n = 10
    opacity = np.zeros((n, n, n), dtype=np.float32)
    opacity[n // 2] = 1.0
    v = visibility(opacity, (1.0, 0.4, -0.3))
    x = np.indices(opacity.shape)[0]
    assert np.all(v[x >= n // 2] == 1.0)
    assert v[2, 2, 7] == 0.0  # its ray crosses x = 5 at y ~ 3.2, z ~ 6.1: inside the wall


def test_visibility_is_in_unit_interval_and_never_grows_along_an_axis_ray():
    rng = np.random.default_rng(1)
    opacity = rng.random((9, 10, 11)).astype(np.float32) * 0.3
    for d in ((0.2, -0.9, 0.4), (-0.5, 0.5, 0.7)):
        v = visibility(opacity, d)
        assert np.all((v >= 0) & (v <= 1))
    for axis, sign in AXIS_DIRECTIONS:
        v = visibility(opacity, axis_direction(axis, sign))
        along, alpha = np.moveaxis(v, axis, 0), np.moveaxis(opacity, axis, 0)
        if sign > 0:  # front to back
            along, alpha = along[::-1], alpha[::-1]
        # Along one ray each voxel sees what the one in front of it sees, times that voxel's transmittance.
        np.testing.assert_allclose(along[1:], along[:-1] * (1 - alpha[:-1]), rtol=1e-5)
        assert np.all(np.diff(along, axis=0) <= 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mirrored_volume_seen_from_the_mirrored_direction(seed):
    """Flipping the grid along an axis and the view's component along it gives the flipped visibility."""
    rng = np.random.default_rng(seed)
    opacity = (rng.random((7, 9, 8)) * 0.5).astype(np.float32)
    spacing = (1.0, 1.5, 0.75)
    d = rng.normal(size=3)
    v = visibility(opacity, d, spacing)
    for axis in range(3):
        m = d.copy()
        m[axis] = -m[axis]
        flipped = visibility(np.flip(opacity, axis), m, spacing)
        np.testing.assert_allclose(flipped, np.flip(v, axis), atol=1e-5)


def test_transposed_volume_seen_from_the_swapped_direction():
    rng = np.random.default_rng(5)
    opacity = (rng.random((7, 9, 8)) * 0.5).astype(np.float32)
    spacing = (1.0, 1.5, 0.75)
    for d in ((0.9, 0.3, -0.2), (0.1, -0.4, 0.8), (-0.2, 1.0, 0.5)):
        v = visibility(opacity, d, spacing)
        swapped = visibility(opacity.transpose(1, 0, 2), (d[1], d[0], d[2]), (spacing[1], spacing[0], spacing[2]))
        np.testing.assert_allclose(swapped, v.transpose(1, 0, 2), atol=1e-5)


# ----------------------------------------------------------------------------- summaries


def random_fields(shape, kept_fraction, seed):
    rng = np.random.default_rng(seed)
    opacity = (rng.random(shape) * 0.4).astype(np.float32)
    inverse = (rng.random(shape) * 3 + 0.1).astype(np.float32)
    inverse[rng.random(shape) >= kept_fraction] = 0
    return opacity, inverse


DIRECTIONS = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, 0, -1), (0.3, -0.8, 0.5), (-0.7, 0.2, -0.6), (0.5, 0.5, 0.5)]


@pytest.mark.parametrize("block", [1, 2, 3])
@pytest.mark.parametrize("kept_fraction", [1.0, 0.6, 0.1, 0.02])
def test_summary_matches_the_reference_reduction(block, kept_fraction):
    shape = (11, 9, 13)  # not a multiple of 2 or 3: partial blocks at the ends
    opacity, inverse = random_fields(shape, kept_fraction, seed=int(kept_fraction * 100) + block)
    backend = NumpyBackend(threads=1)
    with backend:
        backend.open(VolumeFields(opacity, (1.0, 1.3, 0.8), inverse, block))
        for d in DIRECTIONS:
            got = backend.summary(np.asarray(d, dtype=np.float64))
            want = summarize(backend.visibility(np.asarray(d, dtype=np.float64)), inverse, block)
            assert got.atom_mass.shape == (int(np.prod(block_shape(shape, block))),)
            np.testing.assert_allclose(got.sigma, want.sigma, rtol=1e-5)
            assert abs(got.entropy - want.entropy) < 1e-5
            np.testing.assert_allclose(got.atom_mass, want.atom_mass, rtol=1e-5, atol=1e-6 * want.sigma)


def test_summary_with_mixed_dense_and_sparse_slices():
    # Some slices mostly kept (dense path), some barely (sparse path), some empty.
    shape = (10, 8, 8)
    opacity, inverse = random_fields(shape, 1.0, seed=7)
    rng = np.random.default_rng(8)
    for s in range(shape[0]):
        fraction = (0.9, 0.05, 0.0, 0.5, 0.29, 0.31)[s % 6]
        inverse[s][rng.random(shape[1:]) >= fraction] = 0
    backend = NumpyBackend(threads=2)
    with backend:
        for block in (1, 2, 3):
            backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, block))
            directions = [np.asarray(d, dtype=np.float64) for d in DIRECTIONS]
            for d, got in zip(directions, backend.summaries(directions), strict=True):
                want = summarize(backend.visibility(d), inverse, block)
                np.testing.assert_allclose(got.sigma, want.sigma, rtol=1e-5)
                assert abs(got.entropy - want.entropy) < 1e-5
                np.testing.assert_allclose(got.atom_mass, want.atom_mass, rtol=1e-5, atol=1e-6 * want.sigma)


def test_summaries_in_order_and_same_as_one_at_a_time():
    opacity, inverse = random_fields((8, 8, 8), 0.5, seed=3)
    directions = [np.asarray(d, dtype=np.float64) for d in DIRECTIONS]
    backend = NumpyBackend(threads=3)
    with backend:
        backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
        streamed = list(backend.summaries(directions))
        single = [backend.summary(d) for d in directions]
    assert [s.sigma for s in streamed] == [s.sigma for s in single]
    for a, b in zip(streamed, single, strict=True):
        np.testing.assert_array_equal(a.atom_mass, b.atom_mass)


def test_summary_entropy_of_a_fully_visible_uniform_volume_is_log2_of_the_kept_count():
    shape = (6, 6, 6)
    inverse = np.zeros(shape, dtype=np.float32)
    inverse[1:5, 1:5, 1:5] = 2.0
    backend = NumpyBackend(threads=1)
    with backend:
        backend.open(VolumeFields(np.zeros(shape, dtype=np.float32), (1, 1, 1), inverse, 1))
        s = backend.summary(np.array([0.0, 0.0, 1.0]))
    assert s.sigma == pytest.approx(64 * 2.0)
    assert s.entropy == pytest.approx(np.log2(64), abs=1e-6)


def test_closing_the_summaries_early_stops_the_remaining_views():
    """Esc in Blender closes the pipeline between views: the backend must not finish every view first."""
    import time

    from blender_viewsel.core.view_sphere import tessellate

    opacity = np.full((64, 64, 64), 0.05, dtype=np.float32)
    backend = NumpyBackend(threads=2)
    backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), np.ones_like(opacity), 4))
    directions = tessellate("octahedron", 3).directions  # 512 views
    stream = backend.summaries(directions)
    next(stream)
    start = time.perf_counter()
    stream.close()
    closing = time.perf_counter() - start
    one_view = time.perf_counter()
    backend.summary(directions[1])
    one_view = time.perf_counter() - one_view
    assert closing < 20 * one_view, (closing, one_view)


def test_a_downsampled_copy_attenuates_like_the_original():
    """Each voxel of a 4x coarser copy stands for four of the original's along a ray."""
    from blender_viewsel.core.visibility import rescaled_opacity

    a = np.full((4, 4, 4), 0.1, dtype=np.float32)
    np.testing.assert_allclose(rescaled_opacity(a, 1.0, 4.0), 1 - 0.9**4, rtol=1e-6)
    assert rescaled_opacity(a, 2.0, 2.0) is a
    assert np.all(rescaled_opacity(np.ones_like(a), 1.0, 3.0) == 1.0)
    assert np.all(rescaled_opacity(np.zeros_like(a), 1.0, 3.0) == 0.0)


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (1.0, 1.0, 5.0), (0.3, 2.0, 1.0)])
def test_look_back_moves_at_most_one_voxel(spacing):
    """The sweep axis is the most parallel in index space, so no ray skips a voxel of the slice it crosses."""
    from blender_viewsel.core.view_sphere import tessellate

    for d in tessellate("icosahedron", 2).directions:
        offset = sweep_geometry(d, spacing).offset
        assert max(abs(o) for o in offset) <= 1.0 + 1e-12


# ----------------------------------------------------------------------------- batched sweeps


def test_views_swept_together_match_each_swept_alone():
    """Views stacked in one sweep (one axis and side, shared step lengths) give each view's own summary."""
    from blender_viewsel.core.view_sphere import tessellate

    shape = (13, 11, 12)  # a row of 11 or 12 voxels: padded rows and partial blocks
    opacity, inverse = random_fields(shape, 0.7, seed=21)
    samples = np.flatnonzero(inverse.ravel())[::17]
    directions = tessellate("octahedron", 1).directions
    with NumpyBackend(threads=2) as backend:
        backend.open(VolumeFields(opacity, (1.0, 0.8, 1.2), inverse, 3, samples))
        order = backend.sweep_order(directions)
        assert sorted(order) == list(range(len(directions)))
        together = dict(zip(order, backend.summaries(directions[order]), strict=True))
        for view, direction in enumerate(directions):
            alone = backend.summary(direction)
            assert together[view].sigma == pytest.approx(alone.sigma, rel=1e-6)
            assert together[view].entropy == pytest.approx(alone.entropy, abs=1e-6)
            np.testing.assert_allclose(together[view].atom_mass, alone.atom_mass, rtol=1e-6, atol=1e-9)
            np.testing.assert_array_equal(together[view].sample_mass, alone.sample_mass)
            want = summarize(backend.visibility(direction), inverse, 3)
            np.testing.assert_allclose(together[view].atom_mass, want.atom_mass, rtol=1e-5, atol=1e-6 * want.sigma)


def test_sweep_order_puts_views_of_one_axis_side_and_step_side_by_side():
    from blender_viewsel.core.view_sphere import tessellate
    from blender_viewsel.gpu.numpy_backend import _batches, _View

    directions = tessellate("octahedron", 2).directions
    backend = NumpyBackend()
    backend.open(VolumeFields(np.zeros((8, 8, 8), dtype=np.float32)))
    views = [_View.of(d, (1.0, 1.0, 1.0)) for d in directions[backend.sweep_order(directions)]]
    keys = [v.key for v in views]
    assert keys == sorted(keys)
    batches = _batches(views, lambda axis: 10 * 10)
    assert sum(len(b) for b in batches) == len(views)
    assert all(len({(v.axis, v.reverse) for v in b}) == 1 and len(b) <= 8 for b in batches)
    # The octahedral sphere's views come in orbits of 4 or 8 that share a step length: few batches.
    assert len(batches) <= 26
    # Large slices: fewer views per batch.
    assert max(len(b) for b in _batches(views, lambda axis: 256 * 258)) == 2


def test_behind_nearly_opaque_matter_visibility_is_zero_not_subnormal():
    """Visibility too small to matter is flushed to 0: float32 subnormals would slow every later step 50-fold."""
    a = 0.9
    opacity = np.full((6, 7, 90), a, dtype=np.float32)
    v = visibility(opacity, (0.0, 0.0, 1.0))
    assert not np.any((v > 0) & (v < np.finfo(np.float32).tiny))
    assert np.any(v == 0)
    k = slices_from_front(opacity.shape, 2, 1)
    visible = v > 1e-20
    np.testing.assert_allclose(v[visible], (1 - a) ** k[visible], rtol=1e-4)
    assert np.all(v[~visible] <= 2e-20)


def test_layouts_beyond_the_cache_are_dropped_and_rebuilt_alike(monkeypatch):
    from blender_viewsel.gpu import numpy_backend

    opacity, inverse = random_fields((9, 10, 11), 0.8, seed=22)
    directions = [np.array(d, dtype=np.float64) for d in DIRECTIONS]
    with NumpyBackend(threads=1) as backend:
        backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
        kept = [backend.summary(d) for d in directions]
        assert len(backend._layouts) == 3
        monkeypatch.setattr(numpy_backend, "LAYOUT_CACHE_BYTES", 1)
        backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
        dropped = [backend.summary(d) for d in directions]
        assert len(backend._layouts) == 1
    for a, b in zip(kept, dropped, strict=True):
        assert a.sigma == b.sigma and a.u_log_u == b.u_log_u
        np.testing.assert_array_equal(a.atom_mass, b.atom_mass)


@pytest.mark.parametrize("threads", [1, 2])
def test_a_lone_view_with_its_transmittance_computed_ahead_is_the_same(threads):
    opacity, inverse = random_fields((40, 9, 10), 0.8, seed=23)  # 40 slices: more than two runs ahead
    reference = NumpyBackend(threads=1)
    reference.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
    with NumpyBackend(threads=threads) as backend:
        backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2))
        for d in ((1.0, 0.2, -0.1), (-1.0, 0.3, 0.3)):
            got, want = backend.summary(np.array(d)), reference.summary(np.array(d))
            assert got.sigma == want.sigma and got.u_log_u == want.u_log_u
            np.testing.assert_array_equal(backend.visibility(np.array(d)), reference.visibility(np.array(d)))


def test_block_sums_match_a_padded_reshape():
    from blender_viewsel.core.visibility import block_sums

    rng = np.random.default_rng(24)
    values = rng.random((7, 10, 5)) > 0.4
    for block in (1, 2, 3, 4, 8):
        g = block_shape(values.shape, block)
        padded = np.zeros(tuple(n * block for n in g), dtype=np.int64)
        padded[:7, :10, :5] = values
        want = padded.reshape(g[0], block, g[1], block, g[2], block).sum(axis=(1, 3, 5))
        np.testing.assert_array_equal(block_sums(values, block), want)
