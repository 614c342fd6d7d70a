"""Pseudoinverse control (Eq. 3) for any arm: J⁺, the rate resolution, and the null-space helpers.

Everything here takes the end-effector Jacobian J: (m, k) of k joint coordinates (planar k = n,
spatial k = 2n, angles flattened), so planar and spatial arms share it. Near singular
configurations J⁺ is damped (damped least squares), with a damping that is zero away from them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .numerics import safe_divide, safe_sqrt
from .params import ControllerParams


def _smallest_singular_value_sq(JJt: jax.Array) -> jax.Array:
    """σ_min² of J from the 2 × 2 or 3 × 3 matrix J Jᵀ, in closed form (m × m otherwise)."""
    if JJt.shape == (2, 2):
        a, b, c = JJt[0, 0], JJt[0, 1], JJt[1, 1]
        half_gap_sq = ((a - c) / 2) ** 2 + b**2
        half_gap = safe_sqrt(half_gap_sq)
        return jnp.maximum((a + c) / 2 - half_gap, 0.0)
    if JJt.shape == (3, 3):
        return jnp.maximum(smallest_eigenvalue_3x3(JJt), 0.0)
    return jnp.maximum(jnp.linalg.eigvalsh(JJt)[0], 0.0)


def _null_vector(M: jax.Array) -> jax.Array:
    """(3,) unit vector normal to the rows of a rank-2 M: their largest cross product."""
    c01, c02, c12 = jnp.cross(M[0], M[1]), jnp.cross(M[0], M[2]), jnp.cross(M[1], M[2])
    n01, n02, n12 = (jnp.sum(c * c) for c in (c01, c02, c12))
    best = jnp.where(n01 >= jnp.maximum(n02, n12), c01, jnp.where(n02 >= n12, c02, c12))  # selects, not a gather
    largest = jnp.maximum(n01, jnp.maximum(n02, n12))
    return jnp.where(largest > 0, best / safe_sqrt(jnp.where(largest > 0, largest, 1.0)), jnp.eye(3, dtype=M.dtype)[0])


def _smallest_eigenpair_3x3(A: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(λ_min, its unit eigenvector) of a symmetric 3 × 3 matrix, in closed form.

    The trigonometric formula, λ = q + p β with β an eigenvalue of B = (A - qI)/p, loses half the
    digits of an eigenvalue close to another one (arccos near ±1). So it is used only for the
    eigenvalue set apart from the other two (each is ≥ 1.7 p from the rest): λ_min itself when
    det B ≤ 0; otherwise λ_max, whose eigenvector v is found, and λ_min is the smaller eigenvalue of
    A restricted to v⊥ (2 × 2, stable formula). Near rank 1 (a near-straight spatial arm: the two
    smaller eigenvalues close) that keeps λ_min to a few eps · trace (tests/test_linalg.py).
    """
    eye = jnp.eye(3, dtype=A.dtype)
    q = jnp.trace(A) / 3
    centred = A - q * eye
    off = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    p = safe_sqrt((jnp.sum(jnp.diagonal(centred) ** 2) + 2 * off) / 6)
    B = centred / jnp.where(p > 0, p, 1.0)
    half_det = (
        B[0, 0] * (B[1, 1] * B[2, 2] - B[1, 2] * B[2, 1])
        - B[0, 1] * (B[1, 0] * B[2, 2] - B[1, 2] * B[2, 0])
        + B[0, 2] * (B[1, 0] * B[2, 1] - B[1, 1] * B[2, 0])
    ) / 2
    phi = jnp.arccos(jnp.clip(half_det, -1.0, 1.0)) / 3
    low_apart = half_det <= 0  # λ_min is the eigenvalue set apart (else λ_max is)
    beta = jnp.where(low_apart, 2 * jnp.cos(phi + 2 * jnp.pi / 3), 2 * jnp.cos(phi))
    v = _null_vector(B - beta * eye)  # scaled by p: no overflow or underflow in float32
    # The other two eigenvalues: A on the plane v⊥, in an orthonormal basis (e1, e2) of it.
    helper = jnp.where(jnp.abs(v[0]) < 0.9, eye[0], eye[1])
    e1 = jnp.cross(v, helper)
    e1 = e1 / safe_sqrt(jnp.sum(e1 * e1))
    e2 = jnp.cross(v, e1)
    a, b, c = e1 @ A @ e1, e1 @ A @ e2, e2 @ A @ e2
    small = (a + c) / 2 - safe_sqrt(((a - c) / 2) ** 2 + b**2)
    # Its eigenvector in the plane: normal to the larger row of S - small I; any, if S = small I.
    r1, r2 = jnp.stack([b, small - a]), jnp.stack([small - c, b])
    u = jnp.where(jnp.sum(r1 * r1) >= jnp.sum(r2 * r2), r1, r2)
    norm = safe_sqrt(jnp.sum(u * u))
    u = jnp.where(norm > 0, u / jnp.where(norm > 0, norm, 1.0), jnp.stack([jnp.ones_like(a), jnp.zeros_like(a)]))
    value = jnp.where(low_apart, q + p * beta, small)
    vector = jnp.where(low_apart, v, u[0] * e1 + u[1] * e2)
    return value, vector


@jax.custom_jvp
def smallest_eigenvalue_3x3(A: jax.Array) -> jax.Array:
    """() the smallest eigenvalue of a symmetric 3 × 3 matrix, in closed form
    (:func:`_smallest_eigenpair_3x3`).

    Not ``jnp.linalg.eigvalsh``: on CPU that is a LAPACK call per matrix with transposes around
    it, under vmap about 40 % of a 3-D rollout of the pseudoinverse alone (docs/performance.md).
    Within a few eps · trace of LAPACK's (tests/test_linalg.py); its derivative is vᵀ dA v, v the
    eigenvector (the trigonometric formula's own is 0·∞ where two eigenvalues meet).
    """
    return _smallest_eigenpair_3x3(A)[0]


@smallest_eigenvalue_3x3.defjvp
def _smallest_eigenvalue_3x3_jvp(primals, tangents):
    (A,), (dA,) = primals, tangents
    value, v = _smallest_eigenpair_3x3(A)
    return value, v @ dA @ v


def _inverse_spd_3x3(A: jax.Array) -> jax.Array:
    """A⁻¹ of a symmetric positive definite 3 × 3 matrix by its Cholesky factor, written out: not
    ``jnp.linalg.inv``, an LU call per matrix on CPU (as above), nor the adjugate, whose
    determinant cancels when A is ill-conditioned (near a singularity, where J⁺ is damped)."""
    tiny = jnp.finfo(A.dtype).tiny
    l00 = jnp.sqrt(jnp.maximum(A[0, 0], tiny))
    l10, l20 = A[1, 0] / l00, A[2, 0] / l00
    l11 = jnp.sqrt(jnp.maximum(A[1, 1] - l10 * l10, tiny))
    l21 = (A[2, 1] - l20 * l10) / l11
    l22 = jnp.sqrt(jnp.maximum(A[2, 2] - l20 * l20 - l21 * l21, tiny))
    m00, m11, m22 = 1 / l00, 1 / l11, 1 / l22  # M = L⁻¹, lower triangular
    m10 = -l10 * m00 * m11
    m21 = -l21 * m11 * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    zero = jnp.zeros_like(m00)
    M = jnp.stack([jnp.stack([m00, zero, zero]), jnp.stack([m10, m11, zero]), jnp.stack([m20, m21, m22])])
    return M.T @ M  # A⁻¹ = L⁻ᵀ L⁻¹


def inverse_spd(A: jax.Array) -> jax.Array:
    """A⁻¹ of a symmetric positive definite (n, n) matrix by Gauss–Jordan elimination without
    pivoting (stable for SPD: every pivot is a Schur complement's diagonal, positive).

    Not LAPACK's Cholesky (``cho_factor``): a LAPACK call per matrix is slow under ``vmap`` on
    CPU, and in jaxlib 0.10.2 a program with LAPACK calls can hang when it runs on several CPU
    devices at once (seen with the 3-D damper's QP sharded over two; batch.cpu_device_per_core).
    """
    assert A.ndim == 2 and A.shape[0] == A.shape[1], f"A must be (n, n), got {A.shape}"
    n = A.shape[-1]
    M = jnp.concatenate([A, jnp.eye(n, dtype=A.dtype)], axis=-1)
    rows = jnp.arange(n)
    for j in range(n):
        row = M[j] / M[j, j]
        M = jnp.where((rows == j)[:, None], row[None, :], M - M[:, j : j + 1] * row[None, :] * (rows != j)[:, None])
    return M[:, n:]


def pseudoinverse(J: jax.Array, damping: jax.Array, singular_threshold: jax.Array) -> jax.Array:
    """J⁺: (n, m), Jᵀ (J Jᵀ + λ² I)⁻¹ for J: (m, n) (Eq. 3, damped near singularities).

    λ² = damping² · (1 - (σ_min / singular_threshold)²) when σ_min < singular_threshold and 0
    otherwise, so away from singularities J⁺ is the paper's exact Jᵀ (J Jᵀ)⁻¹.
    """
    m = J.shape[0]
    JJt = J @ J.T
    sigma_sq = _smallest_singular_value_sq(JJt)
    lam_sq = damping**2 * jnp.maximum(1.0 - sigma_sq / singular_threshold**2, 0.0)
    # At an exact singularity with damping 0, J Jᵀ has no inverse: a λ² of 64 eps · trace (only
    # there) gives the limit of damped least squares, which is finite (the Moore–Penrose J⁺).
    scale = 64 * jnp.finfo(J.dtype).eps * jnp.trace(JJt)  # σ_min² this small is rounding noise
    lam_sq = lam_sq + jnp.where(sigma_sq <= scale, jnp.maximum(scale, jnp.finfo(J.dtype).eps), 0.0)
    A = JJt + lam_sq * jnp.eye(m, dtype=J.dtype)
    if m == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        inv = jnp.stack([jnp.stack([A[1, 1], -A[0, 1]]), jnp.stack([-A[1, 0], A[0, 0]])]) / det
    elif m == 3:
        inv = _inverse_spd_3x3(A)
    else:
        inv = inverse_spd(A)
    return J.T @ inv


def resolve_rates(J: jax.Array, end_effector_motion: jax.Array, z: jax.Array, params: ControllerParams) -> jax.Array:
    """Δθ: (n,) joint step J⁺ẋ_e + s · k_z (I - J⁺J) z (Eq. 3), with |Δθ_i| ≤ max_joint_step.

    The paper has s = 1. Here s ∈ [0, 1] is the largest null-space share that keeps every joint
    within the bound (task priority: tracking first); if tracking alone exceeds it, the tracking
    part is scaled down as a whole, keeping its direction.
    """
    track, null, share = rate_terms(J, end_effector_motion, z, params)
    return track + share * null


def rate_terms(
    J: jax.Array, end_effector_motion: jax.Array, z: jax.Array, params: ControllerParams
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The parts of :func:`resolve_rates`' step: the tracking part (n,), the null-space part
    k_z (I - J⁺J) z (n,) and the share s () of it that the joint-step bound leaves."""
    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    bound = params.max_joint_step
    track = J_pinv @ end_effector_motion
    largest = jnp.max(jnp.abs(track))
    track = track * jnp.minimum(1.0, bound / jnp.where(largest > 0, largest, 1.0))
    z = params.null_space_gain * z
    null = z - J_pinv @ (J @ z)
    return track, null, share_left(track, null, bound)


def share_left(base: jax.Array, null: jax.Array, bound: jax.Array) -> jax.Array:
    """s ∈ [0, 1]: the largest share of ``null`` (n,) that keeps every |base_i + s null_i| ≤ bound."""
    # Per joint, |base_i + s null_i| ≤ bound holds for s ≤ (bound - sign(null_i) base_i) / |null_i|.
    moving = jnp.abs(null) > 0
    room = (bound - jnp.sign(null) * base) / jnp.where(moving, jnp.abs(null), 1.0)
    return jnp.clip(jnp.min(jnp.where(moving, room, 1.0)), 0.0, 1.0)


def null_space_part(
    J: jax.Array, step: jax.Array, end_effector_motion: jax.Array, params: ControllerParams
) -> jax.Array:
    """z: (k,) = (I - J⁺J)(Δθ - J⁺ẋ_e) / k_z [rad/step], the z for which Eq. 3 gives back Δθ.

    :func:`resolve_rates` forms J⁺ẋ_e + s k_z (I - J⁺J) z, which with this z is Δθ exactly when
    the step keeps the end-effector motion (J Δθ = ẋ_e, J⁺ undamped), s = 1 and k_z ≠ 0; the
    part of Δθ off the end-effector motion is dropped (tracking comes first, as for every method).
    """
    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    v = step - J_pinv @ end_effector_motion
    null = v - J_pinv @ (J @ v)
    return safe_divide(null, params.null_space_gain)


def escape_in_null_space(
    J: jax.Array,
    J_o: jax.Array,
    closest: jax.Array,
    normal: jax.Array,
    end_effector_motion: jax.Array,
    params: ControllerParams,
) -> jax.Array:
    """Maciejewski–Klein's z: (m,) from the end-effector Jacobian J: (w, m), the closest point's
    Jacobian J_o: (w, m), its clearance () and unit escape direction (w,); zero beyond d_s."""
    m = J.shape[1]
    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    null = jnp.eye(m, dtype=J.dtype) - J_pinv @ J
    ratio = jnp.clip(closest / params.safe_distance, 0.0, 1.0)
    speed = params.rotation_step * params.safe_distance * (1.0 - ratio) ** 2
    escape = speed * normal
    A = J_o @ null
    z = pseudoinverse(A, params.damping, params.singular_threshold) @ (escape - J_o @ (J_pinv @ end_effector_motion))
    return jnp.where(closest < params.safe_distance, z, 0.0)
