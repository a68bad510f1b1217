# SPDX-License-Identifier: GPL-3.0-or-later
"""The evaluation pipeline end to end on small synthetic volumes, with the numpy backend."""

from __future__ import annotations

import json
import re
import tracemalloc

import numpy as np
import pytest

from blender_viewsel.core import atoms, pipeline, preparation, settings
from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.pipeline import Progress, evaluate, run
from blender_viewsel.core.settings import Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import from_directions, parse_sphere
from blender_viewsel.core.volume import VolumeData, downsample
from blender_viewsel.gpu.numpy_backend import NumpyBackend

RAMP = parse_transfer_function("ramp")


def grid(n):
    return np.meshgrid(*[np.arange(n, dtype=np.float64)] * 3, indexing="ij")


def lopsided(n=24) -> np.ndarray:
    """A soft ball with a dense lump off to one side: views differ."""
    x, y, z = grid(n)
    c = (n - 1) / 2
    data = np.exp(-((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2) / (n * n / 16))
    data += 1.5 * ((x - 0.7 * n) ** 2 + (y - 0.3 * n) ** 2 + (z - 0.6 * n) ** 2 < (n / 6) ** 2)
    return data.astype(np.float32)


def score(data, sphere="octahedron:1", tf=RAMP, importance=None, spacing=(1.0, 1.0, 1.0), **settings):
    volume = VolumeData(np.asarray(data, dtype=np.float32), spacing=spacing, source="synthetic.npy")
    sphere = parse_sphere(sphere) if isinstance(sphere, str) else sphere
    settings.setdefault("partitions", 3)
    return run(evaluate(volume, tf, sphere, NumpyBackend(threads=2), Settings(**settings), importance))


@pytest.fixture(scope="module")
def lopsided_result():
    return score(lopsided())


def test_result_shape(lopsided_result):
    r = lopsided_result
    assert len(r.views) == 32
    assert r.shape == [24, 24, 24]
    assert r.backend == "numpy"
    assert r.scored_shape is None
    assert len(r.representatives) == 3 and len(set(r.representatives)) == 3
    entropy = np.array([v.entropy for v in r.views])
    assert r.best == int(np.argmax(entropy))
    assert r.best in r.representatives
    assert r.representatives[0] == r.best
    directions = np.array([v.direction for v in r.views])
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(directions, parse_sphere("octahedron:1").directions)
    assert sorted({v.partition for v in r.views}) == [0, 1, 2]
    assert all(0 < v.likelihood <= 1 for v in r.views)  # each view is within any positive threshold of itself
    assert all(v.instability is not None and 0 <= v.instability <= 2 for v in r.views)
    # Entropies differ between views (the lump is off-centre), and are at most log2 of the kept voxels.
    assert entropy.max() - entropy.min() > 1e-3
    assert entropy.max() <= np.log2(24**3)
    assert r.settings["views"] == 32 and r.settings["sphere"] == "octahedron:1"
    assert r.settings["atom_block"] == 1


def test_the_steps_called_one_by_one_give_the_result_of_evaluate(lopsided_result):
    """The skeleton is pure steps: prepare, sweep, JS matrix, measures, Result; a prepared volume scores again."""
    volume = VolumeData(lopsided(), source="synthetic.npy")
    sphere, settings, backend = parse_sphere("octahedron:1"), Settings(partitions=3), NumpyBackend(threads=2)
    prepared = run(preparation.prepare(preparation.SingleVolume(volume, RAMP, settings, backend), sphere, backend))
    with backend:
        scores = run(pipeline.sweep_views(backend, prepared, sphere))
        js = run(pipeline.view_distances(backend, scores))
    found, section = run(pipeline.measured_views(prepared, sphere, scores, js, {}))
    result = pipeline.assemble_result(prepared, sphere, pipeline.Outcome(scores, found, section, backend.name), {})
    assert result.to_json(timings=False) == lopsided_result.to_json(timings=False)
    (step,) = prepared.volumes()
    with backend:
        backend.open(step.fields)
        assert backend.summary(sphere.directions[5]).entropy == lopsided_result.views[5].entropy


def test_progress_is_reported_and_ends_at_the_result():
    volume = VolumeData(lopsided(16))
    steps = []
    generator = evaluate(volume, RAMP, parse_sphere("octahedron:0"), NumpyBackend(threads=1), Settings(partitions=2))
    while True:
        try:
            steps.append(next(generator))
        except StopIteration as stop:
            result = stop.value
            break
    assert all(isinstance(s, Progress) for s in steps)
    fractions = [s.fraction for s in steps]
    assert fractions == sorted(fractions) and 0 <= fractions[0] and fractions[-1] < 1
    assert sum("view" in s.message for s in steps) >= 8
    assert len(result.views) == 8


def test_deterministic_json(lopsided_result):
    again = score(lopsided())
    assert again.to_json(timings=False) == lopsided_result.to_json(timings=False)
    data = json.loads(again.to_json(timings=False))
    assert data["timings"] is None
    assert data["schema"] == "blender_viewsel.result/2"


def test_constant_volume():
    with pytest.raises(ViewselError, match="constant") as info:
        score(np.full((12, 12, 12), 3.0), tf=parse_transfer_function("opaque"))
    assert "synthetic.npy" in str(info.value)
    with pytest.raises(ViewselError, match="constant"):
        score(np.full((12, 12, 12), 3.0))


def test_transfer_function_that_shows_nothing():
    with pytest.raises(ViewselError, match="nothing to score") as info:
        score(lopsided(16), tf=parse_transfer_function("0:0,1:0"))
    assert "synthetic.npy" in str(info.value)


def test_more_regions_than_views():
    with pytest.raises(ViewselError, match="more than the 8 views"):
        score(lopsided(12), sphere="octahedron:0", partitions=9)


def direct_entropies(data, directions, inverse):
    backend = NumpyBackend(threads=1)
    backend.open(VolumeFields(RAMP.opacity(data)))
    out = []
    for d in directions:
        u = backend.visibility(d).astype(np.float64) * inverse
        q = u[u > 0] / u.sum()
        out.append(float(-(q * np.log2(q)).sum()))
    return np.array(out)


def test_importance_replace_with_ones_is_the_entropy_of_visibility():
    data = lopsided(16)
    ones = VolumeData(np.ones_like(data), source="ones.npy")
    r = score(data, sphere="octahedron:0", importance=ones, importance_mode="replace")
    kept = (RAMP.opacity(data) >= 1e-3).astype(np.float64)
    directions = parse_sphere("octahedron:0").directions
    want = direct_entropies(data, directions, kept)
    np.testing.assert_allclose([v.entropy for v in r.views], want, atol=1e-5)
    assert r.settings["importance"] == "ones.npy"


def test_importance_changes_the_entropies():
    data = lopsided(16)
    x = grid(16)[0]
    importance = VolumeData((1.0 + 4.0 * (x > 8)).astype(np.float32), source="imp.npy")
    plain = np.array([v.entropy for v in score(data, sphere="octahedron:0").views])
    for mode in ("multiply", "replace"):
        weighted = np.array([v.entropy for v in score(data, "octahedron:0", importance=importance,
                                                      importance_mode=mode).views])  # fmt: skip
        assert np.abs(weighted - plain).max() > 1e-3, mode
    with pytest.raises(ViewselError, match="importance-mode"):
        score(data, sphere="octahedron:0", importance=importance, importance_mode="add")


def test_multiply_by_a_constant_importance_changes_nothing():
    data = lopsided(16)
    three = VolumeData(np.full(data.shape, 3.0, dtype=np.float32))
    plain = [v.entropy for v in score(data, sphere="octahedron:0").views]
    scaled = [v.entropy for v in score(data, "octahedron:0", importance=three).views]
    np.testing.assert_allclose(scaled, plain, atol=1e-5)


def test_downsampling_records_scored_shape_and_a_note():
    r = score(lopsided(32), sphere="octahedron:0", max_resolution=16, partitions=2)
    assert r.shape == [32, 32, 32]
    assert r.scored_shape == [16, 16, 16]
    assert any("downsampled" in note and "16x16x16" in note for note in r.notes)
    assert r.spacing == [1.0, 1.0, 1.0]  # the original's
    small = score(lopsided(16), sphere="octahedron:0", max_resolution=16, partitions=2)
    assert small.scored_shape is None and small.notes == []


def test_downsampled_result_is_close_to_the_full_one():
    full = score(lopsided(32), sphere="octahedron:0", partitions=2)
    half = score(lopsided(32), sphere="octahedron:0", max_resolution=16, partitions=2)
    ef = np.array([v.entropy for v in full.views])
    eh = np.array([v.entropy for v in half.views])
    # The best view of the full volume is still among the better half at the lower resolution.
    assert eh[np.argmax(ef)] >= np.median(eh)


def test_atom_budget_coarse_js_is_close_to_exact():
    data = lopsided(24)
    exact = score(data, atom_budget=1 << 20)
    coarse = score(data, atom_budget=2000)
    assert exact.settings["atom_block"] == 1
    assert coarse.settings["atom_block"] > 1
    assert coarse.settings["atoms"] <= 2000 < exact.settings["atoms"]
    # Entropy does not depend on atoms at all.
    np.testing.assert_array_equal([v.entropy for v in coarse.views], [v.entropy for v in exact.views])
    e = np.array([v.instability for v in exact.views])
    c = np.array([v.instability for v in coarse.views])
    relative = np.abs(c - e) / e
    assert relative.mean() < 0.05 and relative.max() < 0.15, relative


def brute_force_js(data, directions, inverse):
    backend = NumpyBackend(threads=1)
    backend.open(VolumeFields(RAMP.opacity(data)))
    q = []
    for d in directions:
        u = backend.visibility(d).astype(np.float64).ravel() * inverse.ravel()
        q.append(u / u.sum())
    q = np.array(q)

    def h(p):
        p = p[p > 0]
        return -(p * np.log2(p)).sum()

    hs = [h(p) for p in q]
    js = np.array([[2 * h((q[i] + q[j]) / 2) - hs[i] - hs[j] for j in range(len(q))] for i in range(len(q))])
    return js, np.array(hs)


def test_exact_js_matches_brute_force_from_full_visibility():
    n = 10
    x, y, z = grid(n)
    # Two values, far from bin edges: the information of each is easy to write down.
    data = np.where((x - 3) ** 2 + (y - 6) ** 2 + (z - 4) ** 2 < 9, 1.0, 0.5).astype(np.float32)
    data[0, 0, 0] = 0.0  # the minimum: opacity 0, left out
    opacity = RAMP.opacity(data)
    values, counts = np.unique(data, return_counts=True)
    information = -np.log2(counts / data.size)
    info = information[np.searchsorted(values, data)]
    weight = opacity * info
    inverse = np.where((opacity >= 1e-3) & (weight > 0), 1.0 / np.where(weight > 0, weight, 1), 0.0)
    sphere = parse_sphere("octahedron:1")
    r = score(data, sphere=sphere, atom_budget=1 << 20, likelihood_threshold=0.05)
    assert r.settings["atom_block"] == 1
    js, h = brute_force_js(data, sphere.directions, inverse)
    np.testing.assert_allclose([v.entropy for v in r.views], h, atol=1e-5)
    for i, n_ in enumerate(sphere.neighbours()):
        assert r.views[i].instability == pytest.approx(js[i, n_].max(), abs=1e-5)
    # Likelihood with a threshold set away from any distance.
    margin = np.abs(js - 0.05).min()
    assume_clear = margin > 1e-5
    if assume_clear:
        np.testing.assert_allclose([v.likelihood for v in r.views], (js < 0.05).mean(axis=1))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_mirrored_volume_scores_the_mirrored_views(axis):
    data = lopsided(16)
    sphere = parse_sphere("octahedron:1")  # symmetric under each coordinate reflection
    a = score(data, sphere=sphere, atom_budget=1 << 20)
    b = score(np.flip(data, axis), sphere=sphere, atom_budget=1 << 20)
    mirror = sphere.directions.copy()
    mirror[:, axis] *= -1
    match = np.argmax(mirror @ sphere.directions.T, axis=1)  # view i of a is view match[i] of b
    np.testing.assert_allclose(sphere.directions[match], mirror, atol=1e-9)
    np.testing.assert_allclose([b.views[j].entropy for j in match], [v.entropy for v in a.views], atol=1e-4)
    np.testing.assert_allclose([b.views[j].instability for j in match], [v.instability for v in a.views], atol=1e-4)
    assert match[a.best] == b.best or abs(a.views[a.best].entropy - b.views[b.best].entropy) < 1e-4


def test_result_json_round_trip(lopsided_result):
    from blender_viewsel.core.result import Result

    text = lopsided_result.to_json(timings=False)
    again = Result.from_dict(json.loads(text))
    assert again.to_json(timings=False) == text
    assert again.region_sizes() == lopsided_result.region_sizes()
    assert sum(again.region_sizes()) == 32


# ----------------------------------------------------------------------------- direction sign


def open_box(n: int, axis: int, sign: int) -> np.ndarray:
    """An opaque box open on one side (the +axis side for sign +1) holding a ball of a rarer value."""
    data = np.zeros((n, n, n), dtype=np.float32)
    for a in range(3):
        for end in (0, -1):
            index = [slice(None)] * 3
            index[a] = end
            data[tuple(index)] = 1.0
    index = [slice(None)] * 3
    index[axis] = -1 if sign > 0 else 0
    data[tuple(index)] = 0.0
    x, y, z = grid(n)
    c, r = n // 2, n // 5
    data[(x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2 <= r * r] = 0.6
    return data


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1, -1])
def test_best_view_looks_in_through_the_open_side(axis, sign):
    tf = parse_transfer_function("0:0,0.5:0.3,1:1")
    r = score(open_box(20, axis, sign), tf=tf)
    best = np.array(r.views[r.best].direction)
    # The direction points from the centre toward the camera: out through the open side.
    assert sign * best[axis] > 0.5, best
    assert np.argmax(np.abs(best)) == axis
    data = json.loads(r.to_json(timings=False))
    assert sign * data["views"][data["best"]]["direction"][axis] > 0.5


# ----------------------------------------------------------------------------- directions without a triangulation


def test_directions_on_a_circle_give_no_instability():
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    sphere = from_directions(np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1), "circle.npy")
    r = score(lopsided(12), sphere=sphere)
    assert all(v.instability is None for v in r.views)
    assert '"instability": null' in r.to_json()


def test_anisotropic_spacing_runs_and_records_it():
    r = score(lopsided(12), sphere="octahedron:0", spacing=(1.0, 2.0, 0.5), partitions=2)
    assert r.spacing == [1.0, 2.0, 0.5]
    assert r.extent == [12.0, 24.0, 6.0]


# ----------------------------------------------------------------------------- memory check


def test_memory_check_refuses_a_run_that_would_not_fit(monkeypatch):
    """With clearly less memory than the run's real peak (60% of it), the check must refuse it up front."""
    data = lopsided(48)
    tracemalloc.start()
    try:
        score(data, atom_budget=1 << 20)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    available = int(peak * 0.6)
    monkeypatch.setattr(preparation, "_available_memory", lambda: available)
    try:
        score(data, atom_budget=1 << 20)
    except ViewselError as error:
        assert "--max-resolution" in str(error)
    else:
        pytest.fail(
            f"the run's traced peak is {peak / 2**20:.0f} MiB; the check let it run in {available / 2**20:.0f} MiB"
        )


def test_memory_advice_is_enough(monkeypatch):
    """Following the suggested --max-resolution passes the same check."""
    volume = VolumeData(lopsided(64), source="big.npy")
    monkeypatch.setattr(preparation, "_available_memory", lambda: 20 << 20)
    with pytest.raises(ViewselError, match=r"--max-resolution \d+") as info:
        preparation.check_memory(volume.shape, 32, settings.MIN_DEFAULT_ATOMS, volume.source, NumpyBackend())
    assert "big.npy" in str(info.value)
    suggested = int(re.search(r"--max-resolution (\d+)", str(info.value)).group(1))
    assert 2 <= suggested < 64
    preparation.check_memory(
        downsample(volume, suggested).shape, 32, settings.MIN_DEFAULT_ATOMS, volume.source, NumpyBackend()
    )


def test_memory_check_passes_when_memory_is_unknown(monkeypatch):
    monkeypatch.setattr(preparation, "_available_memory", lambda: None)
    preparation.check_memory((4096, 4096, 4096), 128, settings.MIN_DEFAULT_ATOMS, "huge.npy", NumpyBackend())


def test_nan_voxels_read_with_nan_as_zero_get_zero_opacity(tmp_path):
    """The reader's note says NaN/Inf voxels are 'treated as 0 opacity': they must be, whatever the TF gives the
    lowest value."""
    from blender_viewsel.core.formats import read_volume

    data = lopsided(12)
    holes = np.zeros(data.shape, dtype=bool)
    holes[9:, :, :] = True
    data[holes] = np.nan
    path = tmp_path / "holes.npy"
    np.save(path, data)
    volume = read_volume(path, nan_as_zero=True)
    assert any("0 opacity" in note for note in volume.notes)
    tf = parse_transfer_function("0:0.5,1:1")
    opacity, inverse = preparation.prepare_fields(volume, tf, Settings())
    assert np.all(opacity[holes] == 0), f"NaN voxels got opacity {np.unique(opacity[holes])}"
    assert np.all(inverse[holes] == 0)


def _js(data, plan, directions, tf):
    opacity, inverse = preparation.prepare_fields(VolumeData(data), tf, Settings())
    with NumpyBackend(threads=2) as backend:
        backend.open(VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, plan.block, plan.samples, plan.kept_blocks))
        summaries = list(backend.summaries(directions))
    scale = np.array([1.0 / s.sigma for s in summaries])[:, None]
    masses = np.stack([s.atom_mass for s in summaries]) * scale
    samples = None if plan.samples is None else np.stack([s.sample_mass for s in summaries]) * scale
    return run(atoms.js_for_plan(masses, samples, plan))


def test_sampled_merging_loss_brings_block_js_close_to_exact_and_says_how_close():
    """Blocks alone lose JS; the lattice of sampled blocks puts most of it back, and estimates what it missed.

    This synthetic case concentrates the loss at one lump's rim, a hard case for a lattice of samples;
    bench/bench_pipeline.py measures the error on real CT volumes.
    """
    data = lopsided(48)
    tf = parse_transfer_function("0.02:0,0.3:0.3,1:0.9")
    directions = parse_sphere("octahedron:1").directions
    _, inverse = preparation.prepare_fields(VolumeData(data), tf, Settings())
    kept = int((inverse > 0).sum())
    exact_plan = atoms.plan_atoms(inverse, kept)
    corrected_plan = atoms.plan_atoms(inverse, kept // 3)
    blocks_plan = atoms.plan_atoms(inverse, kept // 3, samples=False)
    assert exact_plan.method == "exact"
    assert corrected_plan.block > 1 and corrected_plan.period is not None
    assert corrected_plan.atoms <= kept // 3
    exact, no_error = _js(data, exact_plan, directions, tf)
    corrected, estimated = _js(data, corrected_plan, directions, tf)
    blocks, unknown = _js(data, blocks_plan, directions, tf)
    assert no_error == 0.0 and unknown is None
    missed, lost = np.abs(corrected - exact).max(), np.abs(blocks - exact).max()
    assert lost > 5e-3  # the case is one where merging matters
    assert missed < lost / 3, (missed, lost)
    assert missed / 2 <= estimated <= 2 * lost, (missed, estimated)  # the estimate is of the right size


def test_the_lattice_samples_every_layer_of_blocks_and_its_groups_evenly():
    """A cubic lattice would sample one layer of blocks in p along each axis; this one samples them all."""
    inverse = np.ones((60, 60, 60), dtype=np.float32)
    plan = atoms.plan_atoms(inverse, 20000)
    assert plan.block == 3 and plan.period == 3
    sampled = np.array(np.unravel_index(plan.kept_blocks[plan.sample_columns], plan.grid))
    for axis in range(3):
        per_layer = np.bincount(sampled[axis], minlength=plan.grid[axis])
        assert per_layer.min() >= 0.6 * per_layer.mean() > 0, per_layer
    groups = np.bincount(plan.sample_column_groups)
    assert len(groups) == atoms.SAMPLE_GROUPS and groups.min() >= 0.7 * groups.max()
    # Every sampled voxel lies in a sampled block of its group.
    voxel_blocks = np.ravel_multi_index(np.array(np.unravel_index(plan.samples, inverse.shape)) // 3, plan.grid)
    column_of = dict(zip(plan.kept_blocks[plan.sample_columns], plan.sample_column_groups, strict=True))
    assert all(column_of[b] == g for b, g in zip(voxel_blocks, plan.sample_groups, strict=True))


def test_a_backend_too_small_for_the_volume_scores_a_copy_and_says_why():
    class SmallBackend(NumpyBackend):
        def max_resolution(self, block=None):
            return 12

    volume = VolumeData(lopsided(24), source="synthetic.npy")
    result = run(evaluate(volume, RAMP, parse_sphere("octahedron:0"), SmallBackend(), Settings(partitions=2)))
    assert result.scored_shape == [12, 12, 12] and result.shape == [24, 24, 24]
    assert any("holds at most 12" in note for note in result.notes)


def test_default_atom_budget_grows_with_the_volume_within_bounds():
    assert settings.default_atom_budget(64**3) == settings.MIN_DEFAULT_ATOMS
    assert settings.default_atom_budget(128**3) == settings.MIN_DEFAULT_ATOMS
    assert settings.default_atom_budget(256**3) == settings.MAX_DEFAULT_ATOMS
    assert settings.default_atom_budget(1024**3) == settings.MAX_DEFAULT_ATOMS
    result = score(lopsided(16), sphere="octahedron:0", partitions=2)
    assert result.settings["atom_budget"] == settings.MIN_DEFAULT_ATOMS  # recorded as resolved


def test_default_atom_budget_follows_what_the_js_matrix_costs_beside_the_sweep():
    voxels, views = 128**3, 128
    least = settings.MIN_DEFAULT_ATOMS
    # Twice the least, and atoms that cost one sweep (JS and their share of the sweep) on top.
    affordable = 2 * least + int(voxels * settings.SWEEP_PER_JS / (views - 1))
    # Exact where every kept voxel an atom fits in that.
    assert settings.default_atom_budget(voxels, views, affordable) == affordable
    assert settings.default_atom_budget(voxels, views, least // 2) == least  # never below the least
    # Beyond: blocks within what is affordable; no more than 1 GiB of masses.
    assert settings.default_atom_budget(voxels, views, affordable + 1) == affordable
    assert settings.default_atom_budget(512**3, views, 512**3) == settings.MAX_DEFAULT_MASS_BYTES // (views * 8)
    # The least alone while the kept voxels are not known.
    assert settings.default_atom_budget(256**3, views) == settings.MAX_DEFAULT_ATOMS
    # A run resolves it from its kept voxels; the user's budget is kept as given.
    volume = VolumeData(lopsided(24), source="synthetic.npy")
    provider = preparation.SingleVolume(volume, RAMP, Settings(), NumpyBackend(threads=1))
    kept = 24**3
    assert provider.budget(kept, views) == settings.default_atom_budget(kept, views, kept)
    given = preparation.SingleVolume(volume, RAMP, Settings(atom_budget=1000), NumpyBackend(threads=1))
    assert given.budget(kept, views) == 1000


def test_downsampled_scoring_sweeps_opacity_per_coarse_voxel():
    class Spy(NumpyBackend):
        def open(self, fields):
            self.seen = (float(fields.opacity.max()), fields.spacing)
            super().open(fields)

    data = np.full((32, 32, 32), 0.5, dtype=np.float32)
    data[16:] = 1.0  # two values, one opacity
    tf = parse_transfer_function("0:0.1,1:0.1")
    backend = Spy()
    run(evaluate(VolumeData(data), tf, parse_sphere("octahedron:0"), backend, Settings(partitions=2, max_resolution=8)))
    alpha, spacing = backend.seen
    assert spacing == (4.0, 4.0, 4.0)
    assert alpha == pytest.approx(1 - 0.9**4, rel=1e-5)


def test_data_near_the_float32_limits_scores_like_ordinary_data():
    """Only the value range matters: an affine map of the data (with its range) gives the same entropies."""
    data = lopsided(16)
    data /= data.max()
    ordinary = score(data, sphere="octahedron:0", partitions=2)
    extreme = score((2 * data - 1) * np.float32(3e38), sphere="octahedron:0", partitions=2)
    np.testing.assert_allclose([v.entropy for v in extreme.views], [v.entropy for v in ordinary.views], atol=1e-5)


def test_likelihood_counts_views_at_zero_distance():
    from blender_viewsel.core import measures

    js = np.zeros((4, 4))
    assert np.all(measures.likelihood(js, 0.0) == 1.0)


def test_the_view_distances_report_progress_as_they_go():
    """The JS matrix is the longest step after the sweeps: its progress moves (and Blender can stop it there)."""
    volume = VolumeData(lopsided(40), source="synthetic.npy")
    steps = evaluate(volume, RAMP, parse_sphere("octahedron:1"), NumpyBackend(threads=2), Settings(partitions=2))
    fractions = [p.fraction for p in iter(lambda: next(steps, None), None) if p.message == "view distances"]
    assert len(fractions) >= 3
    assert fractions == sorted(fractions) and 0.9 <= fractions[0] < fractions[-1] <= 0.97


def test_the_result_gives_the_js_estimated_error_and_a_note_when_it_misses_the_target():
    exact = score(lopsided(24), atom_budget=1 << 20)
    assert exact.settings["js_method"] == "exact" and exact.settings["js_error"] == 0.0
    assert not any("view distances" in note for note in exact.notes)
    coarse = score(lopsided(24), atom_budget=800)
    error = coarse.settings["js_error"]
    assert coarse.settings["atom_block"] > 1 and error > 0
    noted = [note for note in coarse.notes if "view distances (JS)" in note]
    assert (error > pipeline.JS_ERROR_TARGET) == bool(noted)
    if noted:
        assert "--atom-budget" in noted[0] and "800" in noted[0]
    # The estimate is of the size of the real miss.
    e = np.array([v.instability for v in exact.views])
    c = np.array([v.instability for v in coarse.views])
    assert np.abs(c - e).max() <= 5 * error


def test_views_come_back_to_their_places_in_any_sweep_order():
    """The pipeline asks for the views in the backend's ``sweep_order`` and files each result under its view."""
    from blender_viewsel.gpu import FallbackBackend

    class Reversed(NumpyBackend):
        def sweep_order(self, directions):
            return np.arange(len(directions))[::-1]

    plain = score(lopsided(16), sphere="octahedron:1")
    volume = VolumeData(lopsided(16), source="synthetic.npy")
    sphere = parse_sphere("octahedron:1")
    for backend in (Reversed(), FallbackBackend(Reversed(), log=lambda message: None)):
        assert list(backend.sweep_order(sphere.directions)) == list(range(32))[::-1]
        reordered = run(evaluate(volume, RAMP, sphere, backend, Settings(partitions=3)))
        np.testing.assert_allclose([v.entropy for v in reordered.views], [v.entropy for v in plain.views], atol=1e-6)
        assert reordered.representatives == plain.representatives


def test_memory_check_adds_what_the_backend_holds(monkeypatch):
    """The run's fields are the core's to count, the backend's copies the backend's (``host_bytes``)."""
    from blender_viewsel.gpu import FallbackBackend

    class Holding(NumpyBackend):
        def host_bytes(self, shape):
            return 1 << 40

    monkeypatch.setattr(preparation, "_available_memory", lambda: 1 << 30)
    preparation.check_memory((32, 32, 32), 32, 64, "small.npy", NumpyBackend())
    with pytest.raises(ViewselError, match="volume 32x32x32 needs about 1024.0 GiB"):
        preparation.check_memory((32, 32, 32), 32, 64, "small.npy", Holding())
    # A GPU backend may hand the run to numpy: its share is at least numpy's.
    assert FallbackBackend(Holding()).host_bytes((8, 8, 8)) == 1 << 40
    assert NumpyBackend().host_bytes((8, 8, 8)) == 3 * 8 * 8**3
