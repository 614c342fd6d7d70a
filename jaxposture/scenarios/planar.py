"""Planar scenario files (``[arm] dimension = 2``, the default) → validated NumPy data → pytrees."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..planar.kinematics import PlanarArm
from ..planar.obstacles import Obstacles
from ..scene import Scene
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


@dataclasses.dataclass(frozen=True)
class Polygon:
    """One [[obstacles]] entry of a planar file (NumPy, float64)."""

    vertices: np.ndarray  # (V, 2), as given (either winding)
    velocity: np.ndarray  # (2,)


def check_polygon(vertices: np.ndarray, key: str) -> np.ndarray:
    """(V, 2) the polygon's vertices, repeated consecutive ones dropped; refuses fewer than 3,
    collinear or non-convex ones."""
    if len(vertices) == 0:
        raise ConfigError(f"{key}: a polygon needs at least 3 distinct vertices, got 0")
    keep = [vertices[0]]
    for v in vertices[1:]:
        if np.linalg.norm(v - keep[-1]) > 1e-12:
            keep.append(v)
    if len(keep) > 1 and np.linalg.norm(keep[-1] - keep[0]) <= 1e-12:
        keep.pop()
    if len(keep) < 3:
        raise ConfigError(f"{key}: a polygon needs at least 3 distinct vertices, got {len(keep)}")
    v = np.asarray(keep)
    edges = np.roll(v, -1, axis=0) - v
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    scale = np.max(np.linalg.norm(edges, axis=1)) ** 2
    if np.all(np.abs(turns) <= 1e-12 * scale):
        raise ConfigError(f"{key}: the vertices are collinear, so the polygon has no area")
    if not (np.all(turns >= -1e-12 * scale) or np.all(turns <= 1e-12 * scale)):
        raise ConfigError(
            f"{key}: the polygon is not convex; split it into convex pieces, one [[obstacles]] entry each"
        )
    # Convex turns that wind once (not a star polygon): total turning of ±2π.
    angles = np.arctan2(turns, np.sum(edges * np.roll(edges, -1, axis=0), axis=1))
    if abs(abs(np.sum(angles)) - 2 * np.pi) > 1e-6:
        raise ConfigError(f"{key}: the polygon is self-intersecting; list the vertices in order around it")
    return v


def _inside(point: np.ndarray, v: np.ndarray) -> bool:
    edges = np.roll(v, -1, axis=0) - v
    rel = point[None, :] - v
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    return bool(np.all(cross >= 0) or np.all(cross <= 0))


def parse(data: dict, name: str = "") -> Scenario:
    """Validate a planar scenario dict (its tables already checked by :func:`jaxposture.scenarios.parse`)."""
    arm = data["arm"]
    check_keys(arm, SCHEMA["arm"], "arm.")
    lengths = check_lengths(arm, "planar")
    n = lengths.size
    base = array(arm.get("base", SCHEMA["arm"]["base"]), "arm.base", (2,))
    angles = np.radians(array(arm["initial_angles_deg"], "arm.initial_angles_deg", (n,)))
    radius = positive(number(arm.get("link_radius", 0.0), "arm.link_radius"), "arm.link_radius", True)

    limits = None
    if arm.get("joint_limits_deg") is not None:
        limits = np.radians(array(arm["joint_limits_deg"], "arm.joint_limits_deg", (n, 2)))
        for i, (low, high) in enumerate(limits):
            if not low < high:
                raise ConfigError(
                    f"arm.joint_limits_deg[{i}]: the lower bound must be below the upper, "
                    f"got {np.degrees([low, high]).tolist()}"
                )
            if not low <= angles[i] <= high:
                raise ConfigError(
                    f"arm.initial_angles_deg[{i}]: {np.degrees(angles[i]):g}° is outside its joint limits "
                    f"{np.degrees([low, high]).tolist()}"
                )

    controller = check_controller(dict(data.get("controller", {})), 2)
    waypoints, steps = check_waypoints(data["path"], "[x, y]")
    dt = check_dt(data)
    polygons = []
    for key, entry in obstacle_entries(data):
        vertices = check_polygon(array(entry["vertices"], f"{key}.vertices", (None, 2)), f"{key}.vertices")
        velocity = array(entry.get("velocity", [0.0, 0.0]), f"{key}.velocity", (2,))
        if _inside(base, vertices):
            raise ConfigError(f"{key}.vertices: the arm's base {base.tolist()} is inside this obstacle")
        polygons.append(Polygon(vertices, velocity))

    reach = float(np.sum(lengths))
    check_reach(waypoints, base, reach)
    phi = np.cumsum(angles)
    tip = base + np.sum(lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1), 0)
    check_start(waypoints, tip, reach)
    title = check_title(data, name)
    return Scenario(
        title,
        lengths,
        base,
        angles,
        radius,
        controller,
        waypoints,
        steps,
        dt,
        tuple(polygons),
        limits,
        controller_given=frozenset(data.get("controller", {})),
    )


def pad_polygons(polygons, num_vertices: int | None = None, num_polygons: int | None = None):
    """(P, V, 2) vertices, (P, 2) velocities, (P,) active, padded by repeating last vertices.

    A scene without obstacles gets one inactive slot so shapes stay non-empty.
    """
    V = max([len(p.vertices) for p in polygons] + [3, num_vertices or 0])
    P = max(len(polygons), 1, num_polygons or 0)
    vertices = np.zeros((P, V, 2))
    velocity = np.zeros((P, 2))
    active = np.zeros((P,), bool)
    for j, p in enumerate(polygons):
        m = len(p.vertices)
        vertices[j, :m] = p.vertices
        vertices[j, m:] = p.vertices[-1]
        velocity[j] = p.velocity
        active[j] = True
    return vertices, velocity, active


def build_scene(
    scenario: Scenario, dtype=None, num_vertices: int | None = None, num_polygons: int | None = None
) -> Scene:
    """The planar scenario as a :class:`Scene` pytree, obstacles padded to (at least) the given sizes."""
    dtype = dtype or default_dtype()
    vertices, velocity, active = pad_polygons(scenario.obstacles, num_vertices, num_polygons)
    arm = PlanarArm(
        lengths=jnp.asarray(scenario.lengths, dtype),
        base=jnp.asarray(scenario.base, dtype),
        radius=jnp.asarray(scenario.link_radius, dtype),
        joint_limits=None if scenario.joint_limits is None else jnp.asarray(scenario.joint_limits, dtype),
    )
    obstacles = Obstacles(jnp.asarray(vertices, dtype), jnp.asarray(velocity, dtype), jnp.asarray(active))
    return Scene(
        arm=arm,
        obstacles=obstacles,
        targets=jnp.asarray(scenario.targets(), dtype),
        theta0=jnp.asarray(scenario.initial_angles, dtype),
        dt=jnp.asarray(scenario.dt, dtype),
    )


def padding(scenarios: list[Scenario]) -> dict:
    """The :func:`build_scene` sizes that give every one of ``scenarios`` the same shapes."""
    V = max(max((len(p.vertices) for p in s.obstacles), default=3) for s in scenarios)
    return {"num_vertices": V, "num_polygons": max(len(s.obstacles) for s in scenarios)}


def to_toml(scenario: Scenario) -> str:
    """A planar scenario file that loads back to ``scenario``."""
    f = lambda xs: "[" + ", ".join(f"{x:.10g}" for x in xs) + "]"
    lines = [
        f'name = "{scenario.name}"',
        "",
        "[arm]",
        f"lengths = {f(scenario.lengths)}",
        f"base = {f(scenario.base)}",
        f"initial_angles_deg = {f(np.degrees(scenario.initial_angles))}",
        f"link_radius = {scenario.link_radius:.10g}",
        "",
        "[controller]",
    ]
    for key, value in scenario.controller.items():
        lines.append(f'{key} = "{value}"' if isinstance(value, str) else f"{key} = {value:.10g}")
    lines += [
        "",
        "[path]",
        "waypoints = [" + ", ".join(f(w) for w in scenario.waypoints) + "]",
        f"steps = {scenario.steps}",
        "",
        "[simulation]",
        f"dt = {scenario.dt:.10g}",
    ]
    for p in scenario.obstacles:
        lines += [
            "",
            "[[obstacles]]",
            "vertices = [" + ", ".join(f(v) for v in p.vertices) + "]",
            f"velocity = {f(p.velocity)}",
        ]
    return "\n".join(lines) + "\n"
