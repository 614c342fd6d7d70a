"""Velocity-damper baseline: a small quadratic program over the joint step, solved every step.

Faverjon & Tournassoud (1987) bound the speed at which each link may approach each obstacle by a
"velocity damper" that falls to zero at a stop distance; Haviland & Corke's NEO controller (2021)
solves, per control step, a QP that keeps the end-effector on its motion (a slack with a large
weight) subject to those dampers and joint bounds. Here, per step,

.. math::

    \\min_{Δθ} ½‖Δθ - J⁺ẋ_e‖² + ½ w ‖J Δθ - ẋ_e‖² + μ ‖J Δθ - ẋ_e‖₁
    \\quad \\text{s.t.} \\quad -n̂ᵀ J_p Δθ ≤ ξ (d - d_stop) / (d_s - d_stop),
    \\quad |Δθ_i| ≤ Δθ_max,

with one damper row per link–polygon pair closer than the influence distance d_s (rows of the
others are masked, never removed, so shapes are fixed). The slack on tracking is an exact ℓ1
penalty: the QP tracks exactly whenever it can without multipliers beyond μ, and gives way
(boundedly) only when tracking and the dampers conflict, so it is always feasible. The quadratic
term changes nothing where tracking is exact; it is there for the solver, which then scales each
row by the motion it asks off the end-effector's, and converges in far fewer iterations. Solved
by :func:`solve_qp`, an OSQP-style ADMM with a fixed number of iterations and a fixed ρ, so it
jits, vmaps and differentiates (reverse mode unrolls the iterations).

Departures from NEO, in one line: an ℓ1 slack beside the quadratic one (exact tracking), no
obstacle velocity (the null-space signature sees obstacles only where they are), d_i = d_s, and
the cost is the distance to J⁺ẋ_e rather than NEO's manipulability term.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

from .geometry import _edge_rows, escape_terms
from .kinematics import PlanarArm, jacobian, joint_positions
from .params import ControllerParams

# Defaults, chosen on `compare` over seeds 0…47 (48 scenes per family, held apart from its own
# seeds): every stop fraction in 0.2…0.5 succeeds on all 144 scenes, 0.1 misses one and 0.05 a
# third of "crossing", so 0.3 sits mid-plateau; 10, 20 and 40 iterations succeed alike, and 20
# (with ρ = 1) solves the QPs of those episodes to a step error of 5e-5 rad at the 95th
# percentile, against 5e-4 for 10, for about a quarter more time per step than 10.
ITERATIONS = 20  # ADMM iterations per control step
RHO = 1.0  # ADMM step ρ on the rescaled rows (each row has unit P⁻¹-norm)
STOP_FRACTION = 0.3  # d_stop = STOP_FRACTION · d_s: where the allowed approach speed reaches 0
TRACKING_PENALTY = 1.0  # μ_k ‖J_k‖ [rad]: the ℓ1 price of a tracking shortfall (see damper_qp)
TRACKING_WEIGHT = 1e3  # w = TRACKING_WEIGHT · n / ‖J‖²_F on the quadratic tracking term

_RELAXATION = 1.6  # OSQP's over-relaxation α
_FREE_RHO = 1e-6  # ρ factor on rows with no finite bound (as OSQP's ρ_min): they do not slow it
_BIG = 1e20  # a bound at least this large is no bound


def solve_qp(
    P: jax.Array,
    q: jax.Array,
    A: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    box_lower: jax.Array,
    box_upper: jax.Array,
    penalty: jax.Array | None = None,
    iterations: int = ITERATIONS,
    rho: float = RHO,
) -> jax.Array:
    """x: (n,) ≈ argmin ½xᵀPx + qᵀx + Σ_i penalty_i dist(a_iᵀx, [lower_i, upper_i]) in the box.

    A row with an infinite penalty (all of them when ``penalty`` is None) is a hard constraint
    lower_i ≤ a_iᵀx ≤ upper_i; a finite one makes it soft, an exact ℓ1 penalty (Nocedal & Wright,
    Sect. 17.2): it holds exactly whenever its multiplier would not exceed the penalty.

    ADMM as in OSQP (Stellato et al. 2020, Alg. 1, with σ = 0 since P ≻ 0 here, the box as
    identity rows, and the z-update a proximal step, which for a soft row is a clip followed by a
    soft threshold), without its adaptive ρ or termination test: ``iterations`` (static) steps
    from the unconstrained minimiser. Every row is first scaled to unit P⁻¹-norm
    (√(aᵀP⁻¹a) = 1, a diagonal equilibration that lets one fixed ρ fit every problem); rows with
    no bound within ±1e20 (or ±inf), and zero rows, are free and get ρ·1e-6. Infeasible problems
    still return a finite compromise.

    Args:
      P: (n, n) symmetric positive definite.  q: (n,).
      A: (*rows, n), any number of leading row axes.  lower, upper: (*rows,) bounds, ±inf where
        there is none.  penalty: (*rows,) cost per unit violation of each row, or None.
      box_lower, box_upper: (n,) bounds on x itself, ±inf where there is none.
      iterations: static number of ADMM steps.  rho: ADMM penalty on the scaled rows.
    """
    n = q.shape[0]
    assert P.shape == (n, n) and A.shape[-1] == n and lower.shape == upper.shape == A.shape[:-1]
    assert box_lower.shape == box_upper.shape == (n,)
    penalty = jnp.full_like(lower, jnp.inf) if penalty is None else penalty
    L = cho_factor(P, lower=True)
    P_inv = cho_solve(L, jnp.eye(n, dtype=q.dtype))

    def scaled(rows_sq, lower, upper):
        """Row scale, scaled bounds and per-row ρ of one block of rows with aᵀP⁻¹a = rows_sq."""
        nonzero = rows_sq > jnp.finfo(q.dtype).tiny
        scale = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, rows_sq, 1.0)), 1.0)  # double where
        has_lower = nonzero & (lower > -_BIG)
        has_upper = nonzero & (upper < _BIG)
        # double where: a missing bound is ±1e20 without an inf · 0 in the gradient
        lower = jnp.where(has_lower, jnp.where(has_lower, lower, 0.0) / scale, -_BIG)
        upper = jnp.where(has_upper, jnp.where(has_upper, upper, 0.0) / scale, _BIG)
        rhos = jnp.where(has_lower | has_upper, rho, rho * _FREE_RHO)
        return scale, jnp.where(nonzero, 1.0 / scale, 0.0), lower, upper, rhos

    scale, inv_scale, lower, upper, rhos = scaled(jnp.einsum("...i,ij,...j->...", A, P_inv, A), lower, upper)
    A = A * inv_scale[..., None]
    soft = jnp.isfinite(penalty)
    # The soft rows' multipliers are capped at penalty · scale (the scaled row's), so z moves at
    # most that / ρ off the bounds; double where: no inf · 0 in the gradient.
    give = jnp.where(soft, jnp.where(soft, penalty, 0.0) * scale / rhos, jnp.inf)
    _, box_scale, box_lower, box_upper, box_rhos = scaled(jnp.diagonal(P_inv), box_lower, box_upper)
    K = P + jnp.einsum("...i,...,...j->ij", A, rhos, A) + jnp.diag(box_rhos * box_scale**2)
    K_inv = cho_solve(cho_factor(K, lower=True), jnp.eye(n, dtype=q.dtype))

    def prox(z_relaxed, y, rhos, lower, upper, give):
        v = z_relaxed + y / rhos
        inside = jnp.clip(v, lower, upper)
        z = v - jnp.clip(v - inside, -give, give)
        return z, y + rhos * (z_relaxed - z)

    def admm_step(_, state):
        x, z, y, box_z, box_y = state
        x_tilde = K_inv @ (jnp.einsum("...i,...->i", A, rhos * z - y) + box_scale * (box_rhos * box_z - box_y) - q)
        x = _RELAXATION * x_tilde + (1 - _RELAXATION) * x
        z, y = prox(_RELAXATION * (A @ x_tilde) + (1 - _RELAXATION) * z, y, rhos, lower, upper, give)
        box_z, box_y = prox(_RELAXATION * box_scale * x_tilde + (1 - _RELAXATION) * box_z, box_y,
                            box_rhos, box_lower, box_upper, jnp.inf)
        return x, z, y, box_z, box_y

    x = -P_inv @ q  # the unconstrained minimiser
    start = (x, jnp.clip(A @ x, lower, upper), jnp.zeros_like(lower),
             jnp.clip(box_scale * x, box_lower, box_upper), jnp.zeros_like(box_lower))
    x, *_ = jax.lax.fori_loop(0, iterations, admm_step, start)
    return x


def damper_rows(arm: PlanarArm, theta: jax.Array, vertices: jax.Array, active: jax.Array, params: ControllerParams,
                stop_fraction: float = STOP_FRACTION) -> tuple[jax.Array, jax.Array]:
    """The velocity dampers as rows: (A: (n·P, n), upper: (n·P,)), with A Δθ ≤ upper.

    Row i·P + p is -n̂ᵀ J_p for the point h of link i closest to polygon p (J_p: (2, n), only
    joints 1 … i move it; n̂ the unit direction in which the link gets away), so A Δθ is the
    first-order approach of the link toward the polygon in one step. Its bound is
    ξ_i (d - d_stop) / (d_s - d_stop) with d the clearance (signed distance minus link radius),
    d_stop = stop_fraction · d_s and ξ_i = Δω_i · d_s [length/step]: the largest approach at
    d = d_s is the speed of a point d_s from a joint turned by the escape step Δω. Below d_stop
    the bound is negative (the link must back away). Pairs at d ≥ d_s, or with an inactive
    polygon, have a zero row and bound +inf.
    """
    n = theta.shape[0]
    H = joint_positions(arm, theta)
    per_polygon = jax.vmap(escape_terms, in_axes=(None, None, 0, 1))
    edges = _edge_rows(vertices)  # once for all polygons, invariant in the loop (posture.escape_angles)
    # A loop over the links rather than a vmap: its outputs are stored once. Under a vmap XLA
    # fused the distance computation into every later use of the (n, P, n) rows, once per entry,
    # which made the control step seven times slower on CPU.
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
    return rows.reshape(-1, n), damper_bounds(d, near, params, stop_fraction).reshape(-1)


def damper_bounds(d: jax.Array, near: jax.Array, params: ControllerParams, stop_fraction: float = STOP_FRACTION
                  ) -> jax.Array:
    """(n, P) the dampers' right-hand sides ξ_i (d - d_stop) / (d_s - d_stop) for the (n, P)
    clearances d of the pairs marked ``near``; +inf for the others (see :func:`damper_rows`)."""
    d_s = params.safe_distance
    stop = stop_fraction * d_s
    xi = jnp.broadcast_to(params.rotation_step, (d.shape[0],)) * d_s  # (n,) [length/step]
    d_near = jnp.where(near, d, d_s)  # double where: nothing from far or padding pairs
    bound = xi[:, None] * (d_near - stop) / (d_s - stop)
    return jnp.where(near, bound, jnp.inf)


def damper_qp(arm: PlanarArm, theta: jax.Array, vertices: jax.Array, active: jax.Array,
              end_effector_motion: jax.Array, params: ControllerParams, stop_fraction: float = STOP_FRACTION,
              tracking_penalty: float = TRACKING_PENALTY, tracking_weight: float = TRACKING_WEIGHT
              ) -> tuple[jax.Array, ...]:
    """The step's QP as :func:`solve_qp` arguments: (P, q, A, lower, upper, box_lower, box_upper, penalty).

    The :func:`damper_rows` of the planar arm put together by :func:`assemble_qp`.
    """
    A_damp, upper_damp = damper_rows(arm, theta, vertices, active, params, stop_fraction)
    return assemble_qp(A_damp, upper_damp, jacobian(arm, theta), theta, arm.joint_limits, end_effector_motion,
                       params, tracking_penalty, tracking_weight)


def assemble_qp(A_damp: jax.Array, upper_damp: jax.Array, J: jax.Array, theta: jax.Array,
                joint_limits: jax.Array | None, end_effector_motion: jax.Array, params: ControllerParams,
                tracking_penalty: float = TRACKING_PENALTY, tracking_weight: float = TRACKING_WEIGHT
                ) -> tuple[jax.Array, ...]:
    """The QP of one step from its damper rows (A_damp: (R, m), upper_damp: (R,)) and the
    end-effector Jacobian J: (w, m), for m joint coordinates theta (m,) with joint_limits (m, 2)
    or None (planar m = n; spatial m = 2n, theta and limits flattened).

    P = I + w JᵀJ, q = -J⁺ẋ_e - w Jᵀẋ_e (the module docstring's cost, constant dropped), with
    w = tracking_weight · m / ‖J‖²_F, so that w JᵀJ is about tracking_weight times I whatever
    the arm's size. A: (R + w, m), the damper rows (hard, lower = -inf) then the rows of J with
    lower = upper = ẋ_e and penalty μ_k = tracking_penalty / ‖J_k‖: a shortfall δ along axis k
    costs tracking_penalty [rad] times δ / ‖J_k‖, about the joint motion that would make it up.
    The box is |Δθ_i| ≤ max_joint_step, narrowed to the joint limits when the arm has them
    (keeping Δθ = 0 inside).
    """
    from .control import pseudoinverse

    m = theta.shape[0]
    low = jnp.full((m,), -params.max_joint_step, theta.dtype)
    high = jnp.full((m,), params.max_joint_step, theta.dtype)
    if joint_limits is not None:
        low = jnp.minimum(jnp.maximum(low, joint_limits[:, 0] - theta), 0.0)
        high = jnp.maximum(jnp.minimum(high, joint_limits[:, 1] - theta), 0.0)
    reference = pseudoinverse(J, params.damping, params.singular_threshold) @ end_effector_motion
    row_sq = jnp.sum(J**2, axis=1)
    nonzero = row_sq > 0
    row_norm = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, row_sq, 1.0)), 1.0)  # double where
    size = jnp.sum(row_sq)
    w = tracking_weight * m / jnp.where(size > 0, size, 1.0)
    no_bound = jnp.full(upper_damp.shape, jnp.inf, theta.dtype)
    A = jnp.concatenate([A_damp, J])
    lower = jnp.concatenate([-no_bound, end_effector_motion])
    upper = jnp.concatenate([upper_damp, end_effector_motion])
    penalty = jnp.concatenate([no_bound, tracking_penalty / row_norm])
    P = jnp.eye(m, dtype=theta.dtype) + w * J.T @ J
    q = -reference - w * J.T @ end_effector_motion
    return P, q, A, lower, upper, low, high, penalty


def velocity_damper_step(arm: PlanarArm, theta: jax.Array, vertices: jax.Array, active: jax.Array,
                         end_effector_motion: jax.Array, params: ControllerParams, *,
                         iterations: int = ITERATIONS, rho: float = RHO, stop_fraction: float = STOP_FRACTION,
                         tracking_penalty: float = TRACKING_PENALTY, tracking_weight: float = TRACKING_WEIGHT
                         ) -> jax.Array:
    """Δθ_qp: (n,) the QP's joint step [rad]: :func:`damper_qp` solved by :func:`solve_qp`,
    then clipped to the box (which the fixed-iteration solution meets only to tolerance)."""
    P, q, A, lower, upper, low, high, penalty = damper_qp(
        arm, theta, vertices, active, end_effector_motion, params, stop_fraction, tracking_penalty, tracking_weight)
    step = solve_qp(P, q, A, lower, upper, low, high, penalty, iterations=iterations, rho=rho)
    return jnp.clip(step, low, high)


def null_space_velocity(arm: PlanarArm, theta: jax.Array, step: jax.Array, end_effector_motion: jax.Array,
                        params: ControllerParams) -> jax.Array:
    """z: (n,) = (I - J⁺J)(Δθ - J⁺ẋ_e) / k_z [rad/step], the z for which Eq. 3 gives back Δθ.

    :func:`~jaxposture.control.resolve_rates` forms J⁺ẋ_e + s k_z (I - J⁺J) z, which with this z
    is J⁺ẋ_e + s (I - J⁺J)(Δθ - J⁺ẋ_e); that is Δθ exactly when it keeps the end-effector
    motion (J Δθ = ẋ_e, J⁺ undamped), s = 1 (Δθ inside the box, and J⁺ẋ_e within it too) and
    k_z ≠ 0. The signature cannot hold a step that gives up tracking: the part of Δθ off the
    end-effector motion is dropped (tracking comes first, as for every method here).
    """
    return null_space_part(jacobian(arm, theta), step, end_effector_motion, params)


def null_space_part(J: jax.Array, step: jax.Array, end_effector_motion: jax.Array, params: ControllerParams
                    ) -> jax.Array:
    """z: (m,) of :func:`null_space_velocity` from any Jacobian J: (w, m) and step (m,)."""
    from .control import pseudoinverse

    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    v = step - J_pinv @ end_effector_motion
    null = v - J_pinv @ (J @ v)
    gain = params.null_space_gain
    nonzero = gain != 0
    return jnp.where(nonzero, null / jnp.where(nonzero, gain, 1.0), 0.0)  # double where


def velocity_damper_velocity(arm, theta, vertices, active, end_effector_motion, params: ControllerParams, **options):
    """z: (n,) the null-space velocity that makes Eq. 3 take the velocity-damper QP's step [rad/step].

    The QP's step Δθ_qp (:func:`velocity_damper_step`, given ``options``: iterations, rho,
    stop_fraction, tracking_penalty, tracking_weight; the module's constants by default) through
    :func:`null_space_velocity`: Eq. 3 reproduces it whenever the QP tracks (the ℓ1 slack unused)
    and its step is within the box; a step that gives up tracking cannot be represented.
    """
    step = velocity_damper_step(arm, theta, vertices, active, end_effector_motion, params, **options)
    return null_space_velocity(arm, theta, step, end_effector_motion, params)
