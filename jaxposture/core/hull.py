"""Convex hulls of 3-D points on the host, in NumPy: the faces of an obstacle, for the geometry and the figures."""

from __future__ import annotations

import itertools

import numpy as np

MAX_POINTS = 64  # the hull is brute force over point triples: O(n^4)


def np_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is slow on small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _polygon_2d(points: np.ndarray, tol: float) -> list[int]:
    """Indices of the strict convex hull of planar points, counter-clockwise (monotone chain)."""
    order = sorted(range(len(points)), key=lambda i: (points[i, 0], points[i, 1]))

    def turn(o, a, b):
        return (points[a, 0] - points[o, 0]) * (points[b, 1] - points[o, 1]) - (points[a, 1] - points[o, 1]) * (
            points[b, 0] - points[o, 0]
        )

    def chain(indices):
        hull: list[int] = []
        for i in indices:
            while len(hull) >= 2 and turn(hull[-2], hull[-1], i) <= tol:
                hull.pop()
            hull.append(i)
        return hull

    lower, upper = chain(order), chain(order[::-1])
    return lower[:-1] + upper[:-1]


def convex_hull_faces(vertices) -> tuple[np.ndarray, list[list[int]]]:
    """The convex hull of points as polygons: (points (n, 3) float64, faces).

    Each face is a list of indices into the points, counter-clockwise seen from outside; coplanar
    points are merged into one face and points inside faces or on edges are dropped. NumPy, for the
    host (also what plotting needs). Brute force over point triples: every plane through three
    points with all points on one side is a face, identified by the set of points on it.

    Raises:
      ValueError: a wrong shape, a non-finite coordinate, too few or too many points, or points
        that are (nearly) coplanar.
    """
    points = np.asarray(vertices, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"polyhedron vertices must have shape (n, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("polyhedron vertices must be finite")
    if not 4 <= len(points) <= MAX_POINTS:
        raise ValueError(f"a polyhedron needs 4 to {MAX_POINTS} points, got {len(points)}")
    centred = points - points.mean(axis=0)
    scale = float(np.max(np.abs(centred)))
    singular = np.linalg.svd(centred, compute_uv=False)
    if scale == 0 or singular[2] <= 1e-9 * singular[0]:
        raise ValueError("polyhedron points are coplanar (or coincident): the solid has no volume")
    tol = 1e-9 * scale

    triples = np.array(list(itertools.combinations(range(len(points)), 3)))
    a, b, c = centred[triples[:, 0]], centred[triples[:, 1]], centred[triples[:, 2]]
    normal = np_cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    keep = length > 1e-9 * scale * scale
    normal, a = normal[keep] / length[keep, None], a[keep]
    height = centred @ normal.T - np.sum(a * normal, axis=1)  # (n, triples): signed plane distance
    planes: dict[frozenset, np.ndarray] = {}
    for sign in (1.0, -1.0):
        for column in np.flatnonzero(np.all(sign * height <= tol, axis=0)):  # supporting planes
            on_plane = frozenset(np.flatnonzero(np.abs(height[:, column]) <= tol))
            planes.setdefault(on_plane, sign * normal[column])

    faces = []
    for on_plane, outward in planes.items():
        members = np.array(sorted(on_plane))
        helper = np.array([1.0, 0.0, 0.0] if abs(outward[0]) < 0.9 else [0.0, 1.0, 0.0])
        u = np_cross(outward, helper)
        u /= np.linalg.norm(u)
        w = np_cross(outward, u)  # (u, w, outward) right-handed: counter-clockwise from outside
        planar = np.stack([centred[members] @ u, centred[members] @ w], axis=1)
        ring = [int(members[i]) for i in _polygon_2d(planar, tol * scale)]
        if len(ring) >= 3:
            faces.append(ring)

    edge_uses: dict[tuple[int, int], int] = {}
    for ring in faces:
        for i, j in zip(ring, ring[1:] + ring[:1]):
            key = (min(i, j), max(i, j))
            edge_uses[key] = edge_uses.get(key, 0) + 1
    corners = {i for ring in faces for i in ring}
    euler = len(corners) - len(edge_uses) + len(faces)
    if any(uses != 2 for uses in edge_uses.values()) or euler != 2:
        raise ValueError("polyhedron points are too nearly coplanar to build a consistent hull")
    return points, faces
