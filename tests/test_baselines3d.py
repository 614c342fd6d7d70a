"""The baselines in 3-D: their point Jacobians, their defining properties, and one step each."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxposture import baselines3d, controller_params, damper, posture3d
from jaxposture.control import pseudoinverse
from jaxposture.geometry3d import escape_terms3d, pad_polyhedra, prepare_polyhedron
from jaxposture.spatial import SpatialArm, jacobian, joint_positions

LENGTHS = jnp.array([2.0, 1.8, 1.6, 1.4, 1.2, 1.0])
THETA = jnp.radians(jnp.array([[10.0, 30.0], [20.0, 15.0], [-15.0, 20.0], [30.0, 10.0], [0.0, 15.0], [-20.0, 10.0]]))
ARM = SpatialArm(lengths=LENGTHS, base=jnp.zeros(3), radius=jnp.asarray(0.1), joint_limits=None)
BASELINES = ("potential-field", "maciejewski-klein", "velocity-damper")


def cube_at(centre, half):
    corners = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    return prepare_polyhedron(np.asarray(centre) + half * corners)


def near_link(link, gap, half=0.4):
    """A cube whose face is ``gap`` beyond link ``link``'s midpoint, off the link's side."""
    H = np.asarray(joint_positions(ARM, THETA))
    middle = (H[link] + H[link + 1]) / 2
    axis = (H[link + 1] - H[link]) / np.linalg.norm(H[link + 1] - H[link])
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    return cube_at(middle + (gap + half + float(ARM.radius)) * side, half)


@pytest.fixture(scope="module")
def scene():
    """Two cubes, one 0.2 from link 4 (within d_s), one far; as padded (P, ...) leaves."""
    hulls = [near_link(3, 0.2), cube_at([30.0, 0.0, 0.0], 1.0)]
    return jax.tree.map(jnp.asarray, pad_polyhedra(hulls)), jnp.array([True, True])


def test_normal_rates_are_point_jacobians_along_the_normal():
    rng = np.random.default_rng(0)
    n = LENGTHS.size
    H = joint_positions(ARM, THETA)
    fractions = jnp.asarray(rng.uniform(0, 1, (n, 2)))  # (link, obstacle)
    normals = rng.normal(size=(n, 2, 3))
    normals = jnp.asarray(normals / np.linalg.norm(normals, axis=-1, keepdims=True))

    def points(theta):  # (n, 2, 3) a point on every link, at fixed fractions
        J = joint_positions(ARM, theta)
        return J[:-1, None] + fractions[..., None] * (J[1:, None] - J[:-1, None])

    by_hand = baselines3d._normal_rates(THETA, H, points(THETA), normals)  # (n, 2, n, 2)
    jac = jax.jacfwd(points)(THETA)  # (n, 2, 3, n, 2)
    np.testing.assert_allclose(by_hand, jnp.einsum("ipc,ipcjg->ipjg", normals, jac), atol=1e-12)


def test_maciejewski_klein_moves_the_closest_point_at_its_escape_velocity(scene):
    """Task priority (ref. 21): with Δθ = J⁺ẋ_e + N z the end-effector moves by ẋ_e and the
    closest point by the escape velocity ẋ_o = Δω d_s (1 - d/d_s)² n̂."""
    obstacles, active = scene
    params = controller_params(jnp.float64)
    motion = jnp.array([0.01, -0.02, 0.005])
    z = jax.jit(baselines3d.maciejewski_klein_velocity)(ARM, THETA, obstacles, active, motion, params).reshape(-1)
    J = jacobian(ARM, THETA)
    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    step = J_pinv @ motion + (z - J_pinv @ (J @ z))
    np.testing.assert_allclose(J @ step, motion, atol=1e-12)
    H = joint_positions(ARM, THETA)
    d, h, normal = jax.jit(jax.vmap(lambda o: escape_terms3d(H[3], H[4], o)))(obstacles)
    clearance = d[0] - ARM.radius
    assert 0 < clearance < params.safe_distance and d[1] > 10

    def point(theta):  # h stays at its fraction along link 4 to first order
        J4 = joint_positions(ARM, theta)
        t = jnp.linalg.norm(h[0] - H[3]) / LENGTHS[3]
        return J4[3] + t * (J4[4] - J4[3])

    moved = jax.jacfwd(point)(THETA).reshape(3, -1) @ step
    speed = params.rotation_step * params.safe_distance * (1 - clearance / params.safe_distance) ** 2
    np.testing.assert_allclose(moved, speed * normal[0], atol=1e-9)


def test_velocity_damper_rows_hold_on_the_solved_step(scene):
    obstacles, active = scene
    params = controller_params(jnp.float64)
    H = joint_positions(ARM, THETA)
    rows, upper, h, normal = jax.jit(lambda: (
        *baselines3d.damper_rows(ARM, THETA, obstacles, active, params),
        *baselines3d._pair_terms(ARM, THETA, obstacles, active, None)[2:]))()
    motion = -0.003 * normal[3, 0]  # the end-effector moves the way link 4 would approach the cube
    assert rows.shape == (LENGTHS.size * 2, 2 * LENGTHS.size) and np.sum(np.isfinite(upper)) >= 1
    z = jax.jit(baselines3d.velocity_damper_velocity, static_argnames="iterations")(
        ARM, THETA, obstacles, active, motion, params, iterations=200)
    J = jacobian(ARM, THETA)
    J_pinv = pseudoinverse(J, params.damping, params.singular_threshold)
    step = J_pinv @ motion + params.null_space_gain * (z.reshape(-1) - J_pinv @ (J @ z.reshape(-1)))
    finite = np.isfinite(upper)
    assert np.all(rows[finite] @ step <= upper[finite] + 1e-6)
    np.testing.assert_allclose(J @ step, motion, atol=1e-6)


@pytest.mark.parametrize("method", BASELINES)
def test_one_step_turns_the_near_link_away_and_keeps_the_end_effector(scene, method):
    obstacles, active = scene
    params = controller_params(jnp.float64)
    target = joint_positions(ARM, THETA)[-1]
    theta, info = jax.jit(posture3d.spatial_posture_step, static_argnames="method")(
        ARM, obstacles, active, THETA, target, target, params, method=method)
    before = posture3d.clearance(ARM, THETA, obstacles, active)
    after = posture3d.clearance(ARM, theta, obstacles, active)
    assert after > before  # pushed away from the near cube
    np.testing.assert_allclose(jacobian(ARM, THETA) @ info.joint_step.reshape(-1), 0.0, atol=1e-9)  # tip kept
    assert np.all(np.isfinite(np.asarray(info.z)))


# Maciejewski–Klein's gradient runs through the same escape_terms3d and pseudoinverse as the
# paper's method, whose gradients at contact tests/test_posture3d.py checks.
@pytest.mark.parametrize("method", ["potential-field", "velocity-damper"])
def test_gradients_are_finite_at_contact(method):
    hulls = [near_link(3, -0.15), cube_at([30.0, 0.0, 0.0], 1.0)]  # link 4 inside the first cube
    obstacles = jax.tree.map(jnp.asarray, pad_polyhedra(hulls))
    active = jnp.array([True, True])
    params = controller_params(jnp.float64)
    fn = posture3d.METHODS[method]
    g = jax.jit(jax.grad(lambda th, p: jnp.sum(fn(ARM, th, obstacles, active, jnp.zeros(3), p) ** 2),
                         argnums=(0, 1)))(THETA, params)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))


def test_damper_constants_are_shared_with_the_planar_damper():
    assert baselines3d.velocity_damper_velocity.__kwdefaults__ == {
        "iterations": damper.ITERATIONS, "rho": damper.RHO, "stop_fraction": damper.STOP_FRACTION}
