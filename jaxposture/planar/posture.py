"""The posture-generation principle (Sect. 3) and its collision avoidance (Sect. 4), planar.

One call of :func:`posture_velocity` turns the arm's state, the obstacles and the end-effector's
displacement this step into z, the joint velocity toward a collision-free posture (Eq. 14) that
the pseudoinverse controller projects into the null space (Eq. 3).

Symbols: for link i, O_i = H_{i+1} - H_i (Eq. 7), l_i = ‖L_i‖ its length, ẋ_{i+1} the motion of
its distal joint H_{i+1} (ẋ_{n+1} = ẋ_e). The link is first translated by ẋ_{i+1}, then rotated
about its distal end A = H_{i+1} + ẋ_{i+1} by Δθ̃_i (Eqs. 18–22).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.linalg import rate_terms, share_left
from ..core.numerics import wrap_by_rounding
from ..core.params import ControllerParams
from ..core.posture_settings import clip_joints, posture_settings, scheduled_closeness
from ..core.pytree import replace
from .geometry import edge_rows, turning_terms
from .kinematics import PlanarArm, absolute_angles, jacobian, joint_positions, link_vectors


def _cross(a: jax.Array, b: jax.Array) -> jax.Array:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _rotate(v: jax.Array, angle: jax.Array) -> jax.Array:
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def squared_distance(
    theta_tilde: jax.Array, length: jax.Array, pivot: jax.Array, lever: jax.Array, k: jax.Array
) -> jax.Array:
    """d_ij²(θ̃_i) of Eq. (19): squared distance from the rotated closest point h to k.

    Args:
      theta_tilde: () absolute angle θ̃_i of the link [rad] (Eq. 11).
      length: () link length ‖L_i‖.
      pivot: (2,) distal end A = H_{i+1} + ẋ_{i+1}, about which the link turns.
      lever: () ‖A - h_ij‖, distance from the pivot to the closest point h on the link.
      k: (2,) closest point k_ij on the polygon, held fixed.
    """
    L = jnp.stack([length, jnp.zeros_like(length)])
    h = pivot - (lever / length) * _rotate(L, theta_tilde)
    return jnp.sum((h - k) ** 2)


def scaled_gradient(orientation: jax.Array, lever: jax.Array, normal: jax.Array) -> jax.Array:
    """Eq. (18), derived by hand: (1 / (d_ij ‖L_i‖)) · d(d_ij²)/dθ̃_i.

    With h = A - (s/l) R(θ̃)L, d(d²)/dθ̃ = 2 (h-k)·∂h/∂θ̃ = -2 (s/l) d (O × n̂), so the
    normalised derivative is -2 (s/l) (Ô × n̂), in [-2, 2] and free of any division by d.
    :func:`escape_angles` evaluates this expression from the geometry's sine (faster; the tests
    check that the two agree and that this equals autodiff of Eq. 19).

    Args:
      orientation: (2,) O_i, the link vector (proximal to distal joint).
      lever: () s = ‖A - h_ij‖.
      normal: (2,) unit escape direction n̂ = (h_ij - k_ij) / d_ij (the signed-distance
        direction when penetrating, where Eq. 18 itself is undefined).
    """
    length_sq = jnp.sum(orientation**2)
    return -2.0 * lever * _cross(orientation, normal) / length_sq


def escape_angles(
    pivot: jax.Array,
    orientation: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    radius: jax.Array,
    safe_distance: jax.Array,
    rotation_step: jax.Array,
    distance_exponent: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Δθ̃_ij of Eq. (20) for one link against every polygon, and the distances d_ij.

    Args:
      pivot: (2,) distal end A of the translated link.
      orientation: (2,) O_i; the translated link is the segment [A - O_i, A].
      vertices: (P, V, 2) polygons; active: (P,) bool, padding slots never act.
      radius: () link radius, by which the polygons are grown (Sect. 4).
      safe_distance: () d_s.  rotation_step: () Δω_i [rad].
      distance_exponent: () p of :class:`~jaxposture.core.posture_settings.PostureSettings`
        (Δω scheduled by distance); None is Eq. 20.

    Returns:
      (P,) escape angles [rad] and (P,) signed distances d_ij (negative when penetrating).
    """
    proximal = pivot - orientation
    # The polygons' edge terms once for all of them (a few kernels, not a few per vertex), edge-major.
    per_polygon = jax.vmap(turning_terms, in_axes=(None, None, 0, 1))
    dist, lever, sine_num, sine_den = per_polygon(proximal, pivot, vertices, edge_rows(vertices))
    d = dist - radius
    # Eq. (20); departs for d < 0 (penetration): the factor is held at its maximum, 1, instead
    # of falling again, so a link inside an obstacle keeps escaping at the full rate.
    closeness = 1.0 - (jnp.maximum(d, 0.0) / safe_distance) ** 2
    closeness = scheduled_closeness(closeness, d, safe_distance, distance_exponent)
    near = (d < safe_distance) & active
    # Eq. (18) as scaled_gradient writes it, -2 (s/l)(Ô × n̂) with s/l = lever and
    # Ô × n̂ = sine_num / sine_den, times Eq. (20)'s factor; the division last, so that XLA
    # computes the angles once rather than in each of compromise's two reductions.
    rate = -2.0 * lever * sine_num * closeness * rotation_step
    angles = jnp.where(near, rate, 0.0) / jnp.where(near, sine_den, 1.0)
    return angles, jnp.where(active, d, jnp.inf)


def compromise(angles: jax.Array) -> jax.Array:
    """Eq. (21): largest positive plus most negative escape angle, (P,) -> ()."""
    return jnp.max(jnp.where(angles > 0, angles, 0.0)) + jnp.min(jnp.where(angles < 0, angles, 0.0))


def _two_link_angles(
    base: jax.Array, target: jax.Array, l1: jax.Array, l2: jax.Array, elbow: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Absolute angles (φ_1, φ_2) of the two base links reaching ``target`` (Sect. 3).

    The paper's "only one solution": the base is fixed, so H_2 is where the circles of radius
    l_1 about H_1 and l_2 about the new H_3 meet, on the current elbow branch (``elbow`` = ±1).
    Out of reach, the distance is clamped so the links point at the target as far as they can.
    """
    D = target - base
    r_sq = D[0] * D[0] + D[1] * D[1]  # (scalar arithmetic: a reduce or a stack is a slow kernel on CPU)
    safe = r_sq > 0
    r = jnp.sqrt(jnp.where(safe, r_sq, 1.0))  # double where (with the next line): finite gradient at r = 0
    direction = jnp.where(safe, jnp.arctan2(D[1], jnp.where(safe, D[0], 1.0)), 0.0)
    cos_alpha = (l1**2 + r**2 - l2**2) / (2.0 * l1 * r)
    # Clip away from ±1: acos has an infinite slope there (straight or folded base links).
    cos_alpha = jnp.clip(cos_alpha, -1.0 + 1e-6, 1.0 - 1e-6)
    phi1 = direction - elbow * jnp.arccos(cos_alpha)
    elbow_x, elbow_y = base[0] + l1 * jnp.cos(phi1), base[1] + l1 * jnp.sin(phi1)  # H_2
    phi2 = jnp.arctan2(target[1] - elbow_y, target[0] - elbow_x)
    return phi1, phi2


class BackwardPass(NamedTuple):
    """What the backward pass found, per link (entries for links 1, 2: 0 rotation extremes, inf d).

    Attributes:
      rotations: (n,) δφ_i = φ_i^d - φ_i [rad].  closest: (n,) the smallest d_ij of each translated link.
      strongest_positive: (n,) the largest positive Δθ̃_ij (Eq. 20), 0 where none [rad].
      strongest_negative: (n,) the most negative one, 0 where none; Eq. 21 adds the two [rad].
    """

    rotations: jax.Array
    closest: jax.Array
    strongest_positive: jax.Array
    strongest_negative: jax.Array


def desired_rotations(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
) -> tuple[jax.Array, jax.Array]:
    """Rotations δφ_i = φ_i^d - φ_i of every link toward the desired posture (Eqs. 4–13, 18–22).

    Args:
      arm: the arm. theta: (n,) relative joint angles [rad].
      vertices: (P, V, 2) obstacle polygons now; active: (P,) bool.
      end_effector_motion: (2,) ẋ_e, the end-effector displacement this step [length].
      params: controller parameters (d_s, Δω).

    Returns:
      (n,) rotations δφ [rad], and (n,) the smallest d_ij of each translated link (inf for links 1, 2).
    """
    result = backward_pass(arm, theta, vertices, active, end_effector_motion, params)
    return result.rotations, result.closest


def backward_pass(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
) -> BackwardPass:
    """:func:`desired_rotations` with the escape angles that Eq. 21 compromised between, per link."""
    n = arm.num_links
    H = joint_positions(arm, theta)
    O = link_vectors(arm, theta)
    rotation_step = jnp.broadcast_to(params.rotation_step, (n,))
    settings = posture_settings(params)
    exponent = None if settings is None else settings.distance_exponent
    follow = None if settings is None else settings.follow

    # Joint i+1 (between links i and i+1) and its limits, for i = 3 … n; link n has none.
    theta_next = jnp.concatenate([theta[3:], jnp.zeros((1,), theta.dtype)])
    if arm.joint_limits is None:
        lower = jnp.full((n - 2,), -jnp.inf, theta.dtype)
        upper = jnp.full((n - 2,), jnp.inf, theta.dtype)
    else:
        lower = jnp.concatenate([arm.joint_limits[3:, 0], jnp.full((1,), -jnp.inf, theta.dtype)])
        upper = jnp.concatenate([arm.joint_limits[3:, 1], jnp.full((1,), jnp.inf, theta.dtype)])

    def backward(carry, link):
        # One link of the backward pass, i = n … 3 (Eqs. 4–6, 20–22).
        motion, next_rotation = carry
        distal, proximal, orientation, step, joint, low, high = link
        pivot = distal + motion  # H_{i+1} + ẋ_{i+1}
        turn, oriented = jnp.zeros((), theta.dtype), orientation
        if follow is not None:
            # Option (departs from Sect. 3, which only translates the link): turned by α of the
            # way toward where its proximal joint was (FABRIK's backward reach), so the motion
            # shrinks along the chain instead of carrying the whole arm with the end-effector.
            back = pivot - proximal
            turn = follow * jnp.arctan2(_cross(orientation, back), jnp.sum(orientation * back))
            oriented = _rotate(orientation, turn)
        angles, d = escape_angles(pivot, oriented, vertices, active, arm.radius, params.safe_distance, step, exponent)
        rotation = turn + compromise(angles)  # Eq. (21)
        # End of Sect. 4: Δθ̃_i pruned so that joint i+1, θ_{i+1} + Δθ̃_{i+1} - Δθ̃_i, stays in its range.
        rotation = jnp.clip(rotation, joint + next_rotation - high, joint + next_rotation - low)
        desired = _rotate(orientation, rotation)  # Eq. (22)
        motion = motion + (orientation - desired)  # Eqs. (4), (6): ẋ_i = ẋ_{i+1} + r_i
        extremes = (jnp.max(jnp.where(angles > 0, angles, 0.0)), jnp.min(jnp.where(angles < 0, angles, 0.0)))
        return (motion, rotation), (rotation, jnp.min(d), *extremes)

    (motion3, _), (rotations, closest, positive, negative) = jax.lax.scan(
        backward,
        (end_effector_motion, jnp.zeros((), theta.dtype)),
        (H[3:], H[2:-1], O[2:], rotation_step[2:], theta_next, lower, upper),
        reverse=True,
    )
    # Links 1 and 2 close the chain so the base stays put (Sect. 3).
    phi = absolute_angles(theta)
    elbow = jnp.where(theta[1] >= 0, 1.0, -1.0)
    phi1, phi2 = _two_link_angles(arm.base, H[2] + motion3, arm.lengths[0], arm.lengths[1], elbow)
    base_rotations = wrap_by_rounding(jnp.stack([phi1, phi2]) - phi[:2])
    closest = jnp.concatenate([jnp.full((2,), jnp.inf, closest.dtype), closest])
    none = jnp.zeros((2,), theta.dtype)
    return BackwardPass(
        jnp.concatenate([base_rotations, rotations]),
        closest,
        jnp.concatenate([none, positive]),
        jnp.concatenate([none, negative]),
    )


def posture_velocity(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
) -> jax.Array:
    """z: (n,) joint velocity toward the collision-free posture, z = θ^d - θ (Eqs. 9–14) [rad/step].

    θ^d_i = φ^d_i - φ^d_{i-1} (Eqs. 9–11), so z_i = δφ_i - δφ_{i-1}, wrapped to (-π, π].
    With :class:`~jaxposture.core.posture_settings.PostureSettings` in ``params.settings``, its
    options apply (substeps of the backward pass, z saturated per joint); without, the paper's step.
    """
    settings = posture_settings(params)
    substeps = 1 if settings is None else settings.substeps
    if substeps == 1:
        z = _one_pass(arm, theta, vertices, active, end_effector_motion, params)
    else:
        # Sub-steps: each pass plans 1/m of the step from the posture the previous pass desired.
        part = replace(params, rotation_step=params.rotation_step / substeps)
        desired = theta
        for _ in range(substeps):
            desired = desired + _one_pass(arm, desired, vertices, active, end_effector_motion / substeps, part)
        z = wrap_by_rounding(desired - theta)
    return clip_joints(z, params, settings)


def _one_pass(arm, theta, vertices, active, end_effector_motion, params) -> jax.Array:
    rotations, _ = desired_rotations(arm, theta, vertices, active, end_effector_motion, params)
    previous = jnp.concatenate([jnp.zeros((1,), rotations.dtype), rotations[:-1]])
    return wrap_by_rounding(rotations - previous)


def avoidance_first_velocity(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
) -> jax.Array:
    """z: (n,) of :func:`posture_velocity`, its avoidance given the joint-step budget first [rad/step].

    Departs from the paper (an option under study, docs/diagnosis.md): z splits into the posture
    without obstacles (the reshaping that tracking asks) and the rest (the escapes, Eqs. 18–22).
    Eq. 3's bound then cuts the reshaping before it cuts any escape, where the paper's z is cut
    as a whole. Two backward passes per step.
    """
    z = posture_velocity(arm, theta, vertices, active, end_effector_motion, params)
    reshape = posture_velocity(arm, theta, vertices, jnp.zeros_like(active), end_effector_motion, params)
    escape = z - reshape
    J = jacobian(arm, theta)
    track, null_escape, s_escape = rate_terms(J, end_effector_motion, escape, params)
    _, null_reshape, _ = rate_terms(J, end_effector_motion, reshape, params)
    s_reshape = share_left(track + s_escape * null_escape, null_reshape, params.max_joint_step)
    return s_escape * escape + s_reshape * reshape
