"""The planar baselines of :mod:`jaxposture.planar.baselines` for a SpatialArm.

Same formulas, same parameters, with the spatial arm's (n, 2) angles flattened to 2n joint
coordinates (as :func:`jaxposture.spatial.kinematics.jacobian` orders them) and the obstacles a
pytree of (P, ...) leaves measured by :func:`jaxposture.spatial.geometry.escape_terms`:

* potential field: z = -Δω ∇_θ U, U = Σ ½ (d_s / d - 1)² over pairs closer than d_s (ref. 14);
* Maciejewski–Klein: the globally closest point's escape velocity, second priority (ref. 21).

The point Jacobians come in closed form from the joints' world axes: a point p on link i moves
by a_jg × (p - H_j) per unit turn of angle g of joint j ≤ i (Eq. 15).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.linalg import escape_in_null_space
from ..core.params import ControllerParams
from .geometry import escape_terms
from .kinematics import SpatialArm, jacobian, joint_axes, joint_positions


def pair_terms(arm: SpatialArm, theta: jax.Array, obstacles, active: jax.Array):
    """H (n+1, 3) and, per link and obstacle, clearance d (n, P) (inf for padding), closest link
    point h (n, P, 3) and unit escape direction (n, P, 3)."""
    H = joint_positions(arm, theta)
    pair = jax.vmap(escape_terms, in_axes=(None, None, 0))
    # A loop over the links, not a vmap: XLA would otherwise fuse the geometry into every use.
    d, h, normal = jax.lax.map(lambda ends: pair(ends[0], ends[1], obstacles), (H[:-1], H[1:]))
    return H, jnp.where(active[None, :], d - arm.radius, jnp.inf), h, normal


def normal_rates(theta: jax.Array, H: jax.Array, h: jax.Array, normal: jax.Array) -> jax.Array:
    """(n, P, n, 2): n̂_ipᵀ ∂h_ip/∂θ_jg, the motion along n̂ of link i's point per unit turn of
    each joint angle, zero for joints j > i (they do not move link i)."""
    n = theta.shape[0]
    lever = h[:, :, None, :] - H[None, None, :-1, :]  # (i, p, j, 3): h_ip - H_j
    # n̂ · (a × r) = a · (r × n̂)
    rates = jnp.einsum("jgc,ipjc->ipjg", joint_axes(theta), jnp.cross(lever, normal[:, :, None, :]))
    moves = jnp.arange(n)[None, :] <= jnp.arange(n)[:, None]  # (link i, joint j): j ≤ i
    return jnp.where(moves[:, None, :, None], rates, 0.0)


def potential_field_velocity(arm, theta, obstacles, active, end_effector_motion, params: ControllerParams):
    """z: (n, 2) = -Δω ∇_θ U (as :func:`jaxposture.planar.baselines.potential_field_velocity`) [rad/step]."""
    del end_effector_motion

    def potential(th):
        d = pair_terms(arm, th, obstacles, active)[1]
        near = d < params.safe_distance
        held = jnp.maximum(jnp.where(near, d, params.safe_distance), 0.05 * params.safe_distance)
        return jnp.sum(jnp.where(near, 0.5 * (params.safe_distance / held - 1.0) ** 2, 0.0))

    return -params.rotation_step * jax.grad(potential)(theta)


def maciejewski_klein_velocity(arm, theta, obstacles, active, end_effector_motion, params: ControllerParams):
    """z: (n, 2) = (J_o N)⁺ (ẋ_o - J_o J⁺ ẋ_e) for the globally closest link point within d_s
    (as :func:`jaxposture.planar.baselines.maciejewski_klein_velocity`) [rad/step]."""
    n = theta.shape[0]
    H, d, h, normal = pair_terms(arm, theta, obstacles, active)
    flat = jnp.argmin(d)
    link, polyhedron = jnp.unravel_index(flat, d.shape)
    point = h[link, polyhedron]
    lever = point[None, :] - H[:-1]  # (n, 3): joint j to the point
    columns = jnp.cross(joint_axes(theta), lever[:, None, :])  # (n, 2, 3)
    moves = jnp.arange(n) <= link
    J_o = jnp.where(moves[:, None, None], columns, 0.0).reshape(2 * n, 3).T  # (3, 2n)
    z = escape_in_null_space(
        jacobian(arm, theta), J_o, d[link, polyhedron], normal[link, polyhedron], end_effector_motion, params
    )
    return z.reshape(theta.shape)
