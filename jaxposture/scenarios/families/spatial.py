"""Seeded families of random 3-D scenes: spatial arms among convex polyhedra, static or closing in.

The spatial counterpart of :mod:`.planar`, with the same families and rules: every scene
is valid (initial pose clear, the end-effector path clear of every obstacle and within reach, the
two base links clear, since Sect. 3 gives them no avoidance), and a family stacks into one batch.

* ``clutter3d``: static polyhedra scattered round the arm's body;
* ``corridor3d``: static polyhedra close either side of the body, the path turning little;
* ``crossing3d``: a third of the polyhedra start beside the arm and close in on its body.

Each polyhedron is the hull of 6–10 points on a jittered sphere about its centre, so it lies in
that sphere: the host-side validity checks use the sphere (a conservative gap), not the hull.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from .. import spatial
from ..schema import Scenario, polyline_targets

FAMILIES = ("clutter3d", "corridor3d", "crossing3d")


def _segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    d = b - a
    t = np.clip(np.dot(p - a, d) / max(np.dot(d, d), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * d)))


def _rotation(angle1: float, angle2: float) -> np.ndarray:
    c1, s1, c2, s2 = np.cos(angle1), np.sin(angle1), np.cos(angle2), np.sin(angle2)
    return np.array([[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
        [[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]]
    )


def _chain(lengths: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(n+1, 3) joints of the arm based at the origin (Eq. 16, as scenarios.spatial.joint_positions)."""
    frame, points = np.eye(3), [np.zeros(3)]
    for length, (a1, a2) in zip(lengths, angles):
        frame = frame @ _rotation(a1, a2)
        points.append(points[-1] + length * frame[:, 2])
    return np.stack(points)


def _arm(rng: np.random.Generator, n: int, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Link lengths tapering 3 : 1 and angles (n, 2) [rad]: the first joint tilts the arm 35–60°
    off vertical, every later one bends it further by 60–110° in all, twisting a little."""
    ratios = np.linspace(3.0, 1.0, n) * rng.uniform(0.85, 1.15, n)
    lengths = reach * ratios / ratios.sum()
    bend = rng.uniform(60, 110) / (n - 1)
    twist = rng.uniform(-20, 20, n - 1)
    first = [rng.uniform(-180, 180), rng.uniform(35, 60)]
    angles = np.concatenate([[first], np.stack([twist, bend * rng.uniform(0.5, 1.5, n - 1)], 1)])
    return lengths, np.radians(angles)


def _rotations(angle1: np.ndarray, angle2: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations of :func:`_rotation`, one per element of the angles' shape."""
    c1, s1, c2, s2 = np.cos(angle1), np.sin(angle1), np.cos(angle2), np.sin(angle2)
    zero, one = np.zeros_like(c1), np.ones_like(c1)
    about_z = np.stack([c1, -s1, zero, s1, c1, zero, zero, zero, one], -1).reshape(c1.shape + (3, 3))
    about_y = np.stack([c2, zero, s2, zero, one, zero, -s2, zero, c2], -1).reshape(c1.shape + (3, 3))
    return about_z @ about_y


def _tracker_poses(
    lengths: np.ndarray, angles: np.ndarray, targets: np.ndarray, every: int = 20, max_step: float = np.radians(2.0)
) -> np.ndarray:
    """(S, K, n+1, 3) joints every ``every`` steps of the plain pseudoinverse tracker on ``targets``
    (S, T, 3) for S arms at once (closed loop, dead-beat, the step scaled to |Δθ_i| ≤ max_step),
    without obstacles: where the arm's body goes when nothing steers it. Host-side NumPy, so
    scenes do not depend on JAX's settings; batched over the arms, since a Python loop per arm was
    most of the time a 3-D family took to make."""
    theta = angles.copy()
    scenes, n = lengths.shape
    eye = np.broadcast_to(np.eye(3), (scenes, 3, 3))
    poses = []
    for k in range(targets.shape[1] - 1):
        # The frames once per step: before each joint (its world axes, Eq. 15, as
        # spatial.kinematics.joint_axes) and after it (the link's direction, as _chain).
        turns = _rotations(theta[..., 0], theta[..., 1])
        c, s = np.cos(theta[..., 0]), np.sin(theta[..., 0])
        frame, axes, points = eye, [], [np.zeros((scenes, 3))]
        for i in range(n):
            axes += [frame[:, :, 2], -s[:, i, None] * frame[:, :, 0] + c[:, i, None] * frame[:, :, 1]]
            frame = frame @ turns[:, i]
            points.append(points[-1] + lengths[:, i, None] * frame[:, :, 2])
        joints = np.stack(points, 1)
        if k % every == 0:
            poses.append(joints)
        lever = np.repeat(joints[:, -1:] - joints[:, :-1], 2, axis=1)  # each joint's two axes share a lever
        J = np.ascontiguousarray(np.swapaxes(np.cross(np.stack(axes, 1), lever), 1, 2))  # (S, 3, 2n)
        motion = targets[:, k + 1] - joints[:, -1]
        Jt = np.swapaxes(J, 1, 2)
        step = (Jt @ np.linalg.solve(J @ Jt + 1e-6 * np.eye(3), motion[..., None]))[..., 0]
        step *= np.minimum(1.0, max_step / np.maximum(np.max(np.abs(step), axis=1), 1e-300))[:, None]
        theta = theta + step.reshape(theta.shape)
    return np.stack(poses, 1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _path(rng: np.random.Generator, joints: np.ndarray, reach: float, family: str) -> np.ndarray:
    """Four segments from the tip, between 0.4 and 0.9 of the reach from the base."""
    points = [joints[-1]]
    heading = _unit(joints[-2] - joints[-1])  # back along the last link
    spread = 0.35 if family == "corridor3d" else 0.9
    for _ in range(4):
        for _attempt in range(50):
            direction = _unit(heading + spread * rng.normal(size=3) / np.sqrt(3))
            p = points[-1] + rng.uniform(0.8, 2.0) * direction
            if 0.4 * reach < np.linalg.norm(p - joints[0]) < 0.9 * reach:
                points.append(p)
                heading = direction
                break
        else:
            points.append(points[-1])
    return np.asarray(points)


def _clear(centre, radius, joints, waypoints, base_links_gap=1.0, arm_gap=0.35, path_gap=0.6) -> bool:
    """Whether the sphere (centre, radius), and so the polyhedron inside it, keeps its gaps."""
    for i in range(len(joints) - 1):
        if _segment_point_distance(joints[i], joints[i + 1], centre) - radius < (base_links_gap if i < 2 else arm_gap):
            return False
    return all(
        _segment_point_distance(a, b, centre) - radius >= path_gap for a, b in zip(waypoints[:-1], waypoints[1:])
    )


def _polyhedron(rng: np.random.Generator, centre: np.ndarray, radius: float) -> np.ndarray:
    """6–10 points on a sphere of ``radius`` about ``centre``, jittered inward by up to 25 %."""
    count = int(rng.integers(6, 11))
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return centre + radius * rng.uniform(0.75, 1.0, (count, 1)) * directions


def make_scene(
    family: str,
    seed: int,
    num_links: int = 10,
    num_obstacles: int = 8,
    reach: float = 20.0,
    steps: int = 400,
    safe_distance: float = 0.7,
) -> Scenario:
    """One valid random 3-D scene of ``family`` (see :data:`FAMILIES`), reproducible from ``seed``."""
    return make_scenes(family, [seed], num_links, num_obstacles, reach, steps, safe_distance)[0]


def make_scenes(
    family: str,
    seeds: Iterable[int],
    num_links: int = 10,
    num_obstacles: int = 8,
    reach: float = 20.0,
    steps: int = 400,
    safe_distance: float = 0.7,
) -> list[Scenario]:
    """The scenes of :func:`make_scene` for each of ``seeds``, their trackers run as one batch."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} (valid: {', '.join(FAMILIES)})")
    starts = []
    for seed in seeds:
        rng = np.random.default_rng([100 + FAMILIES.index(family), num_links, seed])
        lengths, angles = _arm(rng, num_links, reach)
        joints = _chain(lengths, angles)
        waypoints = _path(rng, joints, reach, family)
        starts.append((seed, rng, lengths, angles, joints, waypoints, polyline_targets(waypoints, steps)))
    if not starts:
        return []
    _, _, lengths, angles, _, _, targets = zip(*starts)
    poses = _tracker_poses(np.stack(lengths), np.stack(angles), np.stack(targets))
    return [
        _place_obstacles(
            family, seed, rng, lengths, angles, joints, waypoints, swept, num_obstacles, steps, safe_distance
        )
        for (seed, rng, lengths, angles, joints, waypoints, _), swept in zip(starts, poses[:, poses.shape[1] // 4 :])
    ]  # each swept from a quarter of the episode on


def _place_obstacles(
    family, seed, rng, lengths, angles, joints, waypoints, swept, num_obstacles, steps, safe_distance
) -> Scenario:
    """The scene: obstacles drawn from ``rng`` round the arm's body at the start and along ``swept``."""
    num_links = len(lengths)
    dt = 0.01
    duration = steps * dt
    obstacles: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []  # points, velocity, centre, radius
    tries = 0
    while len(obstacles) < num_obstacles and tries < 400:
        tries += 1
        size = rng.uniform(0.5, 1.1)
        # Half the obstacles are round the body where it starts, half round where the plain
        # tracker takes it later (as the planar families' arms fold onto theirs).
        in_the_way = tries % 2 == 0
        pose = swept[rng.integers(len(swept))] if in_the_way else joints
        link = rng.integers(2, num_links)
        along = pose[link] + rng.uniform(0, 1) * (pose[link + 1] - pose[link])
        axis = _unit(pose[link + 1] - pose[link])
        normal = rng.normal(size=3)
        normal = _unit(normal - np.dot(normal, axis) * axis)  # a random direction off the link
        velocity = np.zeros(3)
        if in_the_way:
            centre = along + (size + rng.uniform(-0.3, 0.6)) * normal
        elif family == "corridor3d":
            centre = along + (size + rng.uniform(0.9, 1.5)) * normal
        elif family == "crossing3d" and len(obstacles) < max(1, num_obstacles // 3):
            # Starts beside the link and closes in on it, ending about level with where the link
            # started (as in the planar crossing family).
            gap = size + rng.uniform(2.0, 3.0)
            end_gap = size + rng.uniform(-0.2, 0.4)
            velocity = (-(gap - end_gap) * normal + axis * rng.uniform(-1.5, 1.5)) / duration
            centre = along + gap * normal
        else:
            centre = along + (size + rng.uniform(0.6, 2.5)) * normal
        if not _clear(centre, size, joints, waypoints):
            continue
        if np.any(velocity) and not all(
            _clear(centre + t * velocity, size, joints[:3], waypoints, arm_gap=0.0) for t in np.linspace(0, duration, 9)
        ):
            continue
        if any(np.linalg.norm(centre - c) < size + r for _, _, c, r in obstacles):
            continue
        obstacles.append((_polyhedron(rng, centre, size), velocity, centre, size))
    data = {
        "name": f"{family}-{num_links}-{seed}",
        "arm": {
            "dimension": 3,
            "lengths": lengths.tolist(),
            "base": [0.0, 0.0, 0.0],
            "initial_angles_deg": np.degrees(angles).tolist(),
        },
        "controller": {"safe_distance": safe_distance},
        "path": {"waypoints": waypoints.tolist(), "steps": steps},
        "simulation": {"dt": dt},
        "obstacles": [{"vertices": p.tolist(), "velocity": v.tolist()} for p, v, _, _ in obstacles],
    }
    return spatial.parse(data)
