"""Episodes as one ``lax.scan``, for any arm: the arm follows the path while obstacles move.

At step k the controller sees the obstacles where they are at time k·dt and moves the arm from
θ_k to θ_{k+1}; the metrics of step k+1 measure θ_{k+1} against the obstacles at (k+1)·dt.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import arms
from .core.numerics import safe_norm, safe_sqrt
from .core.params import ControllerParams
from .scene import Scene
from .step import posture_step


class Summary(NamedTuple):
    """Episode metrics, reduced over steps 0 … T (all () arrays).

    Attributes:
      min_clearance: smallest clearance over the episode [length].
      max_tracking_error: largest ‖x_e - target‖ [length].
      first_contact_step: first step with clearance ≤ 0, or -1 when there is none.
      max_joint_speed: largest |Δθ_i| / dt [rad/s].
      first_unreachable_step: first step whose target lies beyond the arm's reach, or -1.
    """

    min_clearance: jax.Array
    max_tracking_error: jax.Array
    first_contact_step: jax.Array
    max_joint_speed: jax.Array
    first_unreachable_step: jax.Array = -1  # type: ignore[assignment]


class Trajectory(NamedTuple):
    """Per-step record of an episode (T steps, T+1 states).

    Attributes:
      theta: (T+1, n) joint angles [rad] ((T+1, n, 2) in 3-D).
      joints: (T+1, n+1, d) positions H_1 … H_{n+1}, d = 2 or 3.
      clearance: (T+1,) [length].  tracking_error: (T+1,) [length].
      z_norm: (T,) ‖z‖ [rad/step].  joint_speed: (T,) max_i |Δθ_i| / dt [rad/s].
    """

    theta: jax.Array
    joints: jax.Array
    clearance: jax.Array
    tracking_error: jax.Array
    z_norm: jax.Array
    joint_speed: jax.Array


@jax.jit  # traced once for both its calls in a rollout (step 0 and every step), not twice
def _measure(scene: Scene, theta: jax.Array, k: jax.Array) -> tuple[jax.Array, jax.Array]:
    c = arms.clearance(scene.arm, theta, scene.obstacles.at(k * scene.dt), scene.obstacles.active)
    e = safe_sqrt(jnp.sum((arms.end_effector(scene.arm, theta) - scene.targets[k]) ** 2))
    return c, e


def advance(scene: Scene, params: ControllerParams, method, theta: jax.Array, k: jax.Array):
    """Control step k of an episode: θ_k → θ_{k+1}, with the step's info and the clearance and
    tracking error of θ_{k+1} (against the obstacles at (k+1)·dt). Shared by rollouts and losses."""
    obstacles = scene.obstacles
    theta_next, info = posture_step(
        scene.arm, obstacles.at(k * scene.dt), obstacles.active, theta,
        scene.targets[k], scene.targets[k + 1], params, method,
    )  # fmt: skip
    c, e = _measure(scene, theta_next, k + 1)
    return theta_next, info, c, e


def rollout(
    scene: Scene,
    params: ControllerParams,
    method="posture",
    keep_trajectory: bool = True,
) -> tuple[Summary, Trajectory | None]:
    """Run one episode of ``scene.num_steps`` control steps.

    Args:
      scene: the arm, obstacles, targets (T+1, 2) ((T+1, 3) in 3-D), initial angles and dt.
      params: controller parameters (traced: new values reuse the compiled program).
      method: static; a registered method name (``jaxposture.methods.METHODS``) or a Method.
      keep_trajectory: static; False keeps only the :class:`Summary`, so memory does not grow
        with the number of steps.

    Returns:
      (summary, trajectory), trajectory None when ``keep_trajectory`` is False.
    """
    c0, e0 = _measure(scene, scene.theta0, jnp.zeros((), jnp.int32))
    first0 = jnp.where(c0 <= 0, 0, -1)
    start = Summary(c0, e0, first0, jnp.zeros((), c0.dtype), jnp.asarray(-1))

    def step(carry, k):
        theta, summary = carry
        theta_next, info, c, e = advance(scene, params, method, theta, k)
        speed = jnp.max(jnp.abs(info.joint_step)) / scene.dt
        first = jnp.where((summary.first_contact_step < 0) & (c <= 0), k + 1, summary.first_contact_step)
        summary = Summary(
            jnp.minimum(summary.min_clearance, c),
            jnp.maximum(summary.max_tracking_error, e),
            first,
            jnp.maximum(summary.max_joint_speed, speed),
            summary.first_unreachable_step,
        )
        record = (theta_next, c, e, safe_norm(info.z.reshape(-1)), speed) if keep_trajectory else None
        return (theta_next, summary), record

    steps = jnp.arange(scene.num_steps)
    (_, summary), record = jax.lax.scan(step, (scene.theta0, start), steps)
    reach = jnp.sum(scene.arm.lengths)
    beyond = jnp.sum((scene.targets - scene.arm.base[None, :]) ** 2, axis=-1) > reach**2
    summary = summary._replace(first_unreachable_step=jnp.where(jnp.any(beyond), jnp.argmax(beyond), -1))
    if not keep_trajectory:
        return summary, None
    theta, c, e, z_norm, speed = record
    theta = jnp.concatenate([scene.theta0[None, :], theta], axis=0)
    joints = jax.vmap(arms.joint_positions, in_axes=(None, 0))(scene.arm, theta)
    trajectory = Trajectory(
        theta=theta,
        joints=joints,
        clearance=jnp.concatenate([c0[None], c]),
        tracking_error=jnp.concatenate([e0[None], e]),
        z_norm=z_norm,
        joint_speed=speed,
    )
    return summary, trajectory
