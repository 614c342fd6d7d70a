"""The velocity-damper baseline for a planar arm: one damper row per link–polygon pair.

The QP itself, shared with spatial arms, is :mod:`jaxposture.core.qp` (Faverjon & Tournassoud
1987; NEO, Haviland & Corke 2021); it reads d_s (influence distance) and Δω (gain ξ = Δω · d_s).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.linalg import null_space_part
from ..core.params import ControllerParams
from ..core.qp import DamperSettings, assemble_qp, damper_bounds, damper_settings, solve_damper_qp
from .geometry import edge_rows, escape_terms
from .kinematics import PlanarArm, jacobian, joint_positions


def damper_rows(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The velocity dampers as rows: (A: (n·P, n), upper: (n·P,)), with A Δθ ≤ upper.

    Row i·P + p is -n̂ᵀ J_p for the point h of link i closest to polygon p (J_p: (2, n), only
    joints 1 … i move it; n̂ the unit direction in which the link gets away), so A Δθ is the
    first-order approach of the link toward the polygon in one step. Its bound is
    ξ_i (d - d_stop) / (d_s - d_stop) with d the clearance (signed distance minus link radius),
    d_stop = settings.stop_fraction · d_s and ξ_i = Δω_i · d_s [length/step]: the largest approach at
    d = d_s is the speed of a point d_s from a joint turned by the escape step Δω. Below d_stop
    the bound is negative (the link must back away). Pairs at d ≥ d_s, or with an inactive
    polygon, have a zero row and bound +inf.
    """
    settings = damper_settings(params, settings)
    n = theta.shape[0]
    H = joint_positions(arm, theta)
    per_polygon = jax.vmap(escape_terms, in_axes=(None, None, 0, 1))
    edges = edge_rows(vertices)  # once for all polygons, invariant in the loop
    # A loop over the links, not a vmap: under a vmap XLA fuses the distances into every use of the rows.
    d, hx, hy, nx, ny = jax.lax.map(lambda ends: per_polygon(*ends, vertices, edges), (H[:-1], H[1:]))  # (n, P)
    d = d - arm.radius
    d_s = params.safe_distance
    near = active[None, :] & (d < d_s)
    # (i, p, j): n̂ᵀ rot90(h_ip - H_j), the motion along n̂ of h_ip per unit turn of joint j.
    lever_x = hx[:, :, None] - H[None, None, :-1, 0]
    lever_y = hy[:, :, None] - H[None, None, :-1, 1]
    along_normal = lever_x * ny[:, :, None] - lever_y * nx[:, :, None]
    moves = jnp.arange(n)[None, :] <= jnp.arange(n)[:, None]  # (link i, joint j): j ≤ i
    rows = -jnp.where(moves[:, None, :] & near[:, :, None], along_normal, 0.0)
    return rows.reshape(-1, n), damper_bounds(d, near, params, settings.stop_fraction).reshape(-1)


def damper_qp(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> tuple[jax.Array, ...]:
    """The step's QP as :func:`~jaxposture.core.qp.solve_qp` arguments (P, q, A, lower, upper,
    box_lower, box_upper, penalty): :func:`damper_rows` put together by :func:`~jaxposture.core.qp.assemble_qp`."""
    settings = damper_settings(params, settings)
    rows, upper = damper_rows(arm, theta, vertices, active, params, settings)
    return assemble_qp(
        rows, upper, jacobian(arm, theta), theta, arm.joint_limits, end_effector_motion, params, settings
    )


def velocity_damper_step(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> jax.Array:
    """Δθ_qp: (n,) the QP's joint step [rad] (:func:`~jaxposture.core.qp.solve_damper_qp`)."""
    settings = damper_settings(params, settings)
    rows, upper = damper_rows(arm, theta, vertices, active, params, settings)
    J = jacobian(arm, theta)
    return solve_damper_qp(rows, upper, J, theta, arm.joint_limits, end_effector_motion, params, settings)


def velocity_damper_velocity(
    arm: PlanarArm,
    theta: jax.Array,
    vertices: jax.Array,
    active: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings | None = None,
) -> jax.Array:
    """z: (n,) the null-space velocity that makes Eq. 3 take the velocity-damper QP's step [rad/step].

    The QP's step (:func:`velocity_damper_step`; ``settings`` None takes those in ``params``, else
    the defaults) through :func:`~jaxposture.core.linalg.null_space_part`: Eq. 3 reproduces it
    whenever the QP tracks and its step is within the box.
    """
    step = velocity_damper_step(arm, theta, vertices, active, end_effector_motion, params, settings)
    return null_space_part(jacobian(arm, theta), step, end_effector_motion, params)
