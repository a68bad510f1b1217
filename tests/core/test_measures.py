# SPDX-License-Identifier: GPL-3.0-or-later
"""Entropy, JS distance, likelihood and instability against their definitions (Bordoloi & Shen 2005)."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core import measures
from blender_viewsel.core.progress import run


def brute_entropy(p: np.ndarray) -> float:
    p = np.asarray(p, dtype=np.float64)
    nz = p[p > 0]
    return float(-(nz * np.log2(nz)).sum())


def brute_js(p: np.ndarray) -> np.ndarray:
    """2 H((p_i + p_j) / 2) - H(p_i) - H(p_j), float64, pair by pair."""
    views = len(p)
    out = np.zeros((views, views))
    h = [brute_entropy(row) for row in p]
    for i in range(views):
        for j in range(views):
            out[i, j] = 2 * brute_entropy((p[i] + p[j]) / 2) - h[i] - h[j]
    return out


def random_rows(views, atoms, seed, zeros=0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.random((views, atoms)) ** 3
    p[rng.random((views, atoms)) < zeros] = 0
    p[:, 0] += 1e-3  # no empty row
    return p / p.sum(axis=1, keepdims=True)


# ----------------------------------------------------------------------------- entropy


@pytest.mark.parametrize("n", [1, 2, 7, 64, 1000])
def test_entropy_of_uniform_is_log2_n(n):
    h = measures.entropies(np.full((1, n), 1.0 / n))
    assert h[0] == pytest.approx(np.log2(n), abs=1e-9)


def test_entropy_of_any_non_uniform_row_is_lower():
    rng = np.random.default_rng(0)
    n = 50
    p = rng.random((200, n))
    p /= p.sum(axis=1, keepdims=True)
    h = measures.entropies(p)
    assert np.all(h < np.log2(n))
    assert np.all(h > 0)


def test_entropy_ignores_zeros_and_matches_brute_force():
    p = random_rows(20, 300, seed=1, zeros=0.5)
    np.testing.assert_allclose(measures.entropies(p), [brute_entropy(r) for r in p], atol=1e-9)
    # A point mass has no uncertainty; padding it with zeros changes nothing.
    assert measures.entropies(np.array([[0.0, 1.0, 0.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(
        measures.entropies(np.array([[0.25, 0.75]])), measures.entropies(np.array([[0.25, 0, 0, 0.75, 0]]))
    )


# ----------------------------------------------------------------------------- JS


def test_js_matches_brute_force_float64():
    p = random_rows(12, 500, seed=2, zeros=0.3)
    js = measures.js_matrix(p, threads=2)
    np.testing.assert_allclose(js, brute_js(p), atol=1e-6)


def test_js_of_float32_rows_matches_brute_force():
    """The pipeline stores per-view masses as float32: the JS of those rows must still be float64-accurate."""
    rng = np.random.default_rng(12)
    base = rng.random(1000) ** 2
    p = np.stack([base * (1 + 0.3 * rng.random(1000)) for _ in range(6)])
    p32 = (p / p.sum(axis=1, keepdims=True)).astype(np.float32)
    want = brute_js(p32.astype(np.float64))
    np.testing.assert_allclose(measures.js_matrix(p32), want, atol=1e-6)


def test_entropy_of_float32_rows_is_float64_accurate():
    rng = np.random.default_rng(13)
    p = rng.random((4, 5000))
    p32 = (p / p.sum(axis=1, keepdims=True)).astype(np.float32)
    np.testing.assert_allclose(measures.entropies(p32), [brute_entropy(r) for r in p32], atol=1e-6)


def test_js_matches_brute_force_across_atom_chunks():
    # More atoms than one chunk: the thread pool's partial sums must add up.
    atoms = (1 << 14) + 1234
    p = random_rows(5, atoms, seed=3, zeros=0.2)
    # float32 sums within a chunk: a few 1e-6 bits, far below any threshold the measures use.
    np.testing.assert_allclose(measures.js_matrix(p, threads=2), brute_js(p), atol=5e-6)
    np.testing.assert_allclose(measures.js_matrix(p, threads=1), measures.js_matrix(p, threads=3), atol=1e-12)


def test_js_is_symmetric_bounded_and_zero_on_the_diagonal():
    p = random_rows(15, 200, seed=4, zeros=0.6)
    js = measures.js_matrix(p)
    np.testing.assert_array_equal(js, js.T)
    np.testing.assert_array_equal(np.diag(js), 0.0)
    assert np.all(js >= 0) and np.all(js <= 2)


def test_js_of_identical_rows_is_zero():
    p = random_rows(1, 100, seed=5)
    js = measures.js_matrix(np.repeat(p, 4, axis=0))
    np.testing.assert_allclose(js, 0.0, atol=1e-6)
    np.testing.assert_array_equal(np.diag(js), 0.0)


def test_js_of_disjoint_supports_is_two_bits():
    p = np.array([[0.5, 0.5, 0.0, 0.0], [0.0, 0.0, 0.5, 0.5], [0.0, 0.0, 0.0, 1.0], [0.1, 0.2, 0.3, 0.4]])
    js = measures.js_matrix(p)
    assert js[0, 1] == pytest.approx(2.0, abs=1e-6)
    assert js[0, 2] == pytest.approx(2.0, abs=1e-6)
    # Overlapping supports: strictly less than 2.
    assert js[1, 2] < 2.0 - 1e-3
    assert js[0, 3] < 2.0 - 1e-3
    np.testing.assert_allclose(js, brute_js(p), atol=1e-6)


def test_js_grows_as_distributions_separate():
    base = np.array([0.5, 0.5, 0.0])
    values = []
    for t in (0.0, 0.2, 0.5, 0.8, 1.0):
        other = (1 - t) * base + t * np.array([0.0, 0.0, 1.0])
        values.append(measures.js_matrix(np.stack([base, other]))[0, 1])
    assert np.all(np.diff(values) > 0)
    assert values[0] == pytest.approx(0.0, abs=1e-6)
    assert values[-1] == pytest.approx(2.0, abs=1e-6)


# ----------------------------------------------------------------------------- atom probabilities


def test_atom_probabilities_rows_sum_to_one_and_drop_only_never_visible_atoms():
    masses = np.array(
        [
            [3.0, 0.0, 1.0, 0.0, 1e-6, 0.0],
            [0.0, 0.0, 2.0, 5.0, 0.0, 0.0],
            [1.0, 0.0, 1.0, 1.0, 0.0, 0.0],
        ]
    )
    p = measures.atom_probabilities(masses)
    assert p.shape == (3, 4)  # atoms 1 and 5 are never visible; atom 4 is faint but seen once
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(p[0], np.array([3.0, 1.0, 0.0, 1e-6]) / (4.0 + 1e-6))
    np.testing.assert_allclose(p[1], np.array([0.0, 2.0, 5.0, 0.0]) / 7.0)


def test_atom_probabilities_keep_everything_seen_at_all():
    rng = np.random.default_rng(6)
    masses = rng.random((8, 40))
    masses[:, [3, 17]] = 0
    p = measures.atom_probabilities(masses)
    assert p.shape == (8, 38)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    # Dropping the never-visible atoms changes no JS value.
    np.testing.assert_allclose(
        measures.js_matrix(p), measures.js_matrix(masses / masses.sum(axis=1, keepdims=True)), atol=1e-6
    )


# ----------------------------------------------------------------------------- likelihood, instability


def test_likelihood_counts_the_view_itself():
    js = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 0.05], [1.0, 0.05, 0.0]])
    lik = measures.likelihood(js, 0.1)
    np.testing.assert_allclose(lik, [1 / 3, 2 / 3, 2 / 3])
    # A threshold below every distance: each view is only like itself.
    np.testing.assert_allclose(measures.likelihood(js, 0.01), [1 / 3] * 3)
    np.testing.assert_allclose(measures.likelihood(js, 5.0), [1.0] * 3)


def test_likelihood_is_the_fraction_below_the_threshold():
    p = random_rows(20, 100, seed=7)
    js = measures.js_matrix(p)
    threshold = float(np.median(js))
    want = np.array([(row < threshold).sum() / len(row) for row in js])
    np.testing.assert_allclose(measures.likelihood(js, threshold), want)


def test_instability_is_the_largest_distance_to_a_neighbour():
    js = np.array(
        [
            [0.0, 0.1, 0.9, 0.3],
            [0.1, 0.0, 0.2, 1.5],
            [0.9, 0.2, 0.0, 0.4],
            [0.3, 1.5, 0.4, 0.0],
        ]
    )
    neighbours = [np.array([1, 3]), np.array([0, 2]), np.array([1]), np.array([], dtype=np.int64)]
    out = measures.instability(js, neighbours)
    np.testing.assert_allclose(out[:3], [0.3, 0.2, 0.2])  # not 0.9 or 1.5: those are not neighbours
    assert np.isnan(out[3])


def test_instability_is_nan_without_any_neighbours():
    js = np.zeros((3, 3))
    out = measures.instability(js, [np.array([], dtype=np.int64)] * 3)
    assert np.all(np.isnan(out))


def test_auto_threshold_is_a_quantile_of_distinct_pairs():
    js = np.array([[0.0, 0.1, 0.2, 0.3], [0.1, 0.0, 0.4, 0.5], [0.2, 0.4, 0.0, 0.6], [0.3, 0.5, 0.6, 0.0]])
    assert measures.auto_threshold(js, 0.0) == pytest.approx(0.1)
    assert measures.auto_threshold(js, 1.0) == pytest.approx(0.6)
    assert measures.auto_threshold(js, 0.5) == pytest.approx(0.35)  # the diagonal zeros do not count
    assert measures.auto_threshold(np.zeros((1, 1))) == 0.0


def test_js_with_views_that_see_nothing_of_whole_chunks_matches_brute_force():
    """A view with no mass in a chunk of atoms sits out that chunk's pair loop: the JS must not change."""
    rng = np.random.default_rng(14)
    atoms = 5000  # several chunks
    p = rng.random((9, atoms)) ** 2
    for view in range(9):  # each view sees a different stretch of the atoms only
        start = rng.integers(0, atoms - 1500)
        p[view, :start] = 0.0
        p[view, start + 1500 :] = 0.0
    p[3, :] = 0.0
    p[3, 10] = 1.0  # one atom only
    p /= p.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(measures.js_matrix(p), brute_js(p), atol=5e-6)


def test_corrected_block_js_estimates_its_error_from_the_spread_of_its_groups():
    """Four groups whose losses agree give a small error; groups that disagree, a larger one."""
    rng = np.random.default_rng(15)
    views, blocks, per_block = 6, 400, 8
    voxels = rng.random((views, blocks * per_block)) ** 3
    voxels /= voxels.sum(axis=1, keepdims=True)
    merged = voxels.reshape(views, blocks, per_block).sum(axis=2)
    sampled = np.arange(0, blocks, 5)  # 80 sampled blocks, 20 per group
    block_groups = np.repeat(np.arange(4), 20).astype(np.int8)
    sample_voxels = voxels.reshape(views, blocks, per_block)[:, sampled].reshape(views, -1)
    voxel_groups = np.repeat(block_groups, per_block)
    estimate, error = run(
        measures.corrected_block_js(merged, sample_voxels, merged[:, sampled], voxel_groups, block_groups)
    )
    exact = measures.js_matrix(voxels)
    blocks_only = measures.js_matrix(merged)
    assert np.abs(estimate - exact).max() < np.abs(blocks_only - exact).max() / 3
    assert 0 < error < 0.1 * np.abs(blocks_only - exact).max()
    assert np.abs(estimate - exact).max() <= 4 * error
