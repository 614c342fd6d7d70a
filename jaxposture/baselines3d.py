"""The planar baselines of :mod:`jaxposture.baselines` and :mod:`jaxposture.damper` for a SpatialArm.

Same formulas, same parameters, with the spatial arm's (n, 2) angles flattened to 2n joint
coordinates (as :func:`jaxposture.spatial.jacobian` orders them) and the obstacles a pytree of
(P, ...) leaves measured by a per-pair ``distance(p0, p1, obstacle) -> (d, h (3,), normal (3,))``
(see :mod:`jaxposture.posture3d`; None for :func:`jaxposture.geometry3d.escape_terms3d`):

* potential field: z = -Δω ∇_θ U, U = Σ ½ (d_s / d - 1)² over pairs closer than d_s (ref. 14);
* Maciejewski–Klein: the globally closest point's escape velocity, second priority (ref. 21);
* velocity damper: the QP of :mod:`jaxposture.damper`, one damper row per link–obstacle pair.

The point Jacobians come in closed form from the joints' world axes: a point p on link i moves
by a_jg × (p - H_j) per unit turn of angle g of joint j ≤ i (Eq. 15).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import damper
from .baselines import escape_in_null_space
from .params import ControllerParams
from .spatial import SpatialArm, jacobian, joint_axes, joint_positions


def _default_distance():
    from .geometry3d import escape_terms3d  # imported late, as posture3d does

    return escape_terms3d


def _pair_terms(arm: SpatialArm, theta: jax.Array, obstacles, active: jax.Array, distance):
    """H (n+1, 3) and, per link and obstacle, clearance d (n, P) (inf for padding), closest link
    point h (n, P, 3) and unit escape direction (n, P, 3)."""
    distance = _default_distance() if distance is None else distance
    H = joint_positions(arm, theta)
    pair = jax.vmap(distance, in_axes=(None, None, 0))
    # A loop over the links, as damper.damper_rows: XLA would otherwise fuse the geometry into
    # every use of its outputs.
    d, h, normal = jax.lax.map(lambda ends: pair(ends[0], ends[1], obstacles), (H[:-1], H[1:]))
    return H, jnp.where(active[None, :], d - arm.radius, jnp.inf), h, normal


def _normal_rates(theta: jax.Array, H: jax.Array, h: jax.Array, normal: jax.Array) -> jax.Array:
    """(n, P, n, 2): n̂_ipᵀ ∂h_ip/∂θ_jg, the motion along n̂ of link i's point per unit turn of
    each joint angle, zero for joints j > i (they do not move link i)."""
    n = theta.shape[0]
    lever = h[:, :, None, :] - H[None, None, :-1, :]  # (i, p, j, 3): h_ip - H_j
    # n̂ · (a × r) = a · (r × n̂)
    rates = jnp.einsum("jgc,ipjc->ipjg", joint_axes(theta), jnp.cross(lever, normal[:, :, None, :]))
    moves = jnp.arange(n)[None, :] <= jnp.arange(n)[:, None]  # (link i, joint j): j ≤ i
    return jnp.where(moves[:, None, :, None], rates, 0.0)


def potential_field_velocity(arm, theta, obstacles, active, end_effector_motion, params: ControllerParams,
                             distance=None):
    """z: (n, 2) = -Δω ∇_θ U (as :func:`jaxposture.baselines.potential_field_velocity`) [rad/step]."""
    del end_effector_motion

    def potential(th):
        d = _pair_terms(arm, th, obstacles, active, distance)[1]
        near = d < params.safe_distance
        held = jnp.maximum(jnp.where(near, d, params.safe_distance), 0.05 * params.safe_distance)
        return jnp.sum(jnp.where(near, 0.5 * (params.safe_distance / held - 1.0) ** 2, 0.0))

    return -params.rotation_step * jax.grad(potential)(theta)


def maciejewski_klein_velocity(arm, theta, obstacles, active, end_effector_motion, params: ControllerParams,
                               distance=None):
    """z: (n, 2) = (J_o N)⁺ (ẋ_o - J_o J⁺ ẋ_e) for the globally closest link point within d_s
    (as :func:`jaxposture.baselines.maciejewski_klein_velocity`) [rad/step]."""
    n = theta.shape[0]
    H, d, h, normal = _pair_terms(arm, theta, obstacles, active, distance)
    flat = jnp.argmin(d)
    link, polyhedron = jnp.unravel_index(flat, d.shape)
    point = h[link, polyhedron]
    lever = point[None, :] - H[:-1]  # (n, 3): joint j to the point
    columns = jnp.cross(joint_axes(theta), lever[:, None, :])  # (n, 2, 3)
    moves = jnp.arange(n) <= link
    J_o = jnp.where(moves[:, None, None], columns, 0.0).reshape(2 * n, 3).T  # (3, 2n)
    z = escape_in_null_space(jacobian(arm, theta), J_o, d[link, polyhedron], normal[link, polyhedron],
                             end_effector_motion, params)
    return z.reshape(theta.shape)


def damper_rows(arm: SpatialArm, theta: jax.Array, obstacles, active: jax.Array, params: ControllerParams,
                stop_fraction: float = damper.STOP_FRACTION, distance=None) -> tuple[jax.Array, jax.Array]:
    """The velocity dampers of :func:`jaxposture.damper.damper_rows` for a spatial arm:
    (A: (n·P, 2n), upper: (n·P,)), with A Δθ.reshape(-1) ≤ upper."""
    n = theta.shape[0]
    H, d, h, normal = _pair_terms(arm, theta, obstacles, active, distance)
    near = d < params.safe_distance  # inf (padding) is never near
    rows = -jnp.where(near[:, :, None, None], _normal_rates(theta, H, h, normal), 0.0)
    return rows.reshape(-1, 2 * n), damper.damper_bounds(d, near, params, stop_fraction).reshape(-1)


def velocity_damper_velocity(arm, theta, obstacles, active, end_effector_motion, params: ControllerParams,
                             distance=None, *, iterations: int = damper.ITERATIONS, rho: float = damper.RHO,
                             stop_fraction: float = damper.STOP_FRACTION):
    """z: (n, 2) for which Eq. 3 takes the velocity-damper QP's step (as
    :func:`jaxposture.damper.velocity_damper_velocity`) [rad/step]."""
    rows, upper = damper_rows(arm, theta, obstacles, active, params, stop_fraction, distance)
    J = jacobian(arm, theta)
    limits = None if arm.joint_limits is None else arm.joint_limits.reshape(-1, 2)
    flat = theta.reshape(-1)
    P, q, A, lower, upper, low, high, penalty = damper.assemble_qp(rows, upper, J, flat, limits,
                                                                   end_effector_motion, params)
    step = jnp.clip(damper.solve_qp(P, q, A, lower, upper, low, high, penalty, iterations=iterations, rho=rho),
                    low, high)
    return damper.null_space_part(J, step, end_effector_motion, params).reshape(theta.shape)
