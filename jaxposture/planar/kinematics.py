"""Planar serial arm: forward kinematics and the end-effector Jacobian (Eqs. 1, 2, 7, 12).

Joint angles are relative (θ_i is the angle of link i against link i-1, θ_1 against the x axis),
and link i at θ = 0 is L_i = [l_i, 0] (Eq. 12), so the absolute angle of link i is
φ_i = θ_1 + … + θ_i (Eqs. 7, 10) and its orientation O_i = l_i [cos φ_i, sin φ_i].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.pytree import pytree_dataclass


@pytree_dataclass
class PlanarArm:
    """A planar serial arm of revolute joints.

    Attributes:
      lengths: (n,) link lengths l_1 … l_n, base to end-effector.
      base: (2,) position H_1 of the first joint, fixed.
      radius: () link radius; links are capsules, so obstacles are grown by it (Sect. 4).
      joint_limits: (n, 2) lower and upper bound of each relative joint angle θ_i [rad], or
        None for none (the paper's simulations; end of Sect. 4 for the method).
    """

    lengths: jax.Array
    base: jax.Array
    radius: jax.Array = 0.0  # type: ignore[assignment]
    joint_limits: jax.Array | None = None

    @property
    def num_links(self) -> int:
        return self.lengths.shape[-1]


def absolute_angles(theta: jax.Array) -> jax.Array:
    """φ: (n,) absolute link angles [rad] from θ: (n,) relative joint angles (Eq. 10)."""
    return jnp.cumsum(theta, axis=-1)


def link_vectors(arm: PlanarArm, theta: jax.Array) -> jax.Array:
    """O: (n, 2) link orientation vectors O_i = H_{i+1} - H_i (Eq. 7)."""
    phi = absolute_angles(theta)
    return arm.lengths[:, None] * jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)


def joint_positions(arm: PlanarArm, theta: jax.Array) -> jax.Array:
    """H: (n+1, 2) positions H_1 … H_{n+1} (H_{n+1} the end-effector) for θ: (n,) [rad]."""
    tips = arm.base[None, :] + jnp.cumsum(link_vectors(arm, theta), axis=0)
    return jnp.concatenate([arm.base[None, :], tips], axis=0)


def end_effector(arm: PlanarArm, theta: jax.Array) -> jax.Array:
    """x_e: (2,) end-effector position f(θ) (Eq. 1)."""
    return arm.base + jnp.sum(link_vectors(arm, theta), axis=0)


def jacobian(arm: PlanarArm, theta: jax.Array) -> jax.Array:
    """J: (2, n) end-effector Jacobian ∂x_e/∂θ in closed form (Eq. 2).

    Joint j turns every link from j on, so column j is the 90°-rotated vector from H_j to the tip.
    """
    H = joint_positions(arm, theta)
    lever = H[-1][None, :] - H[:-1]  # (n, 2): H_{n+1} - H_j
    return jnp.stack([-lever[:, 1], lever[:, 0]], axis=0)
