# SPDX-License-Identifier: GPL-3.0-or-later
"""Perspective views (an ``Eye``) on each GL backend against the numpy reference, within 1e-4 (small volumes:
llvmpipe is slow)."""

from __future__ import annotations

import numpy as np
import pytest
from test_parity import SPACING, _Flaky, make_volume

from blender_viewsel.core.backend import VolumeFields
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.visibility import Eye
from blender_viewsel.gpu import NumpyBackend

SHAPE = (13, 17, 11)
# Near and far, on every side, and one only past a face across its most parallel axis (z is level with it).
EYES = [
    Eye((0.3, 0.5, 0.8), 18.0),
    Eye((-0.9, 0.2, 0.1), 14.0),
    Eye((0.1, -0.2, -1.0), 9.0),
    Eye((0.0, 1.0, 0.0), 400.0),
    Eye((0.7, 0.0, 0.71), 9.2),
]


def both(gl_backend, block=1, samples=None):
    opacity, inverse = make_volume(SHAPE, seed=4)
    fields = VolumeFields(opacity, SPACING, inverse, block=block, samples=samples)
    gl_backend.open(fields)
    reference = NumpyBackend(threads=1)
    reference.open(fields)
    return reference


def test_perspective_visibility_matches_numpy(gl_backend):
    reference = both(gl_backend)
    for eye in EYES:
        got, want = gl_backend.visibility(eye), reference.visibility(eye)
        assert np.abs(got - want).max() <= 1e-4, eye


@pytest.mark.parametrize("block", [1, 4])
def test_perspective_summaries_match_numpy_beside_orthographic_ones(gl_backend, block):
    samples = np.array([0, 17, 300, 1200, 2000])
    reference = both(gl_backend, block, samples)
    views = [*EYES, np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])]
    for view, g, w in zip(views, gl_backend.summaries(views), reference.summaries(views), strict=True):
        assert abs(g.entropy - w.entropy) <= 1e-4, view
        np.testing.assert_allclose(g.atom_mass, w.atom_mass, rtol=1e-4, atol=1e-6 * w.atom_mass.max())
        np.testing.assert_allclose(g.sample_mass, w.sample_mass, rtol=1e-4, atol=1e-7)


def test_a_camera_inside_the_box_is_refused_on_the_gpu_too(gl_backend):
    both(gl_backend)
    with pytest.raises(ViewselError, match="inside the volume's box"):
        gl_backend.visibility(Eye((0.0, 0.0, 1.0), 2.0))


def test_select_backend_hands_perspective_views_to_numpy_where_the_backend_cannot(monkeypatch):
    from blender_viewsel import gpu

    flaky = _Flaky(good=1000)
    monkeypatch.setattr(gpu, "_GPU_STARTERS", {"moderngl": lambda asked: flaky})
    warnings = []
    backend, reason = gpu.select_backend("moderngl", perspective=True, log=warnings.append)
    assert backend.name == "numpy" and flaky.closed
    note = "the flaky backend has no perspective visibility: numpy scores the views"
    assert reason.endswith(note) and warnings == [f"warning: {note}"]
    kept, _ = gpu.select_backend("moderngl", log=warnings.append)  # orthographic: it stays
    assert kept.name == "flaky"


def test_the_core_refuses_perspective_views_of_a_backend_that_cannot_see_them():
    from blender_viewsel.core.pipeline import evaluate, run
    from blender_viewsel.core.settings import ExploreOptions, Settings
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.view_sphere import parse_sphere
    from blender_viewsel.core.volume import VolumeData

    opacity, _ = make_volume((8, 9, 10))
    explore = ExploreOptions(projection="perspective")
    volume = VolumeData(opacity, source="random.npy")
    tf, sphere = parse_transfer_function("ramp"), parse_sphere("octahedron:1")
    with pytest.raises(ViewselError, match="the flaky backend has no perspective visibility"):
        run(evaluate(volume, tf, sphere, _Flaky(good=1000), Settings(partitions=2), explore=explore))
