# SPDX-License-Identifier: GPL-3.0-or-later
"""The numpy backend's compiled kernels (numba) against its own numpy passes, and the fallback without them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from test_parity import DIRECTIONS, SPACING, make_volume, random_samples

from blender_viewsel.core import measures
from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.core.progress import relay, run
from blender_viewsel.core.view_sphere import tessellate
from blender_viewsel.core.visibility import Eye, block_shape
from blender_viewsel.gpu import numpy_backend, select_backend
from blender_viewsel.gpu.numpy_backend import NumpyBackend

pytest.importorskip("numba")
ROOT = Path(__file__).resolve().parents[2]
# Views along an axis (no fractional offset), at 45 degrees (an offset of exactly one voxel) and the sphere's.
VIEWS = [*DIRECTIONS, (1, 1, 0), (-1, 0, 1), (0, -1, -1), (1, 1, 1), *tessellate("octahedron", 1).directions]


def both(fields: VolumeFields, threads: int = 2) -> tuple[NumpyBackend, NumpyBackend]:
    """(compiled, numpy's passes), each opened on ``fields``."""
    compiled, passes = NumpyBackend(threads, compiled=True), NumpyBackend(threads, compiled=False)
    for backend in (compiled, passes):
        backend.open(fields)
    assert compiled.kernels is not None and passes.kernels is None
    return compiled, passes


def summaries(backend: NumpyBackend, directions) -> list:
    order = backend.sweep_order(directions)
    found = dict(zip(order, backend.summaries([directions[i] for i in order]), strict=True))
    return [found[i] for i in range(len(directions))]


def assert_same(got, want, rtol: float = 2e-5) -> None:
    """Entropies within 1e-5; sums and masses within ``rtol``."""
    for g, w in zip(got, want, strict=True):
        assert g.sigma == pytest.approx(w.sigma, rel=2e-6)
        assert g.u_log_u == pytest.approx(w.u_log_u, rel=2e-6, abs=1e-6)
        assert g.entropy == pytest.approx(w.entropy, abs=1e-5)
        np.testing.assert_allclose(g.atom_mass, w.atom_mass, rtol=rtol, atol=1e-6 * max(1.0, w.atom_mass.max()))
        if w.sample_mass is None:
            assert g.sample_mass is None
        else:
            np.testing.assert_allclose(g.sample_mass, w.sample_mass, rtol=rtol, atol=1e-9)


@pytest.mark.parametrize(
    ("shape", "block", "samples"),
    [((17, 23, 30), 1, 0), ((17, 23, 30), 3, 200), ((9, 31, 12), 4, 50), ((5, 6, 7), 9, 20), ((1, 1, 3), 2, 0),
     ((40, 33, 37), 2, 900)],
)  # fmt: skip
def test_summaries_match_numpy_passes(shape, block, samples):
    opacity, inverse = make_volume(shape, seed=block)
    picked = random_samples(shape, samples, seed=block) if samples else None
    compiled, passes = both(VolumeFields(opacity, SPACING, inverse, block, picked))
    assert_same(summaries(compiled, VIEWS), summaries(passes, VIEWS))


@pytest.mark.parametrize("block", [1, 3])
def test_summaries_report_the_atoms_asked_for_in_their_order(block):
    shape = (19, 22, 17)
    opacity, inverse = make_volume(shape, seed=8)
    blocks = int(np.prod(block_shape(shape, block)))
    atoms = np.random.default_rng(8).permutation(blocks)[: blocks // 2]
    (_, whole), (compiled, passes) = (
        both(VolumeFields(opacity, SPACING, inverse, block)),
        both(VolumeFields(opacity, SPACING, inverse, block, atoms=atoms)),
    )
    want = summaries(whole, VIEWS)
    for backend in (compiled, passes):
        for got, full in zip(summaries(backend, VIEWS), want, strict=True):
            assert got.sigma == pytest.approx(full.sigma, rel=2e-6)
            np.testing.assert_allclose(got.atom_mass, full.atom_mass[atoms], rtol=2e-5, atol=1e-6)


def test_one_view_at_a_time_and_on_one_thread_match_too():
    opacity, inverse = make_volume((20, 18, 22), seed=4)
    fields = VolumeFields(opacity, (1.0, 1.0, 1.0), inverse, 2, random_samples((20, 18, 22), 100, seed=4))
    compiled, passes = both(fields, threads=1)
    assert_same([compiled.summary(d) for d in VIEWS[:8]], [passes.summary(d) for d in VIEWS[:8]])


def test_dense_opaque_and_empty_volumes_stay_finite():
    """Fully opaque voxels (log t = -inf), visibility sinking far below the float32 normals, nothing kept."""
    shape = (30, 30, 30)
    for opacity, inverse in (
        (np.ones(shape, np.float32), np.ones(shape, np.float32)),
        (np.full(shape, 0.9, np.float32), np.ones(shape, np.float32)),
        (np.zeros(shape, np.float32), np.zeros(shape, np.float32)),
    ):
        compiled, passes = both(VolumeFields(opacity, SPACING, inverse, 3))
        got, want = summaries(compiled, VIEWS[:10]), summaries(passes, VIEWS[:10])
        assert all(np.isfinite([s.sigma, s.u_log_u, s.entropy]).all() for s in got)
        assert_same(got, want)


# Far and near, along an axis and off it, on every side; the camera level with some row of the slices (the two
# cores' halves then overlap) and beside all of them (one half reads a few rows of the other's).
EYES = [Eye((0.3, -0.5, 0.8), 30.0), Eye((1, 0, 0), 12.0), Eye((0.6, -0.55, 0.58), 40.0), Eye((-0.6, 0.55, 0.58), 25.0),
        Eye((0.5, 0.6, -0.6), 30.0), Eye((0.7, 0.7, 0.1), 30.0), Eye((0.0, -1.0, 0.05), 400.0)]  # fmt: skip
NEAR = [Eye((0.2, 0.1, 1.0), 16.0), Eye((-0.9, 0.4, 0.3), 21.0), Eye((0.6, 0.6, 0.6), 30.0)]


def eyes_beyond(shape, spacing) -> list[Eye]:
    """``EYES`` and ``NEAR``, moved out as far as a box larger than 32 units across needs."""
    reach = 0.5 * np.linalg.norm(np.multiply(shape, spacing))
    return [Eye(e.direction, e.distance * max(1.0, reach / 16.0)) for e in EYES + NEAR]


@pytest.mark.parametrize(
    ("shape", "block", "samples", "spacing"),
    [((17, 23, 30), 1, 0, SPACING), ((17, 23, 30), 3, 200, SPACING), ((9, 31, 12), 4, 50, (1.0, 1.0, 1.0)),
     ((24, 33, 30), 2, 900, (0.5, 2.0, 1.0)), ((40, 33, 37), 40, 100, (1.0, 1.0, 1.0)), ((5, 6, 7), 9, 20, SPACING)],
)  # fmt: skip
@pytest.mark.parametrize("threads", [1, 2])
def test_perspective_summaries_match_numpy_passes(shape, block, samples, spacing, threads):
    opacity, inverse = make_volume(shape, seed=block)
    picked = random_samples(shape, samples, seed=block) if samples else None
    compiled, passes = both(VolumeFields(opacity, spacing, inverse, block, picked), threads)
    eyes = eyes_beyond(shape, spacing)
    want = summaries(passes, eyes)
    # NOTE: masses within 1e-4 (as the GL backends'): each step's length is float32 here, float64 there.
    assert_same(summaries(compiled, eyes), want, rtol=1e-4)  # a view a core
    split = [compiled._compiled_perspective(compiled._view(eye), None if picked is None else len(picked),
                                            threads=threads)[0] for eye in eyes]  # fmt: skip
    assert_same(split, want, rtol=1e-4)  # on two threads: a view's rows split between them
    assert_same([compiled.summary(eye) for eye in eyes], want, rtol=1e-4)
    assert compiled.failure is None


def test_a_view_split_between_cores_is_split_both_ways():
    """The two ways ``_row_parts`` splits a view: about the camera's row (overlapping) and beside it (copied)."""
    from blender_viewsel.gpu import cpu_kernels

    backend = NumpyBackend(2)
    opacity, inverse = make_volume((24, 33, 30), seed=3)
    backend.open(VolumeFields(opacity, SPACING, inverse, 2))
    kinds = set()
    for eye in eyes_beyond((24, 33, 30), SPACING):
        view = backend._view(eye)
        at = np.array([view.eye[view.axis], *(view.eye[a] for a in view.others)])
        count, n1 = backend.shape[view.axis], backend.shape[view.others[0]]
        parts, ghosts, _ = cpu_kernels._row_parts(at, count, n1, 40, 2)
        kinds.add((len(parts), ghosts.shape[1] > 0))
    assert kinds >= {(2, False), (2, True)}


def test_perspective_visibility_matches_numpy_passes():
    opacity, inverse = make_volume((21, 18, 25), seed=6)
    compiled, passes = both(VolumeFields(opacity, (0.5, 2.0, 1.0), inverse, 2))
    for eye in [Eye((0.3, -0.5, 0.8), 60.0), Eye((0.6, 0.6, 0.6), 40.0), Eye((-1, 0.1, 0.0), 15.0)]:
        got, want = compiled.visibility(eye), passes.visibility(eye)
        assert got.shape == want.shape == (21, 18, 25)
        assert np.abs(got - want).max() <= 1e-5, eye
    assert compiled.failure is None


def test_a_cameras_frame_summed_in_the_sweep_matches_numpy_passes_on_the_mask():
    """A camera whose frame cuts part of the volume away (and one near it), anisotropic spacing: the kernels sum
    the frame's voxels in the sweep; numpy's passes mask a whole visibility volume."""
    from blender_viewsel.core import scoring
    from blender_viewsel.core.settings import Settings
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.volume import VolumeData

    data = VolumeData(np.random.default_rng(2).random((26, 20, 31)).astype(np.float32), spacing=(0.8, 1.5, 1.0))
    tf = parse_transfer_function("0.4:0,1:0.7")
    compiled, passes = (run(scoring.ViewScorer.prepare(data, tf, Settings(), NumpyBackend(2, c))) for c in (1, 0))
    cut = 0
    for position, fov in [((40.0, -10.0, 30.0), 12.0), ((3.0, 4.0, 40.0), 25.0), ((-30.0, 20.0, 8.0), 60.0)]:
        camera = scoring.Camera.looking_at(np.add(data.center, position), data.center, np.radians(fov), 1.5)
        got, want = compiled.score(camera), passes.score(camera)
        assert got.entropy == pytest.approx(want.entropy, abs=1e-5) and got.framed == want.framed
        cut += got.framed < 1
    assert cut >= 2 and compiled.backend.failure is None


def test_two_threads_may_run_the_kernels_at_once():
    """Each run's views are dealt to Python threads, not to numba's pool: concurrent runs (a Dask worker's
    tasks, say) neither clash nor change each other's sums."""
    opacity, inverse = make_volume((24, 24, 24), seed=5)
    compiled, _ = both(VolumeFields(opacity, SPACING, inverse, 2))
    want = summaries(compiled, VIEWS)
    got, errors = {}, []

    def work(key):
        try:
            backend = NumpyBackend(threads=2)
            backend.open(VolumeFields(opacity, SPACING, inverse, 2))
            got[key] = summaries(backend, VIEWS)
        except Exception as error:  # noqa: BLE001 - reported by the assertion below
            errors.append(error)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors and len(got) == 3
    for found in got.values():
        assert [s.sigma for s in found] == [s.sigma for s in want]


@pytest.mark.parametrize("atoms", [1, 63, 64, 1025, 40_000])
@pytest.mark.parametrize("threads", [1, 2])
def test_js_matches_numpy(atoms, threads):
    rng = np.random.default_rng(atoms)
    masses = rng.random((21, atoms)) ** 4
    masses[:7, : atoms // 2] = 0.0  # views that see nothing of some chunks sit out their pair loops
    masses[3] = 0.0  # and one that sees nothing at all
    p = measures.atom_probabilities(masses)
    told = []
    got = run(relay(NumpyBackend(threads).js_matrix_steps(p), told.append))
    want = run(NumpyBackend(threads, compiled=False).js_matrix_steps(p))
    assert np.abs(got - want).max() <= 1e-5
    assert np.array_equal(got, got.T) and np.all(np.diag(got) == 0)
    assert told == sorted(told) and told[-1] == 1.0


def test_a_kernel_that_fails_hands_over_to_numpy_passes(monkeypatch):
    kernels = numpy_backend.compiled_kernels()

    def broken(*args):
        raise RuntimeError("no kernel today")

    monkeypatch.setattr(kernels, "sweep", broken)
    opacity, inverse = make_volume((12, 12, 12), seed=1)
    compiled, passes = both(VolumeFields(opacity, SPACING, inverse, 2))
    assert_same(summaries(compiled, VIEWS[:6]), summaries(passes, VIEWS[:6]))
    assert compiled.kernels is None and "no kernel today" in compiled.failure
    assert compiled.renderer == f"numpy's passes ({compiled.failure})"


def test_a_run_whose_kernels_fail_says_so(monkeypatch):
    from blender_viewsel.core.pipeline import evaluate
    from blender_viewsel.core.settings import Settings
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.volume import VolumeData

    def broken(*args, **kwargs):
        raise RuntimeError("no JS today")
        yield

    monkeypatch.setattr(numpy_backend.compiled_kernels(), "js_matrix_steps", broken)
    data = np.random.default_rng(3).random((12, 12, 12)).astype(np.float32)
    result = run(evaluate(VolumeData(data), parse_transfer_function("ramp"), tessellate("octahedron", 0),
                          NumpyBackend(), Settings(partitions=2)))  # fmt: skip
    assert result.backend == "numpy" and len(result.representatives) == 2
    assert any("numpy finished the run" in note and "no JS today" in note for note in result.notes)


def test_the_reason_says_what_numpy_runs_on():
    _, reason = select_backend("numpy")
    assert reason.startswith("numpy (compiled kernels, numba ") and reason.endswith("asked for")


def _in_a_process(code: str, **environment) -> dict:
    env = {**os.environ, **environment}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


_RUN = """
import json, sys
import numpy as np
{before}
from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.gpu.numpy_backend import NumpyBackend, compiled_kernels
opacity = np.full((6, 7, 8), 0.2, np.float32)
backend = NumpyBackend()
backend.open(VolumeFields(opacity, inverse_weight=np.ones_like(opacity), block=2))
summary = backend.summary((0.3, 0.2, 0.9))
kernels = compiled_kernels()
stats = None if kernels is None else kernels._sweep.stats
print(json.dumps({{"renderer": backend.renderer, "entropy": summary.entropy, "numba": "numba" in sys.modules,
                   "hits": 0 if stats is None else sum(stats.cache_hits.values()),
                   "misses": 0 if stats is None else sum(stats.cache_misses.values())}}))
"""


def test_without_numba_the_numpy_passes_run():
    blocked = _in_a_process(_RUN.format(before="sys.modules['numba'] = None  # as if not installed"))
    off = _in_a_process(_RUN.format(before=""), VIEWSEL_COMPILED="0")
    on = _in_a_process(_RUN.format(before=""))
    assert blocked["renderer"].startswith("numpy's passes (no numba: ") and not off["numba"]
    assert off["renderer"] == "numpy's passes (VIEWSEL_COMPILED=0)"
    assert on["renderer"].startswith("compiled kernels")
    assert blocked["entropy"] == off["entropy"] == pytest.approx(on["entropy"], abs=1e-5)


def test_kernels_compile_once_and_load_from_the_cache(tmp_path):
    """``NUMBA_CACHE_DIR`` moves the cache (numba's own variable): a first process compiles, the next loads."""
    first = _in_a_process(_RUN.format(before=""), NUMBA_CACHE_DIR=str(tmp_path))
    second = _in_a_process(_RUN.format(before=""), NUMBA_CACHE_DIR=str(tmp_path))
    assert first["misses"] >= 1 and first["hits"] == 0
    assert second["hits"] >= 1 and second["misses"] == 0
    assert second["entropy"] == first["entropy"]


_LOAD = """
import json
from blender_viewsel.gpu.numpy_backend import NumpyBackend, compiled_kernels, load_kernels_in_background
loading = load_kernels_in_background()
NumpyBackend()  # a backend made while they load: the same loading
loading.result()
k = compiled_kernels()
print(json.dumps({"same": load_kernels_in_background() is loading,
                  "loaded": [len(kernel.signatures) for kernel in (k._sweep, k._perspective_part, k._pair_sums)]}))
"""


def test_the_kernels_load_once_a_process_on_a_thread_of_their_own():
    """Each kernel a run calls is loaded (from the cache) by the loading thread, before any volume is opened."""
    found = _in_a_process(_LOAD)
    assert found["same"] and all(count >= 1 for count in found["loaded"]), found


def test_opening_a_volume_lays_out_its_axes_ahead_while_they_fit(monkeypatch):
    opacity, inverse = make_volume((14, 12, 10), seed=9)
    fields = VolumeFields(opacity, SPACING, inverse, 2)
    backend = NumpyBackend(2)
    backend.open(fields)
    backend.laid_out.result(timeout=120)
    assert len(backend._layouts) == 3
    one = backend._layout(0).nbytes
    monkeypatch.setattr(numpy_backend, "LAYOUT_CACHE_BYTES", one + 1)  # room for one
    backend.open(fields)
    backend.laid_out.result(timeout=120)
    assert len(backend._layouts) == 1
    _, passes = both(fields)
    assert_same(summaries(backend, VIEWS), summaries(passes, VIEWS))
    backend.close()
    assert len(backend._layouts) == 0
