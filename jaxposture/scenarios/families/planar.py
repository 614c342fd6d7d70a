"""Seeded families of random planar scenes for measuring controllers: clutter, corridors, crossings.

Every scene is valid (initial pose clear of obstacles, the end-effector path clear of them and
within reach, the base links clear, since Sect. 3 gives them no avoidance).
"""

from __future__ import annotations

import numpy as np

from .. import planar
from ..planar import Polygon
from ..schema import Scenario

FAMILIES = ("clutter", "corridor", "crossing")


def _convex_polygon(rng: np.random.Generator, centre: np.ndarray, radius: float, vertices: int) -> np.ndarray:
    """A convex polygon of ``vertices`` corners on a jittered circle, counter-clockwise."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, vertices))
    angles = np.linspace(0, 2 * np.pi, vertices, endpoint=False) * 0.5 + angles * 0.5
    angles = np.sort(angles % (2 * np.pi))
    r = radius * rng.uniform(0.75, 1.0, vertices)
    pts = centre[None, :] + np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1)
    return _hull(pts)


def _cross2(u, v) -> float:
    return u[0] * v[1] - u[1] * v[0]


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (monotone chain), counter-clockwise, no repeated or collinear vertices."""
    pts = sorted(map(tuple, points))

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _cross2(np.subtract(out[-1], out[-2]), np.subtract(p, out[-2])) <= 1e-12:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1])


def _segment_polygon_gap(a: np.ndarray, b: np.ndarray, poly: np.ndarray) -> float:
    """Host-side distance between segment [a, b] and a convex polygon (0 when they meet)."""
    edges = np.roll(poly, -1, axis=0) - poly
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    inside = lambda p: np.all(cross(edges, p[None] - poly) >= 0)
    if inside(a) or inside(b):
        return 0.0
    best = np.inf
    for v, e in zip(poly, edges):
        w = v + e
        d1, d2 = b - a, e
        den = cross(d1, d2)
        if den != 0:
            s, t = cross(v - a, d2) / den, cross(v - a, d1) / den
            if 0 <= s <= 1 and 0 <= t <= 1:
                return 0.0
        for p, q0, q1 in ((a, v, w), (b, v, w), (v, a, b), (w, a, b)):
            d = q1 - q0
            t = np.clip(np.dot(p - q0, d) / max(np.dot(d, d), 1e-300), 0, 1)
            best = min(best, float(np.linalg.norm(p - (q0 + t * d))))
    return best


def _chain(lengths: np.ndarray, angles: np.ndarray, base: np.ndarray) -> np.ndarray:
    phi = np.cumsum(angles)
    return np.concatenate([base[None], base + np.cumsum(lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1), 0)])


def _arm(rng: np.random.Generator, n: int, reach: float) -> tuple[np.ndarray, np.ndarray]:
    ratios = np.linspace(3.0, 1.0, n) * rng.uniform(0.85, 1.15, n)
    lengths = reach * ratios / ratios.sum()
    bend = rng.uniform(60, 110) / (n - 1)  # the arm curls by 60–110° in all, so the tip has room
    angles = np.concatenate([[rng.uniform(40, 75)], -bend * rng.uniform(0.5, 1.5, n - 1)])
    return lengths, np.radians(angles)


def _path(rng, joints, reach, family):
    """Four segments from the tip, inside 0.85 of the reach and outside 0.45 of it."""
    tip = joints[-1]
    points = [tip]
    heading = np.arctan2(*(joints[-2] - joints[-1])[::-1])  # back along the last link
    for _ in range(4):
        for _attempt in range(50):
            turn = rng.uniform(-0.9, 0.9) if family != "corridor" else rng.uniform(-0.35, 0.35)
            direction = heading + turn
            length = rng.uniform(0.8, 2.0)
            p = points[-1] + length * np.array([np.cos(direction), np.sin(direction)])
            if 0.4 * reach < np.linalg.norm(p - joints[0]) < 0.9 * reach:
                points.append(p)
                heading = direction
                break
        else:
            points.append(points[-1])
    return np.asarray(points)


def _clear(poly, joints, waypoints, base_links_gap=1.0, arm_gap=0.35, path_gap=0.6) -> bool:
    for i in range(len(joints) - 1):
        gap = _segment_polygon_gap(joints[i], joints[i + 1], poly)
        if gap < (base_links_gap if i < 2 else arm_gap):
            return False
    return all(_segment_polygon_gap(a, b, poly) >= path_gap for a, b in zip(waypoints[:-1], waypoints[1:]))


def make_scene(
    family: str,
    seed: int,
    num_links: int = 10,
    num_obstacles: int = 8,
    reach: float = 20.0,
    steps: int = 400,
    safe_distance: float = 0.7,
) -> Scenario:
    """One valid random planar scene of ``family`` (see :data:`FAMILIES`), reproducible from ``seed``."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} (valid: {', '.join(FAMILIES)})")
    rng = np.random.default_rng([FAMILIES.index(family), num_links, seed])
    lengths, angles = _arm(rng, num_links, reach)
    base = np.zeros(2)
    joints = _chain(lengths, angles, base)
    waypoints = _path(rng, joints, reach, family)
    dt = 0.01
    duration = steps * dt
    polygons: list[Polygon] = []
    tries = 0
    while len(polygons) < num_obstacles and tries < 400:
        tries += 1
        size = rng.uniform(0.5, 1.1)
        link = rng.integers(2, num_links)
        along = joints[link] + rng.uniform(0, 1) * (joints[link + 1] - joints[link])
        d = joints[link + 1] - joints[link]
        normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        velocity = np.zeros(2)
        if family == "corridor":
            offset = rng.choice([-1, 1]) * (size + rng.uniform(0.9, 1.5))
            centre = along + offset * normal
        elif family == "crossing" and len(polygons) < max(1, num_obstacles // 3):
            # Starts beside the arm and closes in on its body during the episode, ending about
            # level with where the link started (a polygon that crossed the whole arm would cut
            # the chain from base to tip, which no controller can avoid).
            side = rng.choice([-1, 1])
            gap = size + rng.uniform(2.0, 3.0)
            end_gap = size + rng.uniform(-0.2, 0.4)
            along_arm = d / np.linalg.norm(d) * rng.uniform(-1.5, 1.5)
            velocity = (-side * (gap - end_gap) * normal + along_arm) / duration
            centre = along + side * gap * normal
        else:
            centre = along + rng.choice([-1, 1]) * (size + rng.uniform(0.6, 2.5)) * normal
        poly = _convex_polygon(rng, centre, size, int(rng.integers(3, 9)))
        if not np.all(velocity == 0):
            # Must stay off the path at every step and off the start pose.
            samples = [poly + t * velocity for t in np.linspace(0, duration, 9)]
            if not _clear(poly, joints, waypoints) or not all(
                _clear(p, joints[:3], waypoints, arm_gap=0.0) for p in samples
            ):
                continue
        elif not _clear(poly, joints, waypoints):
            continue
        if any(_segment_polygon_gap(q.vertices[0], q.vertices[0], poly) == 0 for q in polygons):
            continue
        polygons.append(Polygon(poly, velocity))
    data = {
        "name": f"{family}-{num_links}-{seed}",
        "arm": {"lengths": lengths.tolist(), "base": base.tolist(), "initial_angles_deg": np.degrees(angles).tolist()},
        "controller": {"safe_distance": safe_distance},
        "path": {"waypoints": waypoints.tolist(), "steps": steps},
        "simulation": {"dt": dt},
        "obstacles": [{"vertices": p.vertices.tolist(), "velocity": p.velocity.tolist()} for p in polygons],
    }
    return planar.parse(data)
