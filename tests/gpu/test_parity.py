# SPDX-License-Identifier: GPL-3.0-or-later
"""Each GL backend against the numpy reference: visibility, summaries, JS matrix; selection and fallback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from blender_viewsel.core.backend import VisibilityBackend, VolumeFields
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.progress import run
from blender_viewsel.core.visibility import block_shape
from blender_viewsel.gpu import BACKENDS, FallbackBackend, NumpyBackend, VolumeTooLargeForGPU, select_backend

# Every major axis and both signs, and oblique views whose look-back offsets reach past one texel.
DIRECTIONS = [
    (1, 0, 0),
    (-1, 0, 0),
    (0, 1, 0),
    (0, -1, 0),
    (0, 0, 1),
    (0, 0, -1),
    (0.62, -0.55, 0.56),
    (-0.3, 0.8, -0.52),
    (0.2, 0.35, -0.91),
    (-0.7, -0.69, 0.2),
]
SPACING = (1.0, 1.6, 0.7)


def make_volume(shape, seed=0):
    """Random opacities with an opaque wall and a sparse set of kept voxels (1 / W = 0 elsewhere)."""
    rng = np.random.default_rng(seed)
    opacity = rng.uniform(0.0, 0.25, shape).astype(np.float32)
    opacity[shape[0] // 2, : shape[1] // 2, :] = 1.0
    opacity[rng.uniform(size=shape) < 0.05] = 0.0
    inverse = rng.uniform(0.1, 5.0, shape) * (rng.uniform(size=shape) < 0.6)
    return opacity, inverse.astype(np.float32)


def opened(backend, shape, block=1, seed=0, weights=True):
    opacity, inverse = make_volume(shape, seed)
    backend.open(VolumeFields(opacity, SPACING, inverse if weights else None, block=block))
    reference = NumpyBackend(threads=1)
    reference.open(VolumeFields(opacity, SPACING, inverse if weights else None, block=block))
    return reference


@pytest.mark.parametrize("shape", [(17, 23, 30), (48, 48, 48)])
def test_visibility_matches_numpy(gl_backend, shape):
    reference = opened(gl_backend, shape)
    for direction in DIRECTIONS:
        got, want = gl_backend.visibility(direction), reference.visibility(direction)
        assert got.shape == want.shape and got.dtype == np.float32
        assert np.abs(got - want).max() <= 1e-4, direction


@pytest.mark.parametrize(("shape", "block"), [((17, 23, 30), 1), ((17, 23, 30), 4), ((48, 48, 48), 8)])
def test_summaries_match_numpy(gl_backend, shape, block):
    reference = opened(gl_backend, shape, block=block, seed=1)
    got = list(gl_backend.summaries(DIRECTIONS))
    want = list(reference.summaries(DIRECTIONS))
    assert len(got) == len(DIRECTIONS)
    for direction, g, w in zip(DIRECTIONS, got, want, strict=True):
        assert g.sigma == pytest.approx(w.sigma, rel=1e-5), direction
        assert abs(g.entropy - w.entropy) <= 1e-4, direction
        assert g.atom_mass.shape == w.atom_mass.shape
        np.testing.assert_allclose(g.atom_mass, w.atom_mass, rtol=1e-4, atol=1e-6 * w.atom_mass.max())


def test_summaries_report_the_atoms_asked_for(gl_backend):
    """Opened with ``atoms``, a backend reports those blocks' masses alone, in that order; sigma stays whole."""
    shape, block = (17, 23, 30), 4
    opacity, inverse = make_volume(shape, seed=6)
    blocks = int(np.prod(block_shape(shape, block)))
    atoms = np.random.default_rng(6).permutation(blocks)[: blocks // 3]
    gl_backend.open(VolumeFields(opacity, SPACING, inverse, block=block, atoms=atoms))
    reference = NumpyBackend(threads=1)
    reference.open(VolumeFields(opacity, SPACING, inverse, block=block))
    for g, w in zip(gl_backend.summaries(DIRECTIONS), reference.summaries(DIRECTIONS), strict=True):
        assert g.sigma == pytest.approx(w.sigma, rel=1e-5)
        np.testing.assert_allclose(g.atom_mass, w.atom_mass[atoms], rtol=1e-4, atol=1e-6 * w.atom_mass.max())


def test_single_summary_and_visibility_only(gl_backend):
    reference = opened(gl_backend, (9, 12, 10), block=2, seed=2)
    g, w = gl_backend.summary(DIRECTIONS[6]), reference.summary(DIRECTIONS[6])
    assert abs(g.entropy - w.entropy) <= 1e-4
    opened(gl_backend, (9, 12, 10), weights=False)
    assert gl_backend.visibility((0, 0, -1)).shape == (9, 12, 10)
    with pytest.raises(RuntimeError):
        list(gl_backend.summaries([(1, 0, 0)]))


def js_reference(p: np.ndarray) -> np.ndarray:
    """2 H((p_i + p_j) / 2) - H(p_i) - H(p_j) in bits, 0 log 0 = 0, in float64."""

    def entropy(x):
        x = x[x > 0]
        return -float(np.sum(x * np.log2(x)))

    return np.array([[2 * entropy((a + b) / 2) - entropy(a) - entropy(b) for b in p] for a in p])


def test_js_matrix_matches_numpy(gl_backend):
    rng = np.random.default_rng(3)
    p = rng.dirichlet(np.full(700, 0.3), size=21)
    p[:, rng.uniform(size=700) < 0.2] = 0.0  # atoms nobody sees: 0 log 0 = 0
    p[3] = p[5]  # identical views are 0 apart
    p /= p.sum(axis=1, keepdims=True)
    got = gl_backend.js_matrix(p)
    assert got.shape == (21, 21) and got.dtype == np.float64
    assert np.abs(got - js_reference(p)).max() <= 1e-5
    assert np.array_equal(got, got.T) and got[3, 5] <= 1e-6


def test_too_large_volume_says_what_fits(moderngl_context):
    from blender_viewsel.gpu.moderngl_backend import ModernGLBackend

    backend = ModernGLBackend(ctx=moderngl_context, memory_budget=8 * 20**3)
    limit = backend.max_resolution()
    assert limit == 20
    with pytest.raises(VolumeTooLargeForGPU) as caught:
        backend.open(VolumeFields(make_volume((21, 21, 21))[0], SPACING))
    assert caught.value.max_resolution == 20 and isinstance(caught.value, ViewselError)
    # Wrapped, the run goes on on numpy.
    messages = []
    wrapped = FallbackBackend(backend, log=messages.append)
    wrapped.open(VolumeFields(make_volume((21, 21, 21))[0], SPACING))
    assert wrapped.name == "numpy" and len(messages) == 1 and "\n" not in messages[0]
    assert wrapped.max_resolution() is None


def test_auto_picks_numpy_on_software_gl(moderngl_context):
    renderer = moderngl_context.info["GL_RENDERER"]
    if "llvmpipe" not in renderer.lower():
        pytest.skip(f"this machine has a real GPU ({renderer}); auto picks it")
    backend, reason = select_backend("auto", log=lambda line: None)
    assert isinstance(backend, NumpyBackend)
    assert reason.startswith("numpy") and "llvmpipe" in reason
    assert BACKENDS == ("auto", "numpy", "blender", "moderngl")
    with pytest.raises(ViewselError):
        select_backend("cuda")


class _Flaky(VisibilityBackend):
    """A GPU backend stand-in that works for ``good`` views, then fails."""

    name = "flaky"

    def __init__(self, good: int):
        self.good = good
        self.closed = False

    def open(self, fields):
        self.reference = NumpyBackend(threads=1)
        self.reference.open(fields)

    def visibility(self, direction):
        raise RuntimeError("lost the device")

    def summary(self, direction):
        if self.good <= 0:
            raise RuntimeError("GL_OUT_OF_MEMORY\nin dispatch")
        self.good -= 1
        return self.reference.summary(direction)

    def close(self):
        self.closed = True


def test_a_backend_gets_every_optional_capability_by_default():
    """The contract declares a default for each capability: a backend with only the required methods runs."""
    backend = _Flaky(good=10)
    assert not backend.supports_samples and backend.max_resolution() is None and backend.failure is None
    assert backend.renderer is None and not backend.is_software
    opacity, inverse = make_volume((6, 7, 8))
    backend.open(VolumeFields(opacity, SPACING, inverse, block=2))
    p = np.stack([s.atom_mass / s.sigma for s in backend.summaries(DIRECTIONS[:4])])
    assert np.abs(run(backend.js_matrix_steps(p)) - js_reference(p)).max() <= 1e-5


def test_a_js_matrix_that_fails_on_the_gpu_is_computed_on_numpy():
    class NoJS(_Flaky):
        def js_matrix_steps(self, probabilities):
            raise RuntimeError("GL_OUT_OF_MEMORY")

    messages = []
    backend = FallbackBackend(NoJS(good=10), log=messages.append)
    p = np.random.default_rng(4).dirichlet(np.ones(50), size=5)
    assert np.abs(run(backend.js_matrix_steps(p)) - js_reference(p)).max() <= 1e-5
    assert len(messages) == 1 and "JS matrix on flaky failed" in messages[0] and backend.name == "flaky"


def test_fallback_mid_run_finishes_on_numpy():
    opacity, inverse = make_volume((10, 11, 12))
    messages = []
    backend = FallbackBackend(_Flaky(good=3), log=messages.append)
    backend.open(VolumeFields(opacity, SPACING, inverse, block=2))
    assert backend.name == "flaky"
    got = list(backend.summaries(DIRECTIONS))
    reference = NumpyBackend()
    reference.open(VolumeFields(opacity, SPACING, inverse, block=2))
    want = list(reference.summaries(DIRECTIONS))
    assert [g.entropy for g in got] == pytest.approx([w.entropy for w in want], abs=1e-9)
    assert backend.name == "numpy" and backend.primary.closed
    assert len(messages) == 1 and "\n" not in messages[0] and "numpy" in messages[0]
    assert backend.visibility((1, 0, 0)).shape == (10, 11, 12)


def test_fallback_at_start():
    class Broken(_Flaky):
        def open(self, fields):
            raise RuntimeError("no context")

    messages = []
    backend = FallbackBackend(Broken(good=0), log=messages.append)
    opacity, inverse = make_volume((6, 7, 8))
    backend.open(VolumeFields(opacity, SPACING, inverse, block=2))
    assert backend.name == "numpy" and backend.summary((0, 1, 0)).sigma > 0 and len(messages) == 1


def test_package_import_loads_no_gpu_module():
    code = "import sys, blender_viewsel.gpu as g; g.BACKENDS; print('bpy' in sys.modules, 'moderngl' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_many_batches_stream_in_order(gl_backend):
    """Batches smaller than the direction list (and, for Blender, grouping by axis) keep the order."""
    gl_backend.max_batch = 2
    reference = opened(gl_backend, (12, 14, 16), block=3, seed=4)
    directions = DIRECTIONS + [(-d[0], -d[1], -d[2]) for d in DIRECTIONS]
    got = [s.entropy for s in gl_backend.summaries(directions)]
    want = [s.entropy for s in reference.summaries(directions)]
    assert got == pytest.approx(want, abs=1e-4)


@pytest.mark.parametrize("shape", [(6, 1, 9), (1, 1, 5)])
def test_flat_volumes(gl_backend, shape):
    reference = opened(gl_backend, shape, block=2, seed=5)
    for direction in DIRECTIONS:
        assert np.abs(gl_backend.visibility(direction) - reference.visibility(direction)).max() <= 1e-4
    got, want = gl_backend.summaries(DIRECTIONS[:4]), reference.summaries(DIRECTIONS[:4])
    for g, w in zip(got, want, strict=True):
        assert g.sigma == pytest.approx(w.sigma, rel=1e-5)


def test_explicit_moderngl_is_wrapped(moderngl_context):
    backend, reason = select_backend("moderngl", log=lambda line: None)
    try:
        assert isinstance(backend, FallbackBackend) and backend.name == "moderngl"
        assert reason.startswith("moderngl")
        opacity, inverse = make_volume((8, 9, 10))
        backend.open(VolumeFields(opacity, SPACING, inverse, block=2))
        summaries = list(backend.summaries(DIRECTIONS[:3]))
        p = np.stack([s.atom_mass / s.sigma for s in summaries])
        assert np.abs(run(backend.js_matrix_steps(p)) - js_reference(p)).max() <= 1e-5
        assert backend.name == "moderngl" and backend.failure is None
    finally:
        backend.close()


SETUP_CHECK = """
import bpy
from blender_viewsel.gpu.blender_backend import ensure_gpu_context
def names():
    d = bpy.data
    return {k: sorted(getattr(d, k).keys()) for k in ("scenes", "objects", "cameras", "images", "worlds")}
before, scene = names(), bpy.context.scene.name
note = ensure_gpu_context()
assert names() == before, (before, names())
assert bpy.context.scene.name == scene
assert "render" in note, note
assert ensure_gpu_context() == "gpu context ready"
print("ok")
"""


def test_blender_context_setup_leaves_the_file_as_it_was(blender_gpu):
    """In a fresh process: the set-up render happens, and its temporary datablocks are gone afterwards."""
    out = subprocess.run([sys.executable, "-c", SETUP_CHECK], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_blender_atom_atlas_wraps_into_columns(blender_gpu):
    """A small texture limit makes the per-layer strips wrap into several atlas columns."""
    from blender_viewsel.gpu.blender_backend import BlenderGPUBackend

    class Small(BlenderGPUBackend):
        max_texture_size = 64

    backend = Small()
    try:
        reference = opened(backend, (12, 14, 16), block=1, seed=6)
        assert backend._batch_layout(backend.shape, 1, 2, 1)[2] < 16  # strips per column < layers
        for g, w in zip(backend.summaries(DIRECTIONS), reference.summaries(DIRECTIONS), strict=True):
            np.testing.assert_allclose(g.atom_mass, w.atom_mass, rtol=1e-4, atol=1e-6 * w.atom_mass.max())
            assert abs(g.entropy - w.entropy) <= 1e-4
        # More sampled voxels than the texture is wide: the sample target and its table wrap into rows.
        opacity, inverse = make_volume((12, 14, 16), seed=6)
        samples = random_samples((12, 14, 16), 300, seed=11)
        backend.open(VolumeFields(opacity, SPACING, inverse, block=2, samples=samples))
        assert backend._sample_layout(1)[0] > 1
        reference.open(VolumeFields(opacity, SPACING, inverse, block=2, samples=samples))
        for g, w in zip(backend.summaries(DIRECTIONS), reference.summaries(DIRECTIONS), strict=True):
            np.testing.assert_allclose(g.sample_mass, w.sample_mass, rtol=1e-5, atol=1e-9)
    finally:
        backend.close()


def test_a_run_that_falls_back_records_numpy_and_why():
    from blender_viewsel.core.pipeline import evaluate
    from blender_viewsel.core.settings import Settings
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.view_sphere import tessellate
    from blender_viewsel.core.volume import VolumeData

    data = np.random.default_rng(3).random((12, 12, 12)).astype(np.float32)
    backend = FallbackBackend(_Flaky(good=3), log=lambda message: None)
    result = run(evaluate(VolumeData(data), parse_transfer_function("ramp"), tessellate("octahedron", 0), backend,
                          Settings(partitions=2)))  # fmt: skip
    assert result.backend == "numpy"
    assert any("numpy finished the run" in note for note in result.notes)


def random_samples(shape, count, seed):
    """Flat [x, y, z] voxel indices, as ``plan_atoms`` makes them, plus a repeat and both corners."""
    rng = np.random.default_rng(seed)
    voxels = int(np.prod(shape))
    picked = rng.choice(voxels, size=min(count, voxels), replace=False)
    return np.concatenate([picked, picked[:3], [0, voxels - 1]]).astype(np.int64)


@pytest.mark.parametrize(("shape", "block"), [((17, 23, 30), 2), ((32, 32, 32), 3), ((5, 1, 7), 2)])
def test_sample_mass_matches_numpy(gl_backend, shape, block):
    """u at single voxels, every axis and sign and oblique views, over more than one batch."""
    assert gl_backend.supports_samples
    opacity, inverse = make_volume(shape, seed=8)
    samples = random_samples(shape, 300, seed=9)
    gl_backend.max_batch = 4
    gl_backend.open(VolumeFields(opacity, SPACING, inverse, block=block, samples=samples))
    reference = NumpyBackend(threads=1)
    reference.open(VolumeFields(opacity, SPACING, inverse, block=block, samples=samples))
    got = list(gl_backend.summaries(DIRECTIONS))
    for direction, g, w in zip(DIRECTIONS, got, reference.summaries(DIRECTIONS), strict=True):
        assert g.sample_mass.shape == w.sample_mass.shape == samples.shape
        np.testing.assert_allclose(g.sample_mass, w.sample_mass, rtol=1e-5, atol=1e-9, err_msg=str(direction))
        np.testing.assert_allclose(g.atom_mass, w.atom_mass, rtol=1e-4, atol=1e-6 * w.atom_mass.max())
    # Without samples there is no sample_mass; with none asked for, an empty one.
    gl_backend.open(VolumeFields(opacity, SPACING, inverse, block=block))
    assert gl_backend.summary(DIRECTIONS[0]).sample_mass is None
    gl_backend.open(VolumeFields(opacity, SPACING, inverse, block=block, samples=np.zeros(0, np.int64)))
    assert gl_backend.summary(DIRECTIONS[6]).sample_mass.shape == (0,)


class _FlakySampled(_Flaky):
    supports_samples = True


def test_fallback_passes_samples_on():
    opacity, inverse = make_volume((10, 11, 12))
    samples = random_samples((10, 11, 12), 50, seed=10)
    assert not FallbackBackend(_Flaky(good=0)).supports_samples
    backend = FallbackBackend(_FlakySampled(good=3), log=lambda message: None)
    assert backend.supports_samples
    backend.open(VolumeFields(opacity, SPACING, inverse, block=2, samples=samples))
    got = list(backend.summaries(DIRECTIONS))
    assert backend.name == "numpy"  # the last views ran on numpy, opened again with the samples
    reference = NumpyBackend(threads=1)
    reference.open(VolumeFields(opacity, SPACING, inverse, block=2, samples=samples))
    for g, w in zip(got, reference.summaries(DIRECTIONS), strict=True):
        np.testing.assert_array_equal(g.sample_mass, w.sample_mass)


def test_pipeline_with_samples_matches_numpy(gl_backend):
    """Blocks plus sampled voxels (a small atom budget): the same JS-derived instability as on numpy."""
    from blender_viewsel.core.pipeline import evaluate
    from blender_viewsel.core.settings import Settings
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.view_sphere import tessellate
    from blender_viewsel.core.volume import VolumeData

    n = 20
    x, y, z = np.meshgrid(*[np.arange(n, dtype=np.float64)] * 3, indexing="ij")
    data = np.exp(-((x - 9.5) ** 2 + (y - 9.5) ** 2 + (z - 9.5) ** 2) / 25.0)
    data += 1.5 * ((x - 14) ** 2 + (y - 6) ** 2 + (z - 12) ** 2 < 11)
    volume = VolumeData(data.astype(np.float32), spacing=(1.0, 1.3, 0.8))
    tf, sphere, settings = parse_transfer_function("ramp"), tessellate("octahedron", 1), Settings(atom_budget=900)
    results = [run(evaluate(volume, tf, sphere, backend, settings)) for backend in (gl_backend, NumpyBackend())]
    got, want = results
    assert got.backend == gl_backend.name and want.backend == "numpy"
    assert got.settings["atom_block"] > 1 and "merging loss" in got.settings["js_method"]
    assert got.settings["js_method"] == want.settings["js_method"] and got.settings["atoms"] == want.settings["atoms"]
    g = np.array([v.instability for v in got.views], dtype=float)
    w = np.array([v.instability for v in want.views], dtype=float)
    assert np.all(np.isfinite(w)) and np.abs(g - w).max() <= 1e-4


def test_auto_tries_blenders_gpu_only_inside_blender(monkeypatch):
    """The bpy module imported in a plain Python process (for openvdb, say) does not count as Blender."""
    import sys
    from types import SimpleNamespace

    from blender_viewsel import gpu

    monkeypatch.setitem(sys.modules, "bpy", SimpleNamespace(app=SimpleNamespace(module=True)))
    assert not gpu._inside_blender()
    with pytest.raises(RuntimeError, match="not running inside Blender"):
        gpu._start_blender(asked=False)
    monkeypatch.setitem(sys.modules, "bpy", SimpleNamespace(app=SimpleNamespace(module=False)))
    assert gpu._inside_blender()
    monkeypatch.delitem(sys.modules, "bpy")
    assert not gpu._inside_blender()
