# SPDX-License-Identifier: GPL-3.0-or-later
"""View sphere tessellations, their neighbour graphs, and user direction files."""

from __future__ import annotations

import re

import numpy as np
import pytest

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.view_sphere import (
    from_directions,
    load_directions,
    parse_sphere,
    sphere_for_view_count,
    tessellate,
)

SPHERES = [("octahedron", n) for n in range(4)] + [("icosahedron", n) for n in range(4)]


def angles(directions: np.ndarray) -> np.ndarray:
    a = np.arccos(np.clip(directions @ directions.T, -1.0, 1.0))
    np.fill_diagonal(a, np.inf)
    return a


@pytest.mark.parametrize("base,level", SPHERES)
def test_counts_and_unit_length(base, level):
    sphere = tessellate(base, level)
    faces = {"octahedron": 8, "icosahedron": 20}[base]
    assert sphere.count == faces * 4**level
    assert sphere.directions.shape == (sphere.count, 3)
    np.testing.assert_allclose(np.linalg.norm(sphere.directions, axis=1), 1.0, atol=1e-12)
    assert sphere.spec == f"{base}:{level}"
    # No two samples coincide, and the samples are balanced about the centre.
    assert angles(sphere.directions).min() > 1e-3
    np.testing.assert_allclose(sphere.directions.mean(axis=0), 0.0, atol=1e-9)


@pytest.mark.parametrize("base,level", SPHERES)
def test_three_symmetric_neighbours_each_among_the_nearest(base, level):
    sphere = tessellate(base, level)
    neighbours = sphere.neighbours()
    assert len(neighbours) == sphere.count
    assert all(len(n) == 3 for n in neighbours)
    for i, n in enumerate(neighbours):
        assert i not in n
        for j in n:
            assert i in neighbours[j]
    edges = sphere.edges
    assert edges.shape == (3 * sphere.count // 2, 2)
    assert np.all(edges[:, 0] < edges[:, 1])
    assert len({tuple(e) for e in edges.tolist()}) == len(edges)
    a = angles(sphere.directions)
    third_nearest = np.sort(a, axis=1)[:, 2]
    for i, n in enumerate(neighbours):
        assert np.all(a[i, n] <= third_nearest[i] + 1e-9), f"sample {i}: a neighbour is not among the 3 nearest"


@pytest.mark.parametrize("spec", ["octahedron:2", "icosahedron:2"])
def test_near_uniform_spacing(spec):
    nearest = angles(parse_sphere(spec).directions).min(axis=1)
    assert nearest.max() / nearest.min() < 2.0


def test_parse_sphere_defaults_and_errors():
    assert parse_sphere("icosahedron").count == 20
    assert parse_sphere(" Octahedron:1 ").count == 32
    for bad in ("cube:1", "octahedron:x", "octahedron:-1", "octahedron:9", ""):
        with pytest.raises(ViewselError):
            parse_sphere(bad)


def test_sphere_for_view_count():
    assert sphere_for_view_count(128).spec == "octahedron:2"
    assert sphere_for_view_count(80).spec == "icosahedron:1"
    assert sphere_for_view_count(100).spec == "icosahedron:1"
    assert sphere_for_view_count(8).spec == "octahedron:0"
    assert sphere_for_view_count(300).spec == "icosahedron:2"


@pytest.mark.parametrize("views", [0, -5, 10**7])
def test_sphere_for_view_count_refuses_nonsense(views):
    with pytest.raises(ViewselError, match="--views"):
        sphere_for_view_count(views)


# ----------------------------------------------------------------------------- user directions


def test_from_directions_normalises_and_keeps_order():
    d = np.array([[2.0, 0, 0], [0, -3.0, 0], [0, 0, 0.5], [-1.0, -1.0, -1.0]])
    sphere = from_directions(d, "mine.npy")
    np.testing.assert_allclose(np.linalg.norm(sphere.directions, axis=1), 1.0)
    np.testing.assert_allclose(sphere.directions[3], -np.ones(3) / np.sqrt(3))
    assert "mine.npy" in sphere.spec


@pytest.mark.parametrize(
    "array,match",
    [
        (np.zeros((4, 2)), "shape"),
        (np.zeros((3,)), "shape"),
        (np.zeros((0, 3)), "shape"),
        (np.ones((2, 3, 1)), "shape"),
        (np.array([[1.0, 0, 0], [0, 0, 0], [0, 1.0, 0]]), "zero"),
        (np.array([[1.0, 0, 0], [np.nan, 0, 1.0]]), "NaN"),
        (np.array([[1.0, 0, 0], [np.inf, 0, 1.0]]), "Inf"),
        (np.array([[1.0, 0, 0], [0, 1.0, 0], [2.0, 0, 0]]), "duplicate"),
    ],
)
def test_from_directions_errors_name_the_file(array, match):
    with pytest.raises(ViewselError, match=match) as info:
        from_directions(array, "views/mine.npy")
    assert "views/mine.npy" in str(info.value)


def test_directions_on_one_circle_have_no_edges():
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    great = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    assert from_directions(great, "circle.npy").edges.shape == (0, 2)
    small = np.stack([np.cos(t), np.sin(t), np.full_like(t, 0.5)], axis=1)
    sphere = from_directions(small, "ring.npy")
    assert sphere.edges.shape == (0, 2)
    assert all(len(n) == 0 for n in sphere.neighbours())


def test_convex_set_gets_hull_neighbours():
    octahedron = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    sphere = from_directions(octahedron, "oct.npy")
    assert len(sphere.edges) == 12
    for i, n in enumerate(sphere.neighbours()):
        antipode = int(np.argmin(octahedron @ octahedron[i]))
        assert len(n) == 4 and antipode not in n and i not in n
    tetra = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    assert len(from_directions(tetra, "t.npy").edges) == 6


def test_few_directions_have_no_edges():
    sphere = from_directions(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), "three.npy")
    assert sphere.count == 3 and len(sphere.edges) == 0


def test_load_directions(tmp_path):
    path = tmp_path / "dirs.npy"
    np.save(path, tessellate("octahedron", 1).directions * 3)
    sphere = load_directions(str(path))
    assert sphere.count == 32 and len(sphere.edges) > 0
    with pytest.raises(ViewselError, match="no such file") as info:
        load_directions(str(tmp_path / "missing.npy"))
    assert "missing.npy" in str(info.value)
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"not numpy")
    with pytest.raises(ViewselError) as info:
        load_directions(str(junk))
    assert "junk.npy" in str(info.value)
    bad = tmp_path / "flat.npy"
    np.save(bad, np.ones((5, 2)))
    with pytest.raises(ViewselError, match="shape") as info:
        load_directions(str(bad))
    assert "flat.npy" in str(info.value)


def test_view_count_range_in_the_message_is_the_range_accepted():
    with pytest.raises(ViewselError) as info:
        sphere_for_view_count(0)
    low, high = (int(v) for v in re.search(r"between (\d+) and (\d+)", str(info.value)).groups())
    sphere_for_view_count(low)
    sphere_for_view_count(high)
    for outside in (low - 1, high + 1):
        with pytest.raises(ViewselError):
            sphere_for_view_count(outside)


def test_a_cap_of_directions_links_only_nearby_views():
    """Directions from one side only (say, none from below): the hull's flat base is not a neighbourhood."""
    d = tessellate("octahedron", 2).directions
    cap = d[d[:, 2] > 0.2]
    sphere = from_directions(cap, "cap.npy")
    assert len(sphere.edges) > 0
    nearest = angles(cap).min(axis=1).max()
    i, j = sphere.edges.T
    edge_angles = np.arccos(np.clip(np.sum(cap[i] * cap[j], axis=1), -1.0, 1.0))
    assert edge_angles.max() < 3 * nearest, f"an edge spans {np.degrees(edge_angles.max()):.0f} degrees"
