"""The velocity-damper baseline for a spatial arm: one damper row per link–polyhedron pair.

The same QP as the planar arm's (:mod:`jaxposture.core.qp`), on the 2n flattened joint
coordinates, with the point Jacobians from the joints' world axes (Eq. 15).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.linalg import null_space_part
from ..core.params import ControllerParams
from ..core.qp import DamperSettings, assemble_qp, damper_bounds, damper_settings, solve_damper_qp
from .baselines import normal_rates, pair_terms
from .kinematics import SpatialArm, jacobian


def damper_rows(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles,
    active: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The velocity dampers of :func:`jaxposture.planar.damper.damper_rows` for a spatial arm:
    (A: (n·P, 2n), upper: (n·P,)), with A Δθ.reshape(-1) ≤ upper."""
    settings = damper_settings(params, settings)
    n = theta.shape[0]
    H, d, h, normal = pair_terms(arm, theta, obstacles, active)
    near = d < params.safe_distance  # inf (padding) is never near
    rows = -jnp.where(near[:, :, None, None], normal_rates(theta, H, h, normal), 0.0)
    return rows.reshape(-1, 2 * n), damper_bounds(d, near, params, settings.stop_fraction).reshape(-1)


def damper_qp(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> tuple[jax.Array, ...]:
    """The step's QP (as :func:`jaxposture.planar.damper.damper_qp`) on the 2n flattened angles."""
    settings = damper_settings(params, settings)
    rows, upper = damper_rows(arm, theta, obstacles, active, params, settings)
    limits = None if arm.joint_limits is None else arm.joint_limits.reshape(-1, 2)
    J = jacobian(arm, theta)
    return assemble_qp(rows, upper, J, theta.reshape(-1), limits, end_effector_motion, params, settings)


def velocity_damper_step(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> jax.Array:
    """Δθ_qp: (n, 2) the QP's joint step [rad] (:func:`~jaxposture.core.qp.solve_damper_qp`)."""
    settings = damper_settings(params, settings)
    rows, upper = damper_rows(arm, theta, obstacles, active, params, settings)
    limits = None if arm.joint_limits is None else arm.joint_limits.reshape(-1, 2)
    J = jacobian(arm, theta)
    step = solve_damper_qp(rows, upper, J, theta.reshape(-1), limits, end_effector_motion, params, settings)
    return step.reshape(theta.shape)


def velocity_damper_velocity(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> jax.Array:
    """z: (n, 2) for which Eq. 3 takes the velocity-damper QP's step (as
    :func:`jaxposture.planar.damper.velocity_damper_velocity`) [rad/step]."""
    step = velocity_damper_step(arm, theta, obstacles, active, end_effector_motion, params, settings)
    return null_space_part(jacobian(arm, theta), step.reshape(-1), end_effector_motion, params).reshape(theta.shape)
