"""The posture-generation principle (Sect. 3) and its collision avoidance in 3-D (Eqs. 15–17, 23–25).

The spatial counterpart of :mod:`jaxposture.planar.posture`: one call of :func:`posture_velocity` turns
the arm's state, the obstacles and the end-effector's displacement this step into z, the joint
velocity toward a collision-free posture (Eq. 14), for a :class:`~jaxposture.spatial.kinematics.SpatialArm`.

Symbols: for link i, O_i = H_{i+1} - H_i, l_i = ‖L_i‖, ẋ_{i+1} the motion of its distal joint
(ẋ_{n+1} = ẋ_e). The link is translated by ẋ_{i+1}, then turned about its distal end
A = H_{i+1} + ẋ_{i+1}. Its absolute angles (θ̃_i1, θ̃_i2) are the spherical angles of O_i in the
world frame, O_i = l_i [cos θ̃_i1 sin θ̃_i2, sin θ̃_i1 sin θ̃_i2, cos θ̃_i2] (Eq. 17).

Obstacles are a pytree whose every leaf has a leading axis P (one entry per obstacle; by
default a padded :class:`~jaxposture.spatial.geometry.Polyhedron` from ``pad_polyhedra``), and
``distance`` is the per-pair function ``distance(p0, p1, obstacle) -> (d, h (3,), normal (3,))``
on one entry: signed distance from the segment [p0, p1] to the obstacle, the closest point h on
the segment, and the unit escape direction from the obstacle toward the segment. The default is
:func:`jaxposture.spatial.geometry.escape_terms`; any function of that shape (spheres, say) can be
passed instead. It is a static choice: under ``jax.jit`` close over it or mark it static.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from ..core.numerics import safe_norm, safe_normalize, safe_sqrt, wrap_angle
from ..core.pairs import reduce_pairs
from ..core.params import ControllerParams
from ..core.posture_settings import clip_joints, posture_settings, scheduled_closeness
from ..core.pytree import replace
from . import contact
from .geometry import escape_terms
from .kinematics import SpatialArm, direction, frames, joint_angles

PairTerms = Callable[[jax.Array, jax.Array, Any], tuple[jax.Array, jax.Array, jax.Array]]
Obstacles = Any  # a pytree, every leaf (P, ...)


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """a · b of (3,) vectors, written out: the backward pass's loop body runs once per link, and
    there each reduction over a 3-axis is a kernel of its own on CPU (written out, XLA fuses it)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(v: jax.Array) -> jax.Array:
    return safe_sqrt(_dot(v, v))


def _normalize(v: jax.Array) -> jax.Array:
    """v / ‖v‖, and 0 for v = 0 (as safe_normalize, with the sum written out)."""
    norm = _norm(v)
    return jnp.where(norm > 0, v / jnp.where(norm > 0, norm, 1.0), 0.0)


def _rotate_about(v: jax.Array, axis: jax.Array, angle: jax.Array) -> jax.Array:
    """v turned by ``angle`` about the unit ``axis`` (Rodrigues)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return c * v + s * jnp.cross(axis, v) + (1.0 - c) * _dot(axis, v) * axis


def tilt_axis(orientation: jax.Array, reference: jax.Array) -> jax.Array:
    """k: (3,) the axis of θ̃_2 for a link along ``orientation``, R_z(θ̃_1) ŷ (Eq. 15, Fig. 2).

    R_z(θ̃_1) ŷ = ẑ × O / ‖ẑ × O‖. At the pole (O ∥ ẑ) θ̃_1 is undefined; there the axis is
    taken from ẑ × ``reference`` (the link's frame x axis R̃_i x̂, so a vertical link tilts
    about its own y axis), blended in with weight √ε‖O‖ so it is continuous and rounding
    noise cannot pick it.
    """
    z = jnp.array([0.0, 0.0, 1.0], orientation.dtype)
    weight = jnp.sqrt(jnp.finfo(orientation.dtype).eps) * _norm(orientation)
    return _normalize(jnp.cross(z, orientation) + weight * jnp.cross(z, reference))


def squared_distance(angles: jax.Array, pivot: jax.Array, lever: jax.Array, k: jax.Array) -> jax.Array:
    """d_ij²(θ̃_i1, θ̃_i2), Eq. (19) in 3-D: squared distance from the rotated closest point to k
    (as the planar :func:`jaxposture.planar.posture.squared_distance`).

    Args:
      angles: (2,) spherical angles (θ̃_i1, θ̃_i2) of the link direction [rad] (Eq. 17).
      pivot: (3,) distal end A = H_{i+1} + ẋ_{i+1}, about which the link turns.
      lever: () ‖A - h_ij‖, distance from the pivot to the closest point h on the link.
      k: (3,) closest point k_ij on the obstacle, held fixed.
    """
    h = pivot - lever * direction(angles[0], angles[1])  # A - (s / l) R(θ̃) L_i
    return jnp.sum((h - k) ** 2)


def scaled_gradient(orientation: jax.Array, lever: jax.Array, normal: jax.Array, axis: jax.Array) -> jax.Array:
    """Eq. (23), derived by hand: (1 / (d_ij ‖L_i‖)) · ∂(d_ij²)/∂θ̃_ig for g = 1, 2, as (2,).

    With h = A - (s/l) O(θ̃) and, by Eq. (15), ∂O/∂θ̃_i1 = ẑ × O and ∂O/∂θ̃_i2 = k × O
    (k = R_z(θ̃_i1) ŷ), ∂(d²)/∂θ̃_ig = 2 (h - k_ij)·∂h/∂θ̃_ig = -2 (s/l) d n̂·(a_g × O)
    = -2 (s/l) d a_g·(O × n̂), so the normalised derivative is -2 (s/l²) a_g·(O × n̂), in
    [-2, 2] and free of any division by d. The normalisation 1/(d ‖L_i‖) is Eq. 18's; the
    printed Eq. 23 has 1/d only, which would leave the escape rate proportional to ‖L_i‖.

    Args:
      orientation: (3,) O_i, the link vector (proximal to distal joint).
      lever: () s = ‖A - h_ij‖.
      normal: (3,) unit escape direction n̂ = (h_ij - k_ij) / d_ij (the signed-distance
        direction when penetrating, where Eq. 23 itself is undefined).
      axis: (3,) k = R_z(θ̃_i1) ŷ, see :func:`tilt_axis`.
    """
    moment = jnp.cross(orientation, normal)
    scale = -2.0 * lever / jnp.sum(orientation**2)
    return scale * jnp.stack([moment[2], jnp.dot(axis, moment)])


def escape_angles(
    pivot: jax.Array,
    orientation: jax.Array,
    axis: jax.Array,
    obstacles: Obstacles,
    active: jax.Array,
    radius: jax.Array,
    safe_distance: jax.Array,
    rotation_step: jax.Array,
    distance: PairTerms,
    distance_exponent: jax.Array | None = None,
    rows: contact.Rows | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Δθ̃_igj of Eq. (23) for one link against every obstacle, and the distances d_ij.

    Args:
      pivot: (3,) distal end A of the translated link.
      orientation: (3,) O_i; the translated link is the segment [A - O_i, A].
      axis: (3,) the θ̃_i2 axis k (:func:`tilt_axis`).
      obstacles: pytree of (P, ...) leaves, one entry per obstacle; active: (P,) bool.
      radius: () link radius, by which the obstacles are grown (Sect. 4).
      safe_distance: () d_s.  rotation_step: () Δω_i [rad].
      distance: the per-pair function (module docstring).
      distance_exponent: () p of :class:`~jaxposture.core.posture_settings.PostureSettings`
        (Δω scheduled by distance); None is Eq. 23.
      rows: the obstacles' :func:`jaxposture.spatial.contact.rows` (P, ...), when the caller made
        them once for all its links; only for the default ``distance``.

    Returns:
      (P, 2) escape angles [rad], columns g = 1, 2, and (P,) signed distances d_ij.
    """
    if distance is escape_terms:  # the same values by the unrolled kernel (see _fast_pair)
        rows = jax.vmap(contact.rows)(obstacles) if rows is None else rows

        def pair(obstacle, row, on):
            return _fast_pair(
                pivot, orientation, axis, obstacle, row, on, radius, safe_distance, rotation_step, distance_exponent
            )

        angles, d = jax.vmap(pair)(obstacles, rows, active)
    else:

        def pair(obstacle, on):
            return _pair(
                distance,
                pivot,
                orientation,
                axis,
                obstacle,
                on,
                radius,
                safe_distance,
                rotation_step,
                distance_exponent,
            )

        angles, d = jax.vmap(pair)(obstacles, active)
    return angles, jnp.where(active, d, jnp.inf)


def _pair(distance, pivot, orientation, axis, obstacle, active, radius, safe_distance, rotation_step, exponent):
    """(2,) Eq. 23's escape angles of the link against one obstacle, and () d_ij."""
    dist, h, normal = (x.astype(orientation.dtype) for x in distance(pivot - orientation, pivot, obstacle))
    d = dist - radius
    lever = safe_norm(pivot - h)
    grad = scaled_gradient(orientation, lever, normal, axis)
    # Eq. (23); departs for d < 0 (penetration), as the planar code: the factor is held at 1.
    closeness = 1.0 - (jnp.maximum(d, 0.0) / safe_distance) ** 2
    closeness = scheduled_closeness(closeness, d, safe_distance, exponent)
    near = (d < safe_distance) & active
    return jnp.where(near, grad * (closeness * rotation_step), 0.0), d


@jax.custom_jvp
def _fast_pair(pivot, orientation, axis, obstacle, rows, active, radius, safe_distance, rotation_step, exponent):
    """:func:`_pair` with escape_terms, by the unrolled kernel (:func:`jaxposture.spatial.contact.turning_terms`).

    Differentiated, it is :func:`_pair` (the custom JVP), values and derivatives: differentiating
    the unrolled kernel itself would compile for minutes, and a derivative program has many
    consumers of its values, into each of which XLA would copy the kernel. Elementwise, so it runs
    on many pairs at once (leading axes that broadcast); differentiated, one pair only.
    """
    terms = contact.turning_terms(pivot - orientation, pivot, rows, axis)
    dist, lever, m1, m2, den = (x.astype(orientation.dtype) for x in terms)
    d = dist - radius
    closeness = 1.0 - (jnp.maximum(d, 0.0) / safe_distance) ** 2
    closeness = scheduled_closeness(closeness, d, safe_distance, exponent)
    near = (d < safe_distance) & active
    # Eq. (23) as scaled_gradient writes it, -2 (s/l²) a_g·(O × n̂) with s = lever l, times its
    # factor. Both angles in one complex division: XLA copies the contact kernel into every
    # consumer, so one output computes it once where two would twice.
    rate = -2.0 * lever * closeness * rotation_step
    angles = jax.lax.complex(jnp.where(near, rate * m1, 0.0), jnp.where(near, rate * m2, 0.0))
    angles = angles / jax.lax.complex(jnp.where(near, den, 1.0), jnp.zeros_like(den))
    return jnp.stack([jnp.real(angles), jnp.imag(angles)], axis=-1), d  # axis -1: elementwise (reduce_pairs)


@_fast_pair.defjvp
def _fast_pair_jvp(primals, tangents):  # the rows are a function of the obstacle: skipped
    drop = lambda x: x[:4] + x[5:]  # noqa: E731

    def pair(*args):  # _pair, its angles stacked as _fast_pair stacks them: else JAX 0.10.2 fails
        # to lower vmap of forward mode (the angles' batch axis lands elsewhere in compromise)
        angles, d = _pair(escape_terms, *args)
        return jnp.stack([angles[0], angles[1]]), d

    return jax.jvp(pair, drop(primals), drop(tangents))


def _fast_term(shared, pair):
    """One obstacle's (2,) escape angles and d_ij (inf when inactive), by :func:`_fast_pair`;
    elementwise, for :func:`~jaxposture.core.pairs.reduce_pairs`."""
    pivot, orientation, axis, radius, safe_distance, rotation_step, exponent = shared
    obstacle, row, on = pair
    angles, d = _fast_pair(pivot, orientation, axis, obstacle, row, on, radius, safe_distance, rotation_step, exponent)
    return angles, jnp.where(on, d, jnp.inf)


def _compromise_closest(values):
    angles, d = values
    return compromise(angles), jnp.min(d, axis=0)


def compromise(angles: jax.Array) -> jax.Array:
    """Eq. (24): per angle g, largest positive plus most negative escape angle, (P, 2) -> (2,)."""
    return jnp.max(jnp.where(angles > 0, angles, 0.0), axis=0) + jnp.min(jnp.where(angles < 0, angles, 0.0), axis=0)


def _elbow(
    base: jax.Array, target: jax.Array, l1: jax.Array, l2: jax.Array,
    elbow: jax.Array, reference: jax.Array,
) -> jax.Array:  # fmt: skip
    """H_2^d: (3,) where links 1, 2 meet so that link 2 ends at ``target`` (Sect. 3, in 3-D).

    The elbow lies on the circle where the spheres of radius l_1 about H_1 and l_2 about the
    target meet; the point closest to the current elbow is taken (projection onto the circle),
    so the base links move least and the 2-D "only one solution" becomes the nearest one. Out of
    reach the circle shrinks to the point on the axis toward (or away from) the target.
    When the current elbow is on the axis, the link-1 frame's x axis ``reference`` (blended in
    at weight √ε l_1) chooses the side, as the joint's own θ_12 would.
    """
    D = target - base
    r = safe_norm(D)
    reached = r > 0
    r_safe = jnp.where(reached, r, 1.0)
    unit = jnp.where(reached, D / r_safe, safe_normalize(elbow - base))
    along = jnp.clip((l1**2 + r**2 - l2**2) / (2.0 * r_safe), -l1, l1)  # clamp: out of reach
    # Circle radius, shrunk by 64ε l_1² under the root: at (near) full stretch, rounding in r
    # would otherwise bend the base links by ~√ε in an arbitrary plane (sqrt amplifies it).
    spread_sq = l1**2 - along**2 - 64.0 * jnp.finfo(D.dtype).eps * l1**2
    spread = safe_sqrt(spread_sq)
    centre = base + along * unit
    weight = jnp.sqrt(jnp.finfo(D.dtype).eps) * l1
    offset = (elbow - centre) + weight * reference
    offset = offset - jnp.dot(offset, unit) * unit
    return centre + spread * safe_normalize(offset)


def desired_orientations(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles: Obstacles,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    distance: PairTerms | None = None,
) -> tuple[jax.Array, jax.Array]:
    """O^d: (n, 3) desired link orientations (Eqs. 4–6, 23–25), and (n,) the smallest d_ij.

    Args:
      arm: the arm. theta: (n, 2) relative joint angles [rad].
      obstacles: pytree of (P, ...) leaves; active: (P,) bool, padding slots never act.
      end_effector_motion: (3,) ẋ_e, the end-effector displacement this step [length].
      params: controller parameters (d_s, Δω).
      distance: the per-pair function (module docstring); None for spatial.geometry.escape_terms.

    Returns:
      (n, 3) O^d, and (n,) the smallest d_ij of each translated link (inf for links 1, 2).
    """
    distance = escape_terms if distance is None else distance
    n = arm.num_links
    assert n >= 3 and theta.shape == (n, 2), f"theta must be (n >= 3, 2), got {theta.shape}"
    R = frames(theta)
    O = arm.lengths[:, None] * R[:, :, 2]  # Eq. (7)
    H = jnp.concatenate([arm.base[None, :], arm.base[None, :] + jnp.cumsum(O, axis=0)], axis=0)
    rotation_step = jnp.broadcast_to(params.rotation_step, (n,))
    settings = posture_settings(params)
    exponent = None if settings is None else settings.distance_exponent
    follow = None if settings is None else settings.follow
    z = jnp.array([0.0, 0.0, 1.0], theta.dtype)
    rows = jax.vmap(contact.rows)(obstacles) if distance is escape_terms else None  # once, not per link

    def backward(motion, link):
        # One link of the backward pass, i = n … 3 (Eqs. 4–6, 23–25).
        distal, proximal, translated, reference, step = link
        pivot = distal + motion  # H_{i+1} + ẋ_{i+1}
        orientation = translated
        if follow is not None:
            # Option, as the planar backward pass: turned by α of the way toward where its
            # proximal joint was (FABRIK's backward reach) before its escape.
            back = pivot - proximal
            normal = jnp.cross(translated, back)
            angle = jnp.arctan2(_norm(normal), _dot(translated, back))
            orientation = _rotate_about(translated, _normalize(normal), follow * angle)
        axis = tilt_axis(orientation, reference)
        if rows is None:
            angles, d = escape_angles(
                pivot, orientation, axis, obstacles, active, arm.radius, params.safe_distance, step,
                distance, exponent,
            )  # fmt: skip
            rotation, d = compromise(angles), jnp.min(d)  # Eq. (24)
        else:  # the same, by the unrolled kernel laid out obstacles-major under vmap
            shared = (pivot, orientation, axis, arm.radius, params.safe_distance, step, exponent)
            rotation, d = reduce_pairs(_fast_term, _compromise_closest, shared, (obstacles, rows, active))
        # Eq. (25): R(Δθ̃_i1, Δθ̃_i2) acts on the absolute angles of the link direction, i.e.
        # O^d has spherical angles (θ̃_i1 + Δθ̃_i1, θ̃_i2 + Δθ̃_i2) (Eq. 17). Written as turns,
        # R_z(Δθ̃_i1) R_k(Δθ̃_i2) O_i, which is the same and exact at Δθ̃ = 0 (no atan2 round trip).
        desired = _rotate_about(_rotate_about(orientation, axis, rotation[1]), z, rotation[0])
        motion = motion + (translated - desired)  # Eqs. (4), (6): ẋ_i = ẋ_{i+1} + r_i
        return motion, (desired, d)

    motion3, (distal_orientations, closest) = jax.lax.scan(
        backward, end_effector_motion, (H[3:], H[2:-1], O[2:], R[2:, :, 0], rotation_step[2:]), reverse=True
    )
    # Links 1 and 2 close the chain so the base stays put (Sect. 3).
    target = H[2] + motion3
    elbow = _elbow(arm.base, target, arm.lengths[0], arm.lengths[1], H[1], R[0, :, 0])
    base_orientations = jnp.stack([elbow - arm.base, target - elbow])
    closest = jnp.concatenate([jnp.full((2,), jnp.inf, closest.dtype), closest])
    return jnp.concatenate([base_orientations, distal_orientations]), closest


def posture_velocity(
    arm: SpatialArm,
    theta: jax.Array,
    obstacles: Obstacles,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    distance: PairTerms | None = None,
) -> jax.Array:
    """z: (n, 2) joint velocity toward the collision-free posture, z = θ^d - θ (Eq. 14) [rad/step].

    Same arguments as :func:`desired_orientations`; PostureSettings in ``params.settings`` apply as in
    the planar :func:`~jaxposture.planar.posture.posture_velocity`. θ^d comes from O^d by the inverse of Eq. 17,
    base up (:func:`jaxposture.spatial.kinematics.joint_angles`), and z is wrapped to (-π, π]. z has the
    shape of theta; the controller uses z.reshape(-1), matching the Jacobian's columns.

    Joint limits (arm.joint_limits not None): θ^d is clipped into them. This is simpler than
    the planar pruning of Δθ̃ (end of Sect. 4), which has no one-angle analogue here: a turn of
    link i changes both angles of joint i+1 through the full frame.
    """
    settings = posture_settings(params)
    substeps = 1 if settings is None else settings.substeps
    part = params if substeps == 1 else replace(params, rotation_step=params.rotation_step / substeps)
    desired = theta
    for _ in range(substeps):  # sub-steps, as the planar posture_velocity
        orientations, _ = desired_orientations(
            arm, desired, obstacles, active, end_effector_motion / substeps, part, distance
        )
        desired = joint_angles(orientations, desired)
        if arm.joint_limits is not None:
            desired = jnp.clip(desired, arm.joint_limits[..., 0], arm.joint_limits[..., 1])
    return clip_joints(wrap_angle(desired - theta), params, settings)
