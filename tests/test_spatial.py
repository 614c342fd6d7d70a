"""Spatial kinematics (Eqs. 7, 15–17): an independent NumPy product, autodiff, and the inverse."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxposture.core.linalg import pseudoinverse
from jaxposture.spatial import kinematics as spatial


def _arm(n, seed=0):
    rng = np.random.default_rng(seed)
    return spatial.SpatialArm(lengths=jnp.asarray(rng.uniform(0.5, 2.0, n)), base=jnp.asarray(rng.normal(size=3)))


def _theta(rng, n, low=0.1, high=np.pi - 0.1):
    """Random angles away from the two-angle singularity, θ_2 of either sign."""
    angle1 = rng.uniform(-np.pi, np.pi, n)
    angle2 = rng.uniform(low, high, n) * rng.choice([-1.0, 1.0], n)
    return np.stack([angle1, angle2], axis=-1)


def _numpy_link_vectors(lengths, theta):
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def ry(b):
        return np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])

    frame, out = np.eye(3), []
    for l, (a, b) in zip(lengths, theta):
        frame = frame @ rz(a) @ ry(b)  # Eq. (16), accumulated as in Eq. (7)
        out.append(frame @ np.array([0.0, 0.0, l]))
    return np.array(out)


link_vectors = jax.jit(spatial.link_vectors)
jacobian = jax.jit(spatial.jacobian)
joint_angles = jax.jit(spatial.joint_angles)


@jax.jit
def _jacfwd(arm, theta):
    flat = lambda t: spatial.end_effector(arm, t.reshape(-1, 2))  # noqa: E731
    return jax.jacfwd(flat)(theta.reshape(-1))


def test_link_vectors_match_a_numpy_product_of_rotations():
    arm = _arm(7)
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta = rng.uniform(-np.pi, np.pi, (7, 2))
        expected = _numpy_link_vectors(np.asarray(arm.lengths), theta)
        np.testing.assert_allclose(link_vectors(arm, jnp.asarray(theta)), expected, atol=1e-12)
    H = spatial.joint_positions(arm, jnp.asarray(theta))
    assert H.shape == (8, 3)
    np.testing.assert_allclose(H[0], arm.base)
    np.testing.assert_allclose(H[-1], spatial.end_effector(arm, jnp.asarray(theta)), atol=1e-12)
    np.testing.assert_allclose(np.diff(H, axis=0), expected, atol=1e-12)


def test_jacobian_matches_jacfwd():
    n = 7
    arm = _arm(n)
    rng = np.random.default_rng(2)
    for _ in range(20):
        theta = jnp.asarray(rng.uniform(-np.pi, np.pi, (n, 2)))
        J = jacobian(arm, theta)
        assert J.shape == (3, 2 * n)
        np.testing.assert_allclose(J, _jacfwd(arm, theta), atol=1e-12)
    straight = jnp.zeros((n, 2))  # θ_2 = 0 everywhere: the two-angle singularity
    np.testing.assert_allclose(jacobian(arm, straight), _jacfwd(arm, straight), atol=1e-12)


def test_null_space_projection_does_not_move_the_end_effector():
    arm = _arm(7)
    rng = np.random.default_rng(3)
    for _ in range(20):
        J = jacobian(arm, jnp.asarray(rng.uniform(-np.pi, np.pi, (7, 2))))
        z = jnp.asarray(rng.normal(size=14))
        J_pinv = pseudoinverse(J, damping=0.0, singular_threshold=1e-3)
        np.testing.assert_allclose(J @ (z - J_pinv @ (J @ z)), 0.0, atol=1e-10)
        np.testing.assert_allclose(J_pinv, np.linalg.pinv(np.asarray(J)), atol=1e-10)


def test_inverse_of_eq17_round_trips():
    """θ → O → θ^d gives θ back (mod 2π) on its own branch, θ_2 of either sign."""
    arm = _arm(7)
    rng = np.random.default_rng(4)
    for _ in range(30):
        theta = jnp.asarray(_theta(rng, 7))
        O = link_vectors(arm, theta)
        recovered = joint_angles(O, theta)
        # The √ε bias (spatial.relative_angles) moves θ_1 by at most √ε / sin θ_2.
        np.testing.assert_allclose(np.sin(recovered - theta), 0.0, atol=1e-7)
        np.testing.assert_allclose(np.cos(recovered - theta), 1.0, atol=1e-12)
        np.testing.assert_allclose(link_vectors(arm, recovered), O, atol=1e-7)
    # A guess near the other solution of joint 1, (θ_11 + π, -θ_12), gets that solution (the
    # children's angles then follow the flipped frame) and the same orientations.
    guess = theta.at[0].set(jnp.stack([theta[0, 0] + np.pi, -theta[0, 1]]) + 0.1)
    flipped = joint_angles(O, guess)
    np.testing.assert_allclose(np.sin(flipped[0] - guess[0] + 0.1), 0.0, atol=1e-7)
    np.testing.assert_allclose(link_vectors(arm, flipped), O, atol=1e-7)


def test_inverse_keeps_theta1_at_the_singularity_and_has_finite_gradients():
    arm = _arm(7)
    rng = np.random.default_rng(5)
    theta = _theta(rng, 7)
    theta[[0, 2, 3], 1] = 0.0  # straight joints: θ_1 undefined
    theta = jnp.asarray(theta)
    O = link_vectors(arm, theta)
    recovered = joint_angles(O, theta)
    np.testing.assert_allclose(np.sin(recovered - theta), 0.0, atol=1e-7)
    np.testing.assert_allclose(link_vectors(arm, recovered), O, atol=1e-12)

    @jax.jit
    def grads(O, theta):
        return jax.grad(lambda o, t: jnp.sum(jnp.sin(spatial.joint_angles(o, t))), argnums=(0, 1))(O, theta)

    for th in (theta, jnp.zeros((7, 2)), jnp.zeros((7, 2)).at[:, 1].set(np.pi)):
        g_O, g_theta = grads(link_vectors(arm, th), th)
        assert np.all(np.isfinite(g_O)) and np.all(np.isfinite(g_theta))
    # A straight arm: O along ẑ, θ_1 is kept exactly.
    straight = jnp.zeros((7, 2)).at[:, 0].set(jnp.asarray(rng.uniform(-3, 3, 7)))
    np.testing.assert_allclose(joint_angles(link_vectors(arm, straight), straight), straight, atol=1e-15)


def test_vmap_equals_a_loop():
    arm = _arm(7)
    thetas = jnp.asarray(np.random.default_rng(6).uniform(-np.pi, np.pi, (4, 7, 2)))
    batched = jax.jit(jax.vmap(spatial.jacobian, in_axes=(None, 0)))(arm, thetas)
    for theta, J in zip(thetas, batched):
        np.testing.assert_allclose(J, jacobian(arm, theta), atol=1e-13)


def test_float32_kinematics():
    arm = spatial.SpatialArm(lengths=jnp.ones(3, jnp.float32), base=jnp.zeros(3, jnp.float32))
    theta = jnp.asarray(np.random.default_rng(7).uniform(-1, 1, (3, 2)), jnp.float32)
    assert jacobian(arm, theta).dtype == jnp.float32
    expected = _numpy_link_vectors(np.ones(3), np.asarray(theta, np.float64))
    np.testing.assert_allclose(link_vectors(arm, theta), expected, atol=1e-5)
    recovered = joint_angles(link_vectors(arm, theta), theta)
    np.testing.assert_allclose(link_vectors(arm, recovered), expected, atol=1e-3)  # √ε32 bias
