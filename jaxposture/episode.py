"""One scenario rolled out: the arrays a run writes (trajectory.npz) and its metrics (metrics.json)."""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import jax
import numpy as np

from . import methods, scenarios
from .core import compiling
from .rollout import rollout
from .scenarios import Scenario

# The command line's rollout, compiled once per scene shape and method.
jitted_rollout = compiling.jit(rollout, static_argnames=("method", "keep_trajectory"))


class RunResult(NamedTuple):
    """An episode's metrics (metrics.json) and arrays (trajectory.npz)."""

    metrics: dict[str, Any]
    arrays: dict[str, np.ndarray]


def obstacles_over(scene, steps: int, dt: float) -> np.ndarray:
    """The obstacles' vertices at each of the ``steps + 1`` states, (steps + 1, obstacles, vertices,
    dimension) float32: each moves at its constant velocity (``scene.obstacles.velocity``)."""
    t = np.arange(steps + 1)[:, None, None, None] * dt
    moved = np.asarray(scene.obstacles.vertices)[None] + t * np.asarray(scene.obstacles.velocity)[None, :, None, :]
    return moved.astype(np.float32)


def simulate(scenario: Scenario) -> RunResult:
    """Roll out ``scenario`` with its [controller]; the arrays of trajectory.npz and the metrics."""
    scene = scenarios.build_scene(scenario)
    params = scenarios.build_params(scenario)
    method = scenario.method_name
    start = time.perf_counter()
    summary, trajectory = jax.block_until_ready(jitted_rollout(scene, params, method=methods.get(method)))
    wall = time.perf_counter() - start
    arrays = {
        "theta": np.asarray(trajectory.theta),
        "joints": np.asarray(trajectory.joints),
        "target": np.asarray(scene.targets),
        "obstacles": obstacles_over(scene, scenario.steps, scenario.dt),
        "active": np.asarray(scene.obstacles.active),
        "clearance": np.asarray(trajectory.clearance),
        "tracking_error": np.asarray(trajectory.tracking_error),
        "z_norm": np.asarray(trajectory.z_norm),
        "joint_speed": np.asarray(trajectory.joint_speed),
    }
    first = int(summary.first_contact_step)
    metrics = {
        "scenario": scenario.name,
        "min_clearance": float(summary.min_clearance),
        "max_tracking_error": float(summary.max_tracking_error),
        "collision_free": first < 0,
        "first_contact_step": first if first >= 0 else None,
        "steps": scenario.steps,
        "wall_time_s": wall,
        "max_joint_speed": float(summary.max_joint_speed),
        "first_unreachable_step": None
        if int(summary.first_unreachable_step) < 0
        else int(summary.first_unreachable_step),
        "arm_length": scenario.reach,
        **scenario.controller,
        "link_lengths": scenario.lengths.tolist(),
        "link_radius": scenario.link_radius,
        "dt": scenario.dt,
    }
    return RunResult(metrics, arrays)


def json_safe(metrics: dict[str, Any]) -> dict[str, Any]:
    """Non-finite floats as null (strict JSON has no Infinity): e.g. clearance with no obstacle."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in metrics.items()}
