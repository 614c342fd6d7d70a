"""3-D scenario files (``[arm] dimension = 3``) → validated NumPy data → pytrees.

The spatial counterpart of :mod:`.planar`; :mod:`jaxposture.scenarios` picks one by the file's
``dimension``. The file has the planar keys, with 3-D values:

* ``[arm] initial_angles_deg = [[θ_11, θ_12], …]``: per joint R_z(θ_i1) R_y(θ_i2) (Eq. 16),
  degrees; ``base = [x, y, z]`` (default the origin); optional
  ``joint_limits_deg = [[[lo_1, hi_1], [lo_2, hi_2]], …]``;
* ``[path] waypoints = [[x, y, z], …]``;
* ``[[obstacles]] vertices = [[x, y, z], …]``: at least 4 points, not coplanar, whose convex
  hull is the obstacle (prepared here, once); ``velocity = [vx, vy, vz]`` (default 0).

``controller.method`` is any registered method with a spatial z function. Every refusal is a
:class:`~jaxposture.scenarios.schema.ConfigError` of one line naming the key, raised before anything is traced.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from ..scene import Scene
from ..spatial.geometry import Polyhedron, prepare_polyhedron
from ..spatial.kinematics import SpatialArm
from ..spatial.obstacles import hull_sizes, spatial_obstacles
from .schema import (
    SCHEMA,
    ConfigError,
    Scenario,
    array,
    check_controller,
    check_dt,
    check_keys,
    check_lengths,
    check_reach,
    check_start,
    check_title,
    check_waypoints,
    default_dtype,
    number,
    obstacle_entries,
    positive,
)

ORIGIN = [0.0, 0.0, 0.0]


@dataclasses.dataclass(frozen=True)
class SpatialObstacle:
    """One [[obstacles]] entry: its convex hull and velocity (NumPy, float64)."""

    vertices: np.ndarray  # (V, 3) the hull's corners (points inside it dropped)
    velocity: np.ndarray  # (3,)
    hull: Polyhedron  # prepared by spatial.geometry.prepare_polyhedron


@dataclasses.dataclass(frozen=True)
class SpatialScenario(Scenario):
    """A validated 3-D scenario, in NumPy (float64); the fields of :class:`~.schema.Scenario` with

    base (3,), initial_angles (n, 2) [rad], waypoints (W, 3), obstacles a tuple of
    :class:`SpatialObstacle`, joint_limits (n, 2, 2) [rad] or None; targets() is (steps+1, 3).
    """

    dimension: ClassVar[int] = 3


def rotation(angle1: float, angle2: float) -> np.ndarray:
    """(3, 3) R_z(θ_1) R_y(θ_2) of Eq. (16), in NumPy (host-side, before anything is traced)."""
    c1, s1, c2, s2 = np.cos(angle1), np.sin(angle1), np.cos(angle2), np.sin(angle2)
    rz = np.array([[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
    return rz @ ry


def joint_positions(lengths: np.ndarray, base: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(n+1, 3) H_1 … H_{n+1} of a spatial arm for angles (n, 2) [rad], in NumPy."""
    frame, points = np.eye(3), [np.asarray(base, float)]
    for length, (a1, a2) in zip(lengths, angles):
        frame = frame @ rotation(a1, a2)
        points.append(points[-1] + length * frame[:, 2])
    return np.stack(points)


def _inside(point: np.ndarray, hull: Polyhedron) -> bool:
    """Whether ``point`` is in the closed solid: on or behind every face plane, the plane of
    outward normal n being where n · x is largest over the corners."""
    normals, corners = np.asarray(hull.normals), np.asarray(hull.vertices)
    height = normals @ point - np.max(corners @ normals.T, axis=0)
    scale = max(1.0, float(np.max(np.abs(corners))))
    return bool(np.all(height <= 1e-9 * scale))


def _joint_limits(arm: dict, angles: np.ndarray) -> np.ndarray | None:
    if arm.get("joint_limits_deg") is None:
        return None
    n = angles.shape[0]
    limits = np.radians(array(arm["joint_limits_deg"], "arm.joint_limits_deg", (n, 2, 2)))
    for i in range(n):
        for g in range(2):
            low, high = limits[i, g]
            if not low < high:
                raise ConfigError(
                    f"arm.joint_limits_deg[{i}][{g}]: the lower bound must be below the upper, "
                    f"got {np.degrees([low, high]).tolist()}"
                )
            if not low <= angles[i, g] <= high:
                raise ConfigError(
                    f"arm.initial_angles_deg[{i}][{g}]: {np.degrees(angles[i, g]):g}° is outside its joint "
                    f"limits {np.degrees([low, high]).tolist()}"
                )
    return limits


def parse(data: dict, name: str = "") -> SpatialScenario:
    """Validate a 3-D scenario dict (its tables already checked by :func:`jaxposture.scenarios.parse`)."""
    arm = data["arm"]
    check_keys(arm, SCHEMA["arm"], "arm.")
    lengths = check_lengths(arm, "spatial")
    n = lengths.size
    base = array(arm.get("base", ORIGIN), "arm.base", (3,))
    angles = np.radians(array(arm["initial_angles_deg"], "arm.initial_angles_deg", (n, 2)))
    radius = positive(number(arm.get("link_radius", 0.0), "arm.link_radius"), "arm.link_radius", True)
    limits = _joint_limits(arm, angles)

    controller = check_controller(dict(data.get("controller", {})), 3)
    waypoints, steps = check_waypoints(data["path"], "[x, y, z]")
    dt = check_dt(data)
    obstacles = []
    for key, entry in obstacle_entries(data):
        points = array(entry["vertices"], f"{key}.vertices", (None, 3))
        try:
            hull = prepare_polyhedron(points)
        except ValueError as error:
            raise ConfigError(f"{key}.vertices: {error}") from None
        velocity = array(entry.get("velocity", ORIGIN), f"{key}.velocity", (3,))
        if _inside(base, hull):
            raise ConfigError(f"{key}.vertices: the arm's base {base.tolist()} is inside this obstacle")
        obstacles.append(SpatialObstacle(np.asarray(hull.vertices), velocity, hull))

    reach = float(np.sum(lengths))
    check_reach(waypoints, base, reach)
    check_start(waypoints, joint_positions(lengths, base, angles)[-1], reach)
    title = check_title(data, name)
    return SpatialScenario(
        title,
        lengths,
        base,
        angles,
        radius,
        controller,
        waypoints,
        steps,
        dt,
        tuple(obstacles),
        limits,
        controller_given=frozenset(data.get("controller", {})),
    )


def build_scene(
    scenario: SpatialScenario,
    dtype=None,
    num_vertices: int | None = None,
    num_polygons: int | None = None,
    sizes: tuple[int, int, int, int] | None = None,
) -> Scene:
    """The scenario as a :class:`Scene` of a SpatialArm and SpatialObstacles, obstacles padded
    to at least ``num_vertices`` vertices and ``num_polygons`` slots (extra slots inactive), and
    to ``sizes`` (see :func:`jaxposture.spatial.obstacles.spatial_obstacles`) when given."""
    dtype = dtype or default_dtype()
    arm = SpatialArm(
        lengths=jnp.asarray(scenario.lengths, dtype),
        base=jnp.asarray(scenario.base, dtype),
        radius=jnp.asarray(scenario.link_radius, dtype),
        joint_limits=None if scenario.joint_limits is None else jnp.asarray(scenario.joint_limits, dtype),
    )
    obstacles = spatial_obstacles(
        [o.hull for o in scenario.obstacles],
        [o.velocity for o in scenario.obstacles],
        dtype,
        num_vertices or 0,
        num_polygons or 0,
        sizes,
    )
    return Scene(
        arm=arm,
        obstacles=obstacles,
        targets=jnp.asarray(scenario.targets(), dtype),
        theta0=jnp.asarray(scenario.initial_angles, dtype),
        dt=jnp.asarray(scenario.dt, dtype),
    )


def padding(scenarios: list[SpatialScenario]) -> dict:
    """The :func:`build_scene` sizes that give every one of ``scenarios`` the same shapes."""
    counts = hull_sizes([o.hull for s in scenarios for o in s.obstacles])
    return {"num_polygons": max(len(s.obstacles) for s in scenarios), "sizes": counts}


def to_toml(scenario: SpatialScenario) -> str:
    """A 3-D scenario file that loads back to ``scenario`` (obstacles as their hulls' corners)."""

    def f(x) -> str:
        x = np.asarray(x)
        return "[" + ", ".join(f(v) for v in x) + "]" if x.ndim else f"{float(x):.10g}"

    lines = [
        f'name = "{scenario.name}"',
        "",
        "[arm]",
        "dimension = 3",
        f"lengths = {f(scenario.lengths)}",
        f"base = {f(scenario.base)}",
        f"initial_angles_deg = {f(np.degrees(scenario.initial_angles))}",
        f"link_radius = {scenario.link_radius:.10g}",
    ]
    if scenario.joint_limits is not None:
        lines.append(f"joint_limits_deg = {f(np.degrees(scenario.joint_limits))}")
    lines += ["", "[controller]"]
    for key, value in scenario.controller.items():
        lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value:.10g}")
    lines += [
        "",
        "[path]",
        f"waypoints = {f(scenario.waypoints)}",
        f"steps = {scenario.steps}",
        "",
        "[simulation]",
        f"dt = {scenario.dt:.10g}",
    ]
    for o in scenario.obstacles:
        lines += ["", "[[obstacles]]", f"vertices = {f(o.vertices)}", f"velocity = {f(o.velocity)}"]
    return "\n".join(lines) + "\n"
