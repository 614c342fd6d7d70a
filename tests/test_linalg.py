"""The 3 × 3 closed forms behind the spatial pseudoinverse (core/linalg.py), against numpy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture.core import linalg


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


@pytest.mark.parametrize("diagonal", [(4.0, 4.0, 0.0), (2.0, 2.0, 2.0), (0.0, 0.0, 0.0)])
def test_smallest_eigenvalue_at_repeated_eigenvalues(diagonal):
    """A stretched arm's J Jᵀ has its two larger eigenvalues equal: value right, gradient finite."""
    A = jnp.diag(jnp.asarray(diagonal))
    assert float(linalg.smallest_eigenvalue_3x3(A)) == pytest.approx(min(diagonal), abs=1e-12)
    gradient = jax.grad(linalg.smallest_eigenvalue_3x3)(A)
    assert np.all(np.isfinite(gradient))
    if diagonal == (4.0, 4.0, 0.0):  # a simple smallest eigenvalue: dλ/dA = v vᵀ, v = ẑ
        np.testing.assert_allclose(gradient, np.diag([0.0, 0.0, 1.0]), atol=1e-12)


def test_the_3d_pseudoinverse_equals_numpys_away_from_singularities():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(50, 3, 18))
    ours = jax.vmap(lambda j: linalg.pseudoinverse(j, jnp.asarray(0.05), jnp.asarray(1e-3)))(jnp.asarray(J))
    np.testing.assert_allclose(ours, np.linalg.pinv(J), rtol=1e-9, atol=1e-12)
