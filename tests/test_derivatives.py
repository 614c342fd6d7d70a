"""The geometry's derivative rules (custom JVPs over the winning candidate's closed form) against
finite differences, to second order, batched and compiled as a tuning program runs them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture.planar import geometry

RNG = np.random.default_rng(2024)
N = 400
# A rectangle padded to 6 vertices, and segments around, across and inside it (~15% penetrating).
SQUARE = jnp.asarray([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
P0 = RNG.normal(size=(N, 2)) * 1.5 + [1.0, 0.5]
P1 = P0 + RNG.normal(size=(N, 2))
X = jnp.asarray(np.concatenate([P0, P1], axis=1))

FUNCTIONS = {
    "signed_distance": lambda x: geometry.signed_distance(x[:2], x[2:], SQUARE),
    "escape_terms": lambda x: jnp.dot(
        jnp.array([1.0, 0.3, -0.7, 0.5, 1.1]), jnp.stack(geometry.escape_terms(x[:2], x[2:], SQUARE))
    ),
}  # the full functions' gradients against differences: tests/test_geometry.py


def central(fn, x, step):
    """(N, 4, ...) central differences of a batched fn at x along each coordinate."""
    rows = []
    for e in np.eye(4):
        shift = jnp.asarray(step * e)[None, :]
        rows.append((np.asarray(fn(x + shift)) - np.asarray(fn(x - shift))) / (2 * step))
    return np.stack(rows, axis=1)


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_gradient_and_hessian_match_finite_differences(name):
    f = FUNCTIONS[name]
    grad = jax.jit(jax.vmap(jax.grad(f)))
    # Hessian by blocks in (p0, p1), as a user writing jax.hessian(fn, argnums=(0, 1)) gets it: the
    # form that met XLA copying a tie-break differently into two kernels (see geometry._selection).
    blocks = jax.jit(jax.vmap(jax.hessian(lambda a, b: f(jnp.concatenate([a, b])), argnums=(0, 1))))(X[:, :2], X[:, 2:])
    hessian = np.block(
        [[np.asarray(blocks[0][0]), np.asarray(blocks[0][1])], [np.asarray(blocks[1][0]), np.asarray(blocks[1][1])]]
    )
    value = jax.jit(jax.vmap(f))
    g = np.asarray(grad(X))
    fd1, fd1_half = central(value, X, 1e-6), central(value, X, 5e-7)
    fd2, fd2_half = central(grad, X, 1e-6), central(grad, X, 5e-7)
    # Only where the function is smooth at this scale (both steps agree): across a change of the
    # winning candidate a finite difference means nothing.
    smooth = (np.abs(fd1 - fd1_half).max(axis=1) < 1e-6) & (np.abs(fd2 - fd2_half).reshape(N, -1).max(axis=1) < 1e-4)
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(g[smooth], fd1[smooth], atol=1e-6)
    np.testing.assert_allclose(hessian[smooth], fd2[smooth], atol=1e-4)


OUTPUTS = {
    "signed_distance": FUNCTIONS["signed_distance"],
    "escape_terms": lambda x: geometry.escape_terms(x[:2], x[2:], SQUARE),
    "turning_terms": lambda x: geometry.turning_terms(x[:2], x[2:], SQUARE),
    "signed_segment_polygon_distance": lambda x: geometry.signed_segment_polygon_distance(x[:2], x[2:], SQUARE),
    "segment_polygon_distance": lambda x: geometry.segment_polygon_distance(x[:2], x[2:], SQUARE),
}


@pytest.mark.parametrize("name", sorted(OUTPUTS))
def test_values_under_differentiation_are_the_fast_values(name):
    """Differentiated, the outputs come from the closed forms (geometry._exact_jvp): they equal
    the fast loop's to rounding, so a rollout under jvp or grad follows the plain one."""
    f = OUTPUTS[name]
    plain = jax.jit(jax.vmap(f))(X)
    primal = jax.jit(jax.vmap(lambda x: jax.jvp(f, (x,), (jnp.ones(4),))[0]))(X)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(primal)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
