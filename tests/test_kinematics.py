"""Forward kinematics and the closed-form Jacobian against autodiff and a plain loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp


def _arm(n, dtype=jnp.float64, seed=0):
    rng = np.random.default_rng(seed)
    return jp.PlanarArm(
        lengths=jnp.asarray(rng.uniform(0.5, 3.0, n), dtype), base=jnp.asarray(rng.normal(size=2), dtype)
    )


def test_joint_positions_match_a_plain_loop():
    arm = _arm(7)
    theta = np.random.default_rng(1).uniform(-np.pi, np.pi, 7)
    H = np.asarray(jp.joint_positions(arm, jnp.asarray(theta)))
    point, phi = np.asarray(arm.base), 0.0
    expected = [point.copy()]
    for l, t in zip(np.asarray(arm.lengths), theta):
        phi += t
        point = point + l * np.array([np.cos(phi), np.sin(phi)])
        expected.append(point.copy())
    np.testing.assert_allclose(H, np.array(expected), atol=1e-12)
    assert H.shape == (8, 2)


@pytest.mark.parametrize("n", [3, 7, 11])
def test_jacobian_matches_jacfwd(n):
    arm = _arm(n)
    for seed in range(20):
        theta = jnp.asarray(np.random.default_rng(seed).uniform(-np.pi, np.pi, n))
        J = jp.jacobian(arm, theta)
        J_ad = jax.jacfwd(jp.end_effector, argnums=1)(arm, theta)
        assert J.shape == (2, n)
        np.testing.assert_allclose(J, J_ad, atol=1e-12)


def test_null_space_projection_does_not_move_the_end_effector():
    arm = _arm(9)
    rng = np.random.default_rng(3)
    for _ in range(50):
        theta = jnp.asarray(rng.uniform(-np.pi, np.pi, 9))
        z = jnp.asarray(rng.normal(size=9))
        J = jp.jacobian(arm, theta)
        J_pinv = jp.pseudoinverse(J, damping=0.0, singular_threshold=1e-3)
        null = z - J_pinv @ (J @ z)
        np.testing.assert_allclose(J @ null, 0.0, atol=1e-10)
        np.testing.assert_allclose(J_pinv, np.linalg.pinv(np.asarray(J)), atol=1e-10)


def test_damped_pseudoinverse_is_finite_at_a_straight_arm():
    arm = _arm(5)
    theta = jnp.zeros(5)  # straight: J has rank 1
    J = jp.jacobian(arm, theta)
    J_pinv = jp.pseudoinverse(J, damping=0.05, singular_threshold=0.1)
    assert np.all(np.isfinite(J_pinv))
    g = jax.grad(lambda t: jnp.sum(jp.pseudoinverse(jp.jacobian(arm, t), 0.05, 0.1) ** 2))(theta)
    assert np.all(np.isfinite(g))
