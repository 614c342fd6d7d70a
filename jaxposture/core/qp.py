"""The velocity damper's quadratic program over the joint step, for any arm (planar or spatial).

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

from .linalg import inverse_spd, pseudoinverse
from .numerics import safe_sqrt
from .params import ControllerParams
from .pytree import pytree_dataclass, static_field

_RELAXATION = 1.6  # OSQP's over-relaxation α
_FREE_RHO = 1e-6  # ρ factor on rows with no finite bound (as OSQP's ρ_min): they do not slow it
_BIG = 1e20  # a bound at least this large is no bound


@pytree_dataclass
class DamperSettings:
    """The velocity damper's own settings (docs/methods.md has how they were chosen).

    Attributes:
      stop_fraction: () d_stop = stop_fraction · d_s, where the allowed approach speed reaches 0 [1].
      rho: () ADMM step ρ on the rescaled rows (each row has unit P⁻¹-norm) [1].
      tracking_penalty: () μ_k ‖J_k‖, the ℓ1 price of a tracking shortfall [rad].
      tracking_weight: () w = tracking_weight · k / ‖J‖²_F on the quadratic tracking term [1].
      iterations: static number of ADMM iterations per control step.
    """

    stop_fraction: jax.Array = 0.3  # type: ignore[assignment]
    rho: jax.Array = 1.0  # type: ignore[assignment]
    tracking_penalty: jax.Array = 1.0  # type: ignore[assignment]
    tracking_weight: jax.Array = 1e3  # type: ignore[assignment]
    iterations: int = static_field(default=20)


def damper_settings(params: ControllerParams, settings: DamperSettings | None = None) -> DamperSettings:
    """The settings given, else those in ``params``, else the defaults; refuses another method's."""
    chosen = params.settings if settings is None else settings
    if chosen is None:
        return DamperSettings()
    if not isinstance(chosen, DamperSettings):
        raise TypeError(f"the velocity damper needs DamperSettings, got {type(chosen).__name__}")
    return chosen


def solve_qp(
    P: jax.Array,
    q: jax.Array,
    A: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    box_lower: jax.Array,
    box_upper: jax.Array,
    penalty: jax.Array | None = None,
    iterations: int = DamperSettings.iterations,
    rho: jax.Array | float = DamperSettings.rho,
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
    P_inv = inverse_spd(P)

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
    K_inv = inverse_spd(K)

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
        box_z, box_y = prox(
            _RELAXATION * box_scale * x_tilde + (1 - _RELAXATION) * box_z,
            box_y,
            box_rhos,
            box_lower,
            box_upper,
            jnp.inf,
        )
        return x, z, y, box_z, box_y

    x = -P_inv @ q  # the unconstrained minimiser
    start = (
        x,
        jnp.clip(A @ x, lower, upper),
        jnp.zeros_like(lower),
        jnp.clip(box_scale * x, box_lower, box_upper),
        jnp.zeros_like(box_lower),
    )
    x, *_ = jax.lax.fori_loop(0, iterations, admm_step, start)
    return x


def damper_bounds(d: jax.Array, near: jax.Array, params: ControllerParams, stop_fraction: jax.Array) -> jax.Array:
    """(n, P) the dampers' right-hand sides ξ_i (d - d_stop) / (d_s - d_stop) for the (n, P)
    clearances d of the pairs marked ``near``; +inf for the others.

    ξ_i = Δω_i · d_s [length/step]: the largest approach at d = d_s is the speed of a point d_s
    from a joint turned by the escape step Δω; below d_stop the bound is negative (back away)."""
    d_s = params.safe_distance
    stop = stop_fraction * d_s
    xi = jnp.broadcast_to(params.rotation_step, (d.shape[0],)) * d_s  # (n,) [length/step]
    d_near = jnp.where(near, d, d_s)  # double where: nothing from far or padding pairs
    bound = xi[:, None] * (d_near - stop) / (d_s - stop)
    return jnp.where(near, bound, jnp.inf)


def assemble_qp(
    A_damp: jax.Array,
    upper_damp: jax.Array,
    J: jax.Array,
    theta: jax.Array,
    joint_limits: jax.Array | None,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings,
    reference: jax.Array | None = None,
) -> tuple[jax.Array, ...]:
    """The QP of one step from its damper rows (A_damp: (R, m), upper_damp: (R,)) and the
    end-effector Jacobian J: (w, m), for m joint coordinates theta (m,) with joint_limits (m, 2)
    or None (planar m = n; spatial m = 2n, theta and limits flattened).

    P = I + w JᵀJ, q = -J⁺ẋ_e - w Jᵀẋ_e (the module docstring's cost, constant dropped), with
    w = settings.tracking_weight · m / ‖J‖²_F, so that w JᵀJ is about tracking_weight times I whatever
    the arm's size. A: (R + w, m), the damper rows (hard, lower = -inf) then the rows of J with
    lower = upper = ẋ_e and penalty μ_k = settings.tracking_penalty / ‖J_k‖: a shortfall δ along axis k
    costs settings.tracking_penalty [rad] times δ / ‖J_k‖, about the joint motion that would make it up.
    The box is |Δθ_i| ≤ max_joint_step, narrowed to the joint limits when the arm has them
    (keeping Δθ = 0 inside). ``reference`` (m,) replaces J⁺ẋ_e as the step the QP stays nearest
    to (a safety filter's: another method's step).
    """
    m = theta.shape[0]
    low = jnp.full((m,), -params.max_joint_step, theta.dtype)
    high = jnp.full((m,), params.max_joint_step, theta.dtype)
    if joint_limits is not None:
        low = jnp.minimum(jnp.maximum(low, joint_limits[:, 0] - theta), 0.0)
        high = jnp.maximum(jnp.minimum(high, joint_limits[:, 1] - theta), 0.0)
    if reference is None:
        reference = pseudoinverse(J, params.damping, params.singular_threshold) @ end_effector_motion
    row_sq = jnp.sum(J**2, axis=1)
    nonzero = row_sq > 0
    row_norm = jnp.where(nonzero, safe_sqrt(row_sq), 1.0)
    size = jnp.sum(row_sq)
    w = settings.tracking_weight * m / jnp.where(size > 0, size, 1.0)
    no_bound = jnp.full(upper_damp.shape, jnp.inf, theta.dtype)
    A = jnp.concatenate([A_damp, J])
    lower = jnp.concatenate([-no_bound, end_effector_motion])
    upper = jnp.concatenate([upper_damp, end_effector_motion])
    penalty = jnp.concatenate([no_bound, settings.tracking_penalty / row_norm])
    P = jnp.eye(m, dtype=theta.dtype) + w * J.T @ J
    q = -reference - w * J.T @ end_effector_motion
    return P, q, A, lower, upper, low, high, penalty


def solve_damper_qp(
    A_damp: jax.Array,
    upper_damp: jax.Array,
    J: jax.Array,
    theta: jax.Array,
    joint_limits: jax.Array | None,
    end_effector_motion: jax.Array,
    params: ControllerParams,
    settings: DamperSettings,
    reference: jax.Array | None = None,
) -> jax.Array:
    """Δθ_qp: (k,) the step's joint step [rad]: :func:`assemble_qp` solved by :func:`solve_qp`,
    then clipped to the box (which the fixed-iteration solution meets only to tolerance)."""
    P, q, A, lower, upper, low, high, penalty = assemble_qp(
        A_damp, upper_damp, J, theta, joint_limits, end_effector_motion, params, settings, reference
    )
    step = solve_qp(P, q, A, lower, upper, low, high, penalty, iterations=settings.iterations, rho=settings.rho)
    return jnp.clip(step, low, high)
