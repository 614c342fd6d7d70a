"""Triangle meshes for the viewer, in NumPy: capsule parts, flat prisms for polygons, hulls for polyhedra.

Everything here is host-side geometry for drawing; nothing is traced and nothing imports viser.
A mesh is ``(vertices (V, 3) float32, faces (F, 3) int32)``.
"""

from __future__ import annotations

import numpy as np

from ..core.hull import convex_hull_faces


def cylinder(segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A unit cylinder of radius 1 from z = 0 to z = 1, open at both ends (spheres cap a link)."""
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    vertices = np.concatenate([np.c_[ring, np.zeros(segments)], np.c_[ring, np.ones(segments)]])
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = np.concatenate([np.stack([i, j, j + segments], 1), np.stack([i, j + segments, i + segments], 1)])
    return vertices.astype(np.float32), faces.astype(np.int32)


def sphere(rings: int = 8, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A unit sphere (latitude-longitude), for the joints and the capsules' caps."""
    polar = np.linspace(0.0, np.pi, rings + 1)
    azimuth = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    p, a = np.meshgrid(polar, azimuth, indexing="ij")
    vertices = np.stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), np.cos(p)], axis=-1).reshape(-1, 3)
    faces = []
    for r in range(rings):
        for s in range(segments):
            a0, a1 = r * segments + s, r * segments + (s + 1) % segments
            b0, b1 = a0 + segments, a1 + segments
            faces += [(a0, b0, a1), (a1, b0, b1)]
    return vertices.astype(np.float32), np.asarray(faces, np.int32)


def fan(polygon: list[int] | np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles of a convex polygon given as vertex indices in order."""
    return [(polygon[0], polygon[i], polygon[i + 1]) for i in range(1, len(polygon) - 1)]


def distinct(vertices: np.ndarray) -> np.ndarray:
    """(V', d) ``vertices`` without the padding (a padded polygon repeats its last vertex)."""
    vertices = np.asarray(vertices, np.float64)
    keep = [i for i in range(len(vertices)) if not any(np.allclose(vertices[i], vertices[j]) for j in range(i))]
    return vertices[keep]


def prism(polygon: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """A planar obstacle drawn as a flat prism in its plane: (V, 2) convex polygon → mesh
    from z = -thickness/2 to +thickness/2 (faces are drawn double-sided, so either winding)."""
    polygon = distinct(polygon)
    count = len(polygon)
    half = thickness / 2
    vertices = np.concatenate([np.c_[polygon, np.full(count, -half)], np.c_[polygon, np.full(count, half)]])
    ring = list(range(count))
    faces = fan(ring[::-1]) + fan([i + count for i in ring])
    for i in ring:
        j = (i + 1) % count
        faces += [(i, j, j + count), (i, j + count, i + count)]
    return vertices.astype(np.float32), np.asarray(faces, np.int32)


def hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A spatial obstacle's convex hull as a mesh: (V, 3) points (padding repeats allowed)."""
    vertices, faces = convex_hull_faces(distinct(points))
    return vertices.astype(np.float32), np.asarray([t for face in faces for t in fan(face)], np.int32)


def lift(points: np.ndarray) -> np.ndarray:
    """(..., 3) points: planar (..., 2) points put in the z = 0 plane, spatial ones as they are."""
    points = np.asarray(points, np.float32)
    if points.shape[-1] == 3:
        return points
    return np.concatenate([points, np.zeros(points.shape[:-1] + (1,), np.float32)], axis=-1)


def z_to(directions: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) turning +z onto each of (N, 3) ``directions``.

    The half-way quaternion (1 + ẑ·d, ẑ × d), normalised; a direction along -z (or of zero length,
    for a link of no length) turns about x instead of dividing by zero.
    """
    d = np.asarray(directions, np.float64)
    length = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(length > 0, d / np.where(length > 0, length, 1.0), [[0.0, 0.0, 1.0]])
    q = np.stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    flipped = norm[:, 0] < 1e-9
    q = np.where(flipped[:, None], [[0.0, 1.0, 0.0, 0.0]], q / np.where(flipped[:, None], 1.0, norm))
    return q.astype(np.float32)


def capsules(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instances of :func:`cylinder` drawing each link H_i → H_{i+1} of (n+1, 3) ``joints``:
    positions (n, 3) (the link's start), orientations (n, 4) and per-axis scales (n, 3)
    without the radius (the caller multiplies x and y by it)."""
    joints = np.asarray(joints, np.float32)
    links = joints[1:] - joints[:-1]
    lengths = np.linalg.norm(links, axis=1)
    scales = np.stack([np.ones_like(lengths), np.ones_like(lengths), lengths], axis=1)
    return joints[:-1], z_to(links), scales.astype(np.float32)
