"""The 3 × 3 closed forms behind the spatial pseudoinverse (core/linalg.py), against numpy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture.core import linalg
from jaxposture.spatial.kinematics import SpatialArm, jacobian


def _gram_matrices(count=400, seed=0):
    """J Jᵀ of random 3 × 18 Jacobians (a 9-link spatial arm), a quarter nearly rank 2."""
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(count, 3, 18)) * rng.uniform(0.01, 3.0, size=(count, 1, 1))
    J[::4, 2] = 0.5 * J[::4, 0] + 0.3 * J[::4, 1] + 1e-4 * rng.normal(size=(count // 4, 18))
    return np.einsum("bij,bkj->bik", J, J)


def test_smallest_eigenvalue_equals_lapack():
    A = _gram_matrices()
    ours = np.asarray(jax.jit(jax.vmap(linalg.smallest_eigenvalue_3x3))(jnp.asarray(A)))
    reference = np.linalg.eigvalsh(A)[:, 0]
    scale = np.trace(A, axis1=1, axis2=2)
    assert np.max(np.abs(ours - reference) / scale) < 1e-13  # float64: rounding of the trace's size


def test_smallest_eigenvalue_derivative_equals_lapack_and_finite_differences():
    A = jnp.asarray(_gram_matrices(64, seed=1))
    rng = np.random.default_rng(2)
    dA = rng.normal(size=A.shape)
    dA = jnp.asarray(dA + np.swapaxes(dA, 1, 2))
    ours = jax.vmap(lambda a, t: jax.jvp(linalg.smallest_eigenvalue_3x3, (a,), (t,))[1])(A, dA)
    lapack = jax.vmap(lambda a, t: jax.jvp(lambda m: jnp.linalg.eigvalsh(m)[0], (a,), (t,))[1])(A, dA)
    np.testing.assert_allclose(ours, lapack, rtol=1e-9, atol=1e-12)
    eps = 1e-6
    fd = (np.linalg.eigvalsh(np.asarray(A + eps * dA))[:, 0] - np.linalg.eigvalsh(np.asarray(A - eps * dA))[:, 0]) / (
        2 * eps
    )
    np.testing.assert_allclose(ours, fd, rtol=1e-5, atol=1e-7)


def _rotated(eigenvalues, count, seed):
    """Symmetric matrices with the given eigenvalues, in random orientations (float64)."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(count, 3, 3)))[0]
    return np.einsum("bij,j,bkj->bik", Q, np.asarray(eigenvalues, float), Q)


@pytest.mark.parametrize(
    "eigenvalues",
    [(0.0, 0.0, 4.0), (1e-6, 1e-6, 4.0), (0.0, 1e-4, 4.0), (0.0, 4.0, 4.0), (2.0, 2.0, 2.0), (1e-5, 1.0, 2.0)],
)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_smallest_eigenvalue_where_eigenvalues_meet(eigenvalues, dtype):
    """Two or three eigenvalues equal or close, rotated (the trigonometric formula alone loses
    half the digits where the two smaller meet): within a few eps · trace of the truth, and a
    finite derivative, as LAPACK's."""
    A = _rotated(eigenvalues, 200, seed=4)
    ours = np.asarray(jax.vmap(linalg.smallest_eigenvalue_3x3)(jnp.asarray(A, dtype)), np.float64)
    truth = np.linalg.eigvalsh(A.astype(dtype).astype(np.float64))[:, 0]
    assert np.max(np.abs(ours - truth)) <= 8 * np.finfo(dtype).eps * sum(eigenvalues)
    gradient = jax.vmap(jax.grad(linalg.smallest_eigenvalue_3x3))(jnp.asarray(A, dtype))
    assert np.all(np.isfinite(gradient))
    np.testing.assert_allclose(np.trace(gradient, axis1=1, axis2=2), 1.0, rtol=1e-4)  # d λ / d(tI) = 1


def _reference_pseudoinverse(J, damping, threshold, eps=None):
    """The pseudoinverse as the package computed it before its closed forms: LAPACK's eigvalsh and
    inv. ``eps``: the machine epsilon of its rounding-noise floor (default: J's dtype's), so that a
    float64 J can give the exact value of the float32 formula."""
    eps = jnp.finfo(J.dtype).eps if eps is None else eps
    JJt = J @ J.T
    sigma_sq = jnp.maximum(jnp.linalg.eigvalsh(JJt)[0], 0.0)
    lam_sq = damping**2 * jnp.maximum(1.0 - sigma_sq / threshold**2, 0.0)
    scale = 64 * eps * jnp.trace(JJt)
    lam_sq = lam_sq + jnp.where(sigma_sq <= scale, jnp.maximum(scale, eps), 0.0)
    return J.T @ jnp.linalg.inv(JJt + lam_sq * jnp.eye(3, dtype=J.dtype))


def test_the_3d_pseudoinverse_equals_lapacks_near_a_straight_arm_in_float32():
    """θ ≈ 0 is the spatial arm's home pose, where J Jᵀ is close to rank 1 and J⁺ is damped."""
    arm = SpatialArm(lengths=jnp.asarray([2.0, 1.8, 1.6, 1.4, 1.2, 1.0, 0.9, 0.8, 0.7], jnp.float32), base=jnp.zeros(3))
    rng = np.random.default_rng(5)
    spread = rng.choice([1e-3, 1e-2, 0.05, 0.3], size=(300, 1, 1))
    theta = jnp.asarray(rng.normal(size=(300, 9, 2)) * spread, jnp.float32)
    J = jax.vmap(lambda t: jacobian(arm, t))(theta).astype(jnp.float32)
    damping, threshold = jnp.float32(0.05), jnp.float32(0.1)
    ours = jax.vmap(lambda j: linalg.pseudoinverse(j, damping, threshold))(J)
    reference = jax.vmap(lambda j: _reference_pseudoinverse(j, damping, threshold))(J)
    worst = np.max(np.linalg.norm(ours - reference, axis=(1, 2)) / np.linalg.norm(reference, axis=(1, 2)))
    assert worst < 1e-3  # float32 rounding of both; the smallest eigenvalue's error alone was ~1e2
    assert np.mean(np.linalg.svd(np.asarray(J, np.float64), compute_uv=False)[:, 2] < threshold) > 0.2  # damped cases


@pytest.mark.parametrize(
    "singular_values", [(0.0, 0.1, 10.0), (0.0, 0.01, 10.0), (1e-3, 1e-3, 10.0), (0.05, 0.2, 10.0)]
)
def test_the_damped_pseudoinverse_equals_lapacks_when_ill_conditioned(singular_values):
    rng = np.random.default_rng(6)
    U = np.linalg.qr(rng.normal(size=(100, 3, 3)))[0]
    V = np.linalg.qr(rng.normal(size=(100, 18, 18)))[0][:, :, :3]
    J = jnp.asarray(np.einsum("bij,j,bkj->bik", U, np.asarray(singular_values), V), jnp.float32)
    damping, threshold = jnp.float32(0.05), jnp.float32(0.1)
    ours = np.asarray(jax.vmap(lambda j: linalg.pseudoinverse(j, damping, threshold))(J), np.float64)
    lapack = np.asarray(jax.vmap(lambda j: _reference_pseudoinverse(j, damping, threshold))(J), np.float64)
    # The oracle: the same float32 formula evaluated in float64 (LAPACK). Against it, ours is as
    # accurate as LAPACK in float32 (the two float32 results differ by ~1e-3 of the largest entry,
    # by a little more or less on different CPUs).
    eps32 = float(np.finfo(np.float32).eps)
    exact = np.asarray(jax.vmap(lambda j: _reference_pseudoinverse(j, 0.05, 0.1, eps32))(jnp.asarray(J, jnp.float64)))
    assert np.all(np.isfinite(ours))
    error, lapack_error = (np.max(np.abs(x - exact)) / np.max(np.abs(exact)) for x in (ours, lapack))
    assert error <= max(1.5 * lapack_error, 1e-5), (error, lapack_error)
    assert error < 3e-3


def test_the_3d_pseudoinverse_equals_numpys_away_from_singularities():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(50, 3, 18))
    ours = jax.vmap(lambda j: linalg.pseudoinverse(j, jnp.asarray(0.05), jnp.asarray(1e-3)))(jnp.asarray(J))
    np.testing.assert_allclose(ours, np.linalg.pinv(J), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("n", [1, 4, 20])
@pytest.mark.parametrize("condition", [1e1, 1e6])
def test_inverse_spd_is_numpy_inverse(n, condition):
    """Gauss–Jordan without pivoting on random SPD matrices of a given condition number, float64,
    against numpy's LU inverse (relative to ‖A⁻¹‖), and its derivative against -A⁻¹ dA A⁻¹."""
    rng = np.random.default_rng(n)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = (Q * np.geomspace(1.0, 1.0 / condition, n)) @ Q.T
    A = (A + A.T) / 2
    got = np.asarray(linalg.inverse_spd(jnp.asarray(A)))
    want = np.linalg.inv(A)
    assert np.max(np.abs(got - want)) <= 1e-13 * condition * np.max(np.abs(want))
    single = np.asarray(linalg.inverse_spd(jnp.asarray(A, jnp.float32)), np.float64)  # as the CLI runs
    assert np.max(np.abs(single - want)) <= 8 * n * np.finfo(np.float32).eps * condition * np.max(np.abs(want))
    dA = rng.normal(size=(n, n))
    dA = (dA + dA.T) / 2
    _, tangent = jax.jvp(linalg.inverse_spd, (jnp.asarray(A),), (jnp.asarray(dA),))
    exact = -want @ dA @ want
    assert np.max(np.abs(tangent - exact)) <= 1e-12 * condition * np.max(np.abs(exact))
