"""Posture generation: the hand-derived Eq. 18 against autodiff, and the step's invariants.

Checks run jitted functions (eagerly, every op compiles on its own), one per shape where tests
share one: the obstacle-free arm is padded to the polygons' shape, (1, 4, 2).
"""

import jax
import jax.numpy as jnp
import numpy as np

import jaxposture as jp
from jaxposture.planar import posture

SQUARE = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


@jax.jit
def _eq19_grad_and_eq18(angle, length, pivot, lever, k, O, normal):
    """d(Eq. 19)/dθ by autodiff and Eq. 18 by hand, in one compiled function."""
    grad = jax.grad(posture.squared_distance)(angle, length, pivot, lever, k)
    return grad, posture.scaled_gradient(O, lever, normal)


def test_eq18_by_hand_matches_grad_of_eq19():
    rng = np.random.default_rng(0)
    for _ in range(200):
        length = rng.uniform(0.5, 3.0)
        angle = rng.uniform(-np.pi, np.pi)
        pivot = rng.normal(size=2)
        lever = rng.uniform(0.0, length)
        k = rng.normal(size=2) * 3
        O = length * np.array([np.cos(angle), np.sin(angle)])
        h = pivot - lever / length * O
        d = np.linalg.norm(h - k)
        grad, by_hand = _eq19_grad_and_eq18(
            jnp.asarray(angle), length, pivot, lever, k, jnp.asarray(O), jnp.asarray((h - k) / d)
        )
        np.testing.assert_allclose(by_hand, grad / (d * length), rtol=1e-9, atol=1e-12)


_distance = jax.jit(jp.segment_polygon_distance)


@jax.jit
def _d_sq_grad(angle, length, pivot):
    def d_sq(a):
        O = length * jnp.stack([jnp.cos(a), jnp.sin(a)])
        return jp.segment_polygon_distance(pivot - O, pivot, SQUARE)[0] ** 2

    return jax.grad(d_sq)(angle)


def test_eq18_matches_derivative_of_the_true_distance():
    """Envelope theorem: turning the link about its distal end changes d² as Eq. 18 says."""
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 100:
        pivot = jnp.asarray(rng.uniform(-1, 3, 2))
        length, angle = rng.uniform(0.5, 2.0), rng.uniform(-np.pi, np.pi)

        d, h, k = _distance(pivot - length * jnp.array([np.cos(angle), np.sin(angle)]), pivot, SQUARE)
        if d < 0.05:
            continue
        O = length * jnp.array([np.cos(angle), np.sin(angle)])
        lever = jnp.linalg.norm(pivot - h)
        by_hand = posture.scaled_gradient(O, lever, (h - k) / d) * d * length
        np.testing.assert_allclose(by_hand, _d_sq_grad(jnp.asarray(angle), length, pivot), rtol=1e-6, atol=1e-9)
        checked += 1


_escape_angles = jax.jit(posture.escape_angles)


def test_escape_turns_the_link_away_and_is_zero_beyond_ds():
    pivot = jnp.array([3.0, 1.5])
    orientation = jnp.array([1.6, 0.6])  # link from (1.4, 0.9) up to (3, 1.5), right of the square
    vertices = SQUARE[None]
    active = jnp.array([True])
    angles, d = _escape_angles(pivot, orientation, vertices, active, 0.0, 0.7, jnp.radians(10.0))
    np.testing.assert_allclose(d, 0.4, atol=1e-12)
    # Turning by the escape angle about the pivot increases the distance.
    new = posture._rotate(orientation, angles[0])
    assert angles[0] > 0
    assert _distance(pivot - new, pivot, SQUARE)[0] > 0.4 + 0.01
    far, _ = _escape_angles(pivot, orientation, vertices, active, 0.0, 0.3, jnp.radians(10.0))
    assert far[0] == 0.0
    inactive, d_inactive = _escape_angles(pivot, orientation, vertices, jnp.array([False]), 0.0, 0.7, 0.17)
    assert inactive[0] == 0.0 and jnp.isinf(d_inactive[0])


def test_compromise_is_eq21():
    np.testing.assert_allclose(posture.compromise(jnp.array([0.1, 0.3, -0.2, -0.05, 0.0])), 0.3 - 0.2)
    np.testing.assert_allclose(posture.compromise(jnp.array([0.1, 0.2])), 0.2)
    np.testing.assert_allclose(posture.compromise(jnp.zeros(3)), 0.0)


def _scene_arm():
    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.8, 1.6, 1.4, 1.2]), base=jnp.zeros(2), radius=jnp.asarray(0.0))
    theta = jnp.radians(jnp.array([60.0, -30.0, -20.0, -10.0, 0.0]))
    return arm, theta


@jax.jit
def _rotations_and_z(arm, theta, vertices, active, motion, params):
    """desired_rotations' Δθ̃ and posture_velocity's z, in one compiled function."""
    rotations, _ = jp.desired_rotations(arm, theta, vertices, active, motion, params)
    return rotations, jp.posture_velocity(arm, theta, vertices, active, motion, params)


_end_effector = jax.jit(jp.end_effector)


def test_without_obstacles_distal_links_keep_their_orientation_and_the_base_stays():
    arm, theta = _scene_arm()
    obstacles = jp.no_obstacles(jnp.float64, num_vertices=4)
    motion = jnp.array([-0.02, 0.01])
    rotations, z = _rotations_and_z(
        arm, theta, obstacles.vertices, obstacles.active, motion, jp.controller_params(jnp.float64)
    )
    np.testing.assert_allclose(rotations[2:], 0.0)
    # θ + z puts the end-effector (to first order) at x_e + ẋ_e, with the base where it was.
    moved = _end_effector(arm, theta + z) - _end_effector(arm, theta)
    np.testing.assert_allclose(moved, motion, atol=1e-3)


def test_padded_obstacles_never_act():
    arm, theta = _scene_arm()
    H = jp.joint_positions(arm, theta)
    near = (H[3] + H[4]) / 2 + jnp.array([0.0, 0.2])  # a polygon right on link 4
    poly = near[None, :] + 0.1 * jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    params = jp.controller_params(jnp.float64)
    motion = jnp.array([0.01, 0.0])
    z_active = _rotations_and_z(arm, theta, poly[None], jnp.array([True]), motion, params)[1]
    z_padded = _rotations_and_z(arm, theta, poly[None], jnp.array([False]), motion, params)[1]
    z_none = _rotations_and_z(
        arm, theta, jp.no_obstacles(jnp.float64, num_vertices=4).vertices, jnp.array([False]), motion, params
    )[1]
    assert not np.allclose(z_active, z_none)
    np.testing.assert_allclose(z_padded, z_none, atol=1e-15)


@jax.jit
def _loss_grad(arm, theta, polygons, motion, params):
    def loss(th, p):
        return jnp.sum(jp.posture_velocity(arm, th, polygons, jnp.array([True]), motion, p) ** 2)

    return jax.grad(loss, argnums=(0, 1))(theta, params)


def test_gradients_are_finite_at_contact_at_ds_and_straight():
    arm, theta = _scene_arm()
    H = jp.joint_positions(arm, theta)
    params = jp.controller_params(jnp.float64)
    motion = jnp.zeros(2)
    mid = (H[3] + H[4]) / 2
    for offset in (0.0, 0.7, -0.05):  # touching, exactly at d_s, penetrating
        corner = mid + jnp.array([0.0, offset])
        poly = corner[None, :] + jnp.array([[-0.3, 0.0], [0.3, 0.0], [0.3, 0.5], [-0.3, 0.5]])

        g_theta, g_params = _loss_grad(arm, theta, poly[None], motion, params)
        assert np.all(np.isfinite(g_theta)), offset
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g_params)), offset
    g, _ = _loss_grad(arm, jnp.zeros(5), poly[None], motion, params)  # a straight arm
    assert np.all(np.isfinite(g))


def test_avoidance_first_is_the_papers_z_where_the_budget_does_not_bind():
    """With room in the joint-step bound both shares are 1 and the split adds back to Eq. 14's z;
    with a tight bound it keeps the escapes whole where the paper's z is cut as a whole."""
    from jaxposture.planar.posture import avoidance_first_velocity, posture_velocity

    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.5, 1.2, 1.0, 0.8]), base=jnp.zeros(2))
    theta = jnp.radians(jnp.array([40.0, -20.0, -15.0, -10.0, -5.0]))
    H = jp.joint_positions(arm, theta)
    centre = (H[3] + H[4]) / 2 + jnp.array([0.0, 0.45])  # a square just above link 4
    square = (centre[None, :] + 0.2 * jnp.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]))[None]
    active, motion = jnp.array([True]), jnp.array([0.01, -0.01])
    both = jax.jit(
        lambda p: (
            posture_velocity(arm, theta, square, active, motion, p),
            avoidance_first_velocity(arm, theta, square, active, motion, p),
        )
    )
    loose = jp.controller_params(jnp.float64, max_joint_step=1.0)
    paper, first = both(loose)
    assert np.max(np.abs(paper)) > 1e-3  # the square is within d_s: there is an escape
    np.testing.assert_allclose(first, paper, atol=1e-12)
    tight = jp.controller_params(jnp.float64, max_joint_step=1e-3)
    paper, first = map(np.asarray, both(tight))
    assert np.all(np.isfinite(first)) and not np.allclose(first, paper)
