"""Classic null-space methods to compare with the paper's, behind the same signature as
:func:`jaxposture.planar.posture.posture_velocity`: z = method(arm, theta, vertices, active, ẋ_e, params).

* potential field — gradient projection of a repulsive potential (as with Khatib, ref. 14);
* Maciejewski–Klein — an escape velocity for the closest point, resolved in the null space by
  task priority (ref. 21).

The velocity damper, a QP per step, is :mod:`jaxposture.planar.damper`. Both here read d_s (where
the repulsion starts) and Δω (its strength, in rad per step) from the same
:class:`~jaxposture.core.params.ControllerParams`, so sweeps, batching and tuning treat them alike.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.linalg import escape_in_null_space
from ..core.params import ControllerParams
from .geometry import escape_terms
from .kinematics import jacobian, joint_positions
from .obstacles import pair_clearances


def potential_field_velocity(arm, theta, vertices, active, end_effector_motion, params: ControllerParams):
    """z = -Δω ∇_θ U, U = Σ ½ (d_s / d - 1)² over link–polygon pairs closer than d_s [rad/step].

    The FIRAS-type potential of ref. 14 on the clearance d, with d held at ≥ 0.05 d_s so the
    gradient stays bounded inside an obstacle.
    """
    del end_effector_motion

    def potential(th):
        d = pair_clearances(arm, th, vertices, active)
        near = d < params.safe_distance
        held = jnp.maximum(jnp.where(near, d, params.safe_distance), 0.05 * params.safe_distance)
        return jnp.sum(jnp.where(near, 0.5 * (params.safe_distance / held - 1.0) ** 2, 0.0))

    return -params.rotation_step * jax.grad(potential)(theta)


def maciejewski_klein_velocity(arm, theta, vertices, active, end_effector_motion, params: ControllerParams):
    """z = (J_o N)⁺ (ẋ_o - J_o J⁺ ẋ_e): the closest point's escape velocity, second priority.

    ẋ_o = Δω · d_s · (1 - d/d_s)² · n̂ away from the obstacle (full strength inside it), for the
    globally closest link point within d_s; J_o is the Jacobian of that point (ref. 21).
    """
    n = theta.shape[0]
    H = joint_positions(arm, theta)
    terms = jax.vmap(jax.vmap(escape_terms, in_axes=(None, None, 0)), in_axes=(0, 0, None))
    d, hx, hy, nx, ny = terms(H[:-1], H[1:], vertices)  # each (n, P)
    d = jnp.where(active[None, :], d - arm.radius, jnp.inf)
    flat = jnp.argmin(d)
    link, _ = jnp.unravel_index(flat, d.shape)
    closest = d.reshape(-1)[flat]
    point = jnp.stack([hx.reshape(-1)[flat], hy.reshape(-1)[flat]])
    normal = jnp.stack([nx.reshape(-1)[flat], ny.reshape(-1)[flat]])
    lever = point[None, :] - H[:-1]  # (n, 2): joint j to the point
    moves = jnp.arange(n) <= link  # joints beyond the link do not move the point
    J_o = jnp.where(moves[None, :], jnp.stack([-lever[:, 1], lever[:, 0]]), 0.0)  # (2, n)
    return escape_in_null_space(jacobian(arm, theta), J_o, closest, normal, end_effector_motion, params)
