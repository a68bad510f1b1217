# SPDX-License-Identifier: GPL-3.0-or-later
"""Candidate view directions on the unit sphere and which of them neighbour.

Samples are the centroids of a subdivided octahedron or icosahedron, projected
onto the sphere; two samples neighbour when their triangles share an edge.
A user's own directions get neighbours from their convex hull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ViewselError
from .paths import check_file, user_path

BASES = ("octahedron", "icosahedron")
BASE_FACES = {"octahedron": 8, "icosahedron": 20}
MAX_LEVEL = 5
DEFAULT_SPHERE = "octahedron:2"
# A hull facet whose plane passes closer than this to the centre spans a gap, not the sphere: even the
# coarsest tessellation (8 views) has facets at distance 1/sqrt(3) ~ 0.58.
_FLAT_FACET = 0.1


@dataclass(frozen=True)
class ViewSphere:
    """``directions`` (V, 3) unit vectors from the volume centre toward the camera.

    ``edges`` (E, 2) index pairs i < j of neighbouring samples; empty when the
    directions have no triangulation (then instability is undefined).
    """

    directions: np.ndarray
    edges: np.ndarray
    spec: str
    triangles: np.ndarray | None = None  # (V, 3, 3) the sample's spherical triangle, for maps
    vertices: np.ndarray | None = None

    @property
    def count(self) -> int:
        return len(self.directions)

    def neighbours(self) -> list[np.ndarray]:
        """For each sample, the indices of its neighbours (sorted)."""
        lists = [[] for _ in range(self.count)]
        for i, j in self.edges:
            lists[i].append(j)
            lists[j].append(i)
        return [np.array(sorted(n), dtype=np.int64) for n in lists]


def _base_solid(base: str) -> tuple[np.ndarray, np.ndarray]:
    if base == "octahedron":
        vertices = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
        faces = []
        for x in (0, 1):
            for y in (2, 3):
                for z in (4, 5):
                    faces.append((x, y, z))
        return vertices, np.array(faces)
    phi = (1 + 5**0.5) / 2
    vertices = np.array(
        [[-1, phi, 0], [1, phi, 0], [-1, -phi, 0], [1, -phi, 0], [0, -1, phi], [0, 1, phi], [0, -1, -phi],
         [0, 1, -phi], [phi, 0, -1], [phi, 0, 1], [-phi, 0, -1], [-phi, 0, 1]],
        dtype=np.float64,
    )  # fmt: skip
    faces = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    )  # fmt: skip
    return vertices / np.linalg.norm(vertices, axis=1, keepdims=True), faces


def _subdivide(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = list(map(tuple, vertices))
    index = {v: i for i, v in enumerate(vertices)}
    midpoint_of: dict[tuple[int, int], int] = {}

    def midpoint(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in midpoint_of:
            m = (np.asarray(vertices[a]) + np.asarray(vertices[b])) / 2
            m = tuple(m / np.linalg.norm(m))
            index.setdefault(m, len(vertices))
            if index[m] == len(vertices):
                vertices.append(m)
            midpoint_of[key] = index[m]
        return midpoint_of[key]

    new_faces = []
    for a, b, c in faces:
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return np.array(vertices), np.array(new_faces)


def _edges_from_faces(faces: np.ndarray) -> np.ndarray:
    """Pairs of faces that share an edge."""
    owner: dict[tuple[int, int], int] = {}
    pairs = set()
    for f, face in enumerate(faces):
        for k in range(3):
            a, b = int(face[k]), int(face[(k + 1) % 3])
            key = (min(a, b), max(a, b))
            if key in owner:
                pairs.add((min(owner[key], f), max(owner[key], f)))
            else:
                owner[key] = f
    return np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)


def tessellate(base: str = "octahedron", level: int = 2) -> ViewSphere:
    """Triangle-centroid samples of ``base`` subdivided ``level`` times (faces * 4**level views)."""
    if base not in BASES:
        raise ViewselError(f"unknown view sphere {base!r}; use one of {', '.join(BASES)}")
    if not 0 <= level <= MAX_LEVEL:
        raise ViewselError(f"view sphere level must be 0..{MAX_LEVEL}, got {level}")
    vertices, faces = _base_solid(base)
    for _ in range(level):
        vertices, faces = _subdivide(vertices, faces)
    centroids = vertices[faces].mean(axis=1)
    directions = centroids / np.linalg.norm(centroids, axis=1, keepdims=True)
    return ViewSphere(directions, _edges_from_faces(faces), f"{base}:{level}", vertices[faces], vertices)


def parse_sphere(spec: str) -> ViewSphere:
    """``octahedron:2`` or ``icosahedron:1`` (the level defaults to 0)."""
    base, _, level = spec.strip().lower().partition(":")
    try:
        level_number = int(level) if level else 0
    except ValueError:
        raise ViewselError(f"--sphere {spec!r}: level {level!r} is not an integer") from None
    return tessellate(base, level_number)


def sphere_for_view_count(views: int) -> ViewSphere:
    """The tessellation whose view count is nearest ``views`` (octahedral on a tie)."""
    counts = sorted(
        (abs(BASE_FACES[b] * 4**n - views), BASES.index(b), b, n) for b in BASES for n in range(MAX_LEVEL + 1)
    )
    smallest = min(BASE_FACES.values())
    largest = max(BASE_FACES[b] * 4**MAX_LEVEL for b in BASES)
    if views < smallest or views > largest:
        raise ViewselError(f"--views {views}: choose between {smallest} and {largest} views")
    _, _, base, level = counts[0]
    return tessellate(base, level)


def from_directions(directions: np.ndarray, source: str = "directions") -> ViewSphere:
    """A user's (V, 3) directions; neighbours from their convex hull, none if they are flat."""
    from scipy.spatial import ConvexHull, QhullError

    kind = np.asarray(directions).dtype
    if kind.kind not in "biuf":  # complex would lose its imaginary part, silently
        raise ViewselError(f"directions must be real numbers, got {kind}", source)
    array = np.asarray(directions, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) < 1:
        raise ViewselError(f"directions must be a (V, 3) array, got shape {array.shape}", source)
    if not np.all(np.isfinite(array)):
        raise ViewselError("directions contain NaN or Inf", source)
    norms = np.linalg.norm(array, axis=1)
    zero = np.flatnonzero(norms < 1e-12)
    if len(zero):
        raise ViewselError(f"{len(zero)} zero-length direction(s), first at row {zero[0]}", source)
    unit = array / norms[:, None]
    rounded = np.round(unit, 9)
    if len(np.unique(rounded, axis=0)) != len(unit):
        raise ViewselError("directions contain duplicates", source)
    edges = np.zeros((0, 2), dtype=np.int64)
    if len(unit) >= 4:
        try:
            hull = ConvexHull(unit)
            # Facets with the centre on their inner side lie on the sphere; one that spans a hole in a partial
            # set of directions (a cap, a hemisphere) passes the centre closely or on the wrong side.
            on_sphere = hull.simplices[hull.equations[:, 3] < -_FLAT_FACET]
            pairs = {(min(a, b), max(a, b)) for s in on_sphere for a, b in zip(s, np.roll(s, 1), strict=True)}
            edges = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
        except QhullError:
            pass  # coplanar directions (e.g. all on one circle): no triangulation, no instability
    return ViewSphere(unit, edges, f"file:{source}")


def load_directions(path: str) -> ViewSphere:
    path = user_path(path)
    check_file(path)
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as error:  # noqa: BLE001 - numpy raises many kinds (EOFError on an empty file)
        raise ViewselError(
            f"not a readable .npy file ({' '.join(str(error).split()) or type(error).__name__})", path
        ) from None
    if not isinstance(array, np.ndarray):
        array.close()
        raise ViewselError("expected one (V, 3) array, not an .npz archive", path)
    return from_directions(array, str(path))
