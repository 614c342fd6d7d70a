"""Spatial serial arm of two-angle joints: kinematics and the inverse of Eq. 17 (Eqs. 7, 15–17).

Joint i turns link i against the frame of link i-1 by R(θ_i1, θ_i2) = R_z(θ_i1) R_y(θ_i2)
(Eq. 16), and link i at θ = 0 is L_i = [0, 0, l_i]. The accumulated rotation of link i is
R̃_i = R̃_{i-1} R(θ_i1, θ_i2) (R̃_0 = I), and its orientation O_i = R̃_i L_i = H_{i+1} - H_i
(Eq. 7 in 3-D). Angles are stored as theta: (n, 2), row i = (θ_i1, θ_i2); flat vectors (the
Jacobian's columns, the controller's z) follow theta.reshape(-1) = [θ_11, θ_12, θ_21, …].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.numerics import safe_sqrt
from ..core.pytree import pytree_dataclass


@pytree_dataclass
class SpatialArm:
    """A spatial serial arm whose every joint has two angles (Fig. 2, Eq. 16).

    Attributes:
      lengths: (n,) link lengths l_1 … l_n, base to end-effector.
      base: (3,) position H_1 of the first joint, fixed.
      radius: () link radius; links are capsules, so obstacles are grown by it (Sect. 4).
      joint_limits: (n, 2, 2) per joint, per angle, [min, max] of the relative angle [rad], or
        None for none.
    """

    lengths: jax.Array
    base: jax.Array
    radius: jax.Array = 0.0  # type: ignore[assignment]
    joint_limits: jax.Array | None = None

    @property
    def num_links(self) -> int:
        return self.lengths.shape[-1]


def rotation(angle1: jax.Array, angle2: jax.Array) -> jax.Array:
    """(3, 3) R(θ_1, θ_2) = R_z(θ_1) R_y(θ_2) of Eq. (16)."""
    c1, s1, c2, s2 = jnp.cos(angle1), jnp.sin(angle1), jnp.cos(angle2), jnp.sin(angle2)
    zero = jnp.zeros_like(c1)
    return jnp.stack([
        jnp.stack([c1 * c2, -s1, c1 * s2]),
        jnp.stack([s1 * c2, c1, s1 * s2]),
        jnp.stack([-s2, zero, c2]),
    ])  # fmt: skip


def direction(angle1: jax.Array, angle2: jax.Array) -> jax.Array:
    """(3,) unit vector R(θ_1, θ_2) ẑ = [cos θ_1 sin θ_2, sin θ_1 sin θ_2, cos θ_2] (Eq. 17)."""
    s2 = jnp.sin(angle2)
    return jnp.stack([jnp.cos(angle1) * s2, jnp.sin(angle1) * s2, jnp.cos(angle2)])


def frames(theta: jax.Array) -> jax.Array:
    """R̃: (n, 3, 3) accumulated rotations R̃_i = Π_{j≤i} R(θ_j1, θ_j2) for theta: (n, 2) [rad]."""
    assert theta.ndim == 2 and theta.shape[1] == 2, f"theta must be (n, 2), got {theta.shape}"

    def accumulate(parent, angles):
        child = parent @ rotation(angles[0], angles[1])
        return child, child

    # Unrolled: as a loop, n tiny 3 × 3 products cost a kernel launch per link, per call (four
    # calls a control step). Started from R̃_1 rather than I @ R̃_1: each call's identity is a
    # constant of its own under vmap, so XLA would not see the calls' products as the same.
    first = rotation(theta[0, 0], theta[0, 1])
    _, rest = jax.lax.scan(accumulate, first, theta[1:], unroll=True)
    return jnp.concatenate([first[None], rest], axis=0)


def link_vectors(arm: SpatialArm, theta: jax.Array) -> jax.Array:
    """O: (n, 3) link orientations O_i = R̃_i L_i = H_{i+1} - H_i (Eq. 7)."""
    return arm.lengths[:, None] * frames(theta)[:, :, 2]


def joint_positions(arm: SpatialArm, theta: jax.Array) -> jax.Array:
    """H: (n+1, 3) positions H_1 … H_{n+1} (H_{n+1} the end-effector) for theta: (n, 2) [rad]."""
    tips = arm.base[None, :] + jnp.cumsum(link_vectors(arm, theta), axis=0)
    return jnp.concatenate([arm.base[None, :], tips], axis=0)


def end_effector(arm: SpatialArm, theta: jax.Array) -> jax.Array:
    """x_e: (3,) end-effector position f(θ) (Eq. 1)."""
    return arm.base + jnp.sum(link_vectors(arm, theta), axis=0)


def joint_axes(theta: jax.Array) -> jax.Array:
    """(n, 2, 3) the world-frame axes about which θ_j1 and θ_j2 turn the links from j on (Eq. 15):
    w_j = R̃_{j-1} ẑ and k_j = R̃_{j-1} R_z(θ_j1) ŷ, for theta: (n, 2) [rad]."""
    R = frames(theta)
    parents = jnp.concatenate([jnp.eye(3, dtype=R.dtype)[None], R[:-1]], axis=0)  # R̃_{j-1}
    c, s = jnp.cos(theta[:, 0]), jnp.sin(theta[:, 0])
    k = -s[:, None] * parents[:, :, 0] + c[:, None] * parents[:, :, 1]  # R̃_{j-1} [-sin, cos, 0]
    return jnp.stack([parents[:, :, 2], k], axis=1)


def jacobian(arm: SpatialArm, theta: jax.Array) -> jax.Array:
    """J: (3, 2n) end-effector Jacobian ∂x_e/∂θ in closed form (Eqs. 2, 15).

    Joint j turns every link from j on, θ_j1 about w_j and θ_j2 about k_j (:func:`joint_axes`),
    so the columns are w_j × (x_e - H_j) and k_j × (x_e - H_j), ordered as theta.reshape(-1).
    """
    n = arm.num_links
    axes = joint_axes(theta)
    H = joint_positions(arm, theta)
    lever = H[-1][None, :] - H[:-1]  # (n, 3): x_e - H_j
    columns = jnp.cross(axes, lever[:, None, :])  # (n, 2, 3)
    return columns.reshape(2 * n, 3).T


def relative_angles(parent: jax.Array, orientation: jax.Array, current: jax.Array) -> jax.Array:
    """(θ_1, θ_2): (2,) of a joint that points its link along ``orientation`` (Eqs. 9–11, 17).

    Solves R(θ_1, θ_2) ẑ = u with u = R̃_{i-1}ᵀ O_i^d (Eq. 9; R̃⁻¹ = R̃ᵀ, any length of O_i^d):
    θ_2 = atan2(‖u_xy‖, u_z), θ_1 = atan2(u_y, u_x).

    Of the two solutions, (θ_1, θ_2) and (θ_1 + π, -θ_2), the one whose θ_1 is nearer the
    current θ_1 is taken, so z = θ^d - θ stays small for a small turn. At u = ±ẑ
    (θ_2 ∈ {0, π}) θ_1 is undefined, a singularity of the two-angle joint: there the current
    θ_1 is kept. Departure for robustness: θ_1 = atan2 of u_xy plus √ε‖u‖ along the current θ_1,
    so within a tilt of about √ε (ε the dtype's epsilon) the current θ_1 wins continuously
    instead of rounding noise picking a random one; elsewhere it turns the link direction by at
    most about √ε rad (θ_1 by √ε / |sin θ_2|).

    Args:
      parent: (3, 3) R̃_{i-1}, the accumulated rotation of the parent link (I for link 1).
      orientation: (3,) desired orientation O_i^d (nonzero).
      current: (2,) the joint's current angles [rad], for the branch and the singular θ_1.
    """
    u = parent.T @ orientation
    # The branch whose θ_1 is nearer the current one (within π/2): u_xy on the side of
    # [cos θ_1, sin θ_1]. Away from θ_2 = 0 this is the sign of the current θ_2; near it, θ_2
    # may cross zero smoothly instead of θ_1 jumping by π.
    along = u[0] * jnp.cos(current[0]) + u[1] * jnp.sin(current[0])
    branch = jnp.where(along < 0, -1.0, 1.0).astype(u.dtype)
    tilt = safe_sqrt(u[0] ** 2 + u[1] ** 2)
    nonzero = (tilt > 0) | (u[2] != 0)  # double where against atan2(0, 0) for u = 0
    angle2 = branch * jnp.where(nonzero, jnp.arctan2(tilt, jnp.where(nonzero, u[2], 1.0)), 0.0)
    bias = jnp.sqrt(jnp.finfo(u.dtype).eps) * safe_sqrt(jnp.sum(u**2))
    x = branch * u[0] + bias * jnp.cos(current[0])
    y = branch * u[1] + bias * jnp.sin(current[0])
    # Double where: atan2(0, 0) (only for u = 0) has a NaN gradient, so it is never evaluated.
    defined = (x != 0) | (y != 0)
    angle1 = jnp.where(defined, jnp.arctan2(y, jnp.where(defined, x, 1.0)), current[0])
    return jnp.stack([angle1, angle2])


def joint_angles(orientations: jax.Array, theta: jax.Array) -> jax.Array:
    """θ^d: (n, 2) relative angles that give every link its orientation (Eqs. 9–11, 17) [rad].

    Computed link by link from the base up, carrying the full frame R̃_i = R̃_{i-1} R(θ_i1, θ_i2)
    of the solved angles (its roll about the link sets the children's axes).

    Args:
      orientations: (n, 3) desired link orientations O_i^d.
      theta: (n, 2) current angles [rad] (branch and singular θ_1, see :func:`relative_angles`).
    """
    assert orientations.shape == (theta.shape[0], 3), orientations.shape

    def solve(parent, link):
        orientation, current = link
        angles = relative_angles(parent, orientation, current)
        return parent @ rotation(angles[0], angles[1]), angles

    _, angles = jax.lax.scan(solve, jnp.eye(3, dtype=theta.dtype), (orientations, theta), unroll=True)  # as frames
    return angles
