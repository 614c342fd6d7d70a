"""The baselines in 3-D: their point Jacobians, their defining properties, and one step each.

The suite is compile-bound, so the tests share programs: every step goes through one jitted
``step`` (one program per method, reused by the Maciejewski–Klein test), and the kinematics, the
clearance and the pair terms each through one jitted helper (eager calls compile op by op).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture import controller_params
from jaxposture.core.linalg import pseudoinverse
from jaxposture.core.qp import DamperSettings
from jaxposture.spatial import baselines as baselines3d
from jaxposture.spatial import damper as damper3d
from jaxposture.spatial.geometry import escape_terms as escape_terms3d
from jaxposture.spatial.geometry import pad_polyhedra, prepare_polyhedron
from jaxposture.spatial.kinematics import SpatialArm, jacobian, joint_positions
from jaxposture.spatial.obstacles import clearance as spatial_clearance

LENGTHS = jnp.array([2.0, 1.8, 1.6, 1.4, 1.2, 1.0])
THETA = jnp.radians(jnp.array([[10.0, 30.0], [20.0, 15.0], [-15.0, 20.0], [30.0, 10.0], [0.0, 15.0], [-20.0, 10.0]]))
ARM = SpatialArm(lengths=LENGTHS, base=jnp.zeros(3), radius=jnp.asarray(0.1), joint_limits=None)
BASELINES = ("potential-field", "maciejewski-klein", "velocity-damper")

step = jax.jit(jp.posture_step, static_argnames="method")
arm_clearance = jax.jit(spatial_clearance)
link_terms = jax.jit(jax.vmap(escape_terms3d, in_axes=(None, None, 0)))  # one link, every obstacle


@jax.jit
def kinematics(theta, params):
    """H (n+1, 3), J (3, 2n) and J⁺ of ARM at theta, in one program."""
    J = jacobian(ARM, theta)
    return joint_positions(ARM, theta), J, pseudoinverse(J, params.damping, params.singular_threshold)


def cube_at(centre, half):
    corners = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    return prepare_polyhedron(np.asarray(centre) + half * corners)


def near_link(link, gap, half=0.4):
    """A cube whose face is ``gap`` beyond link ``link``'s midpoint, off the link's side."""
    H = np.asarray(kinematics(THETA, controller_params(jnp.float64))[0])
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
    fractions = jnp.asarray(rng.uniform(0, 1, (n, 2)))  # (link, obstacle)
    normals = rng.normal(size=(n, 2, 3))
    normals = jnp.asarray(normals / np.linalg.norm(normals, axis=-1, keepdims=True))

    def points(theta):  # (n, 2, 3) a point on every link, at fixed fractions
        J = joint_positions(ARM, theta)
        return J[:-1, None] + fractions[..., None] * (J[1:, None] - J[:-1, None])

    @jax.jit  # both sides in one program
    def both(theta):
        by_hand = baselines3d.normal_rates(theta, joint_positions(ARM, theta), points(theta), normals)
        return by_hand, jax.jacfwd(points)(theta)  # (n, 2, n, 2), (n, 2, 3, n, 2)

    by_hand, jac = both(THETA)
    np.testing.assert_allclose(by_hand, np.einsum("ipc,ipcjg->ipjg", normals, jac), atol=1e-12)


def test_maciejewski_klein_moves_the_closest_point_at_its_escape_velocity(scene):
    """Task priority (ref. 21): with Δθ = J⁺ẋ_e + N z the end-effector moves by ẋ_e and the
    closest point by the escape velocity ẋ_o = Δω d_s (1 - d/d_s)² n̂."""
    obstacles, active = scene
    params = controller_params(jnp.float64)
    # z from the step's program (shared with the one-step test): it is maciejewski_klein_velocity
    # at ẋ_e = info.end_effector_motion, here (next - target) + k_t (target - x_e) ≈ (0.01, -0.02, 0.005).
    H, J, J_pinv = map(np.asarray, kinematics(THETA, params))  # host arithmetic from here: no op compiles
    _, info = step(
        ARM, obstacles, active, THETA, H[-1], H[-1] + np.array([0.01, -0.02, 0.005]), params, method="maciejewski-klein"
    )
    motion, z = np.asarray(info.end_effector_motion), np.asarray(info.z).reshape(-1)
    np.testing.assert_allclose(motion, [0.01, -0.02, 0.005], atol=1e-12)
    dtheta = J_pinv @ motion + (z - J_pinv @ (J @ z))
    np.testing.assert_allclose(J @ dtheta, motion, atol=1e-12)
    d, h, normal = map(np.asarray, link_terms(H[3], H[4], obstacles))
    clearance = d[0] - float(ARM.radius)
    safe_distance, rotation_step = float(params.safe_distance), float(params.rotation_step)
    assert 0 < clearance < safe_distance and d[1] > 10

    t = np.linalg.norm(h[0] - H[3]) / float(LENGTHS[3])

    def point(theta):  # h stays at its fraction t along link 4 to first order
        J4 = joint_positions(ARM, theta)
        return J4[3] + t * (J4[4] - J4[3])

    moved = jax.jit(jax.jacfwd(point))(THETA).reshape(3, -1) @ dtheta
    speed = rotation_step * safe_distance * (1 - clearance / safe_distance) ** 2
    np.testing.assert_allclose(moved, speed * normal[0], atol=1e-9)


def test_velocity_damper_rows_hold_on_the_solved_step(scene):
    obstacles, active = scene
    params = controller_params(jnp.float64)

    @jax.jit  # the rows, the motion and the solved z in one program
    def solved(theta, obstacles, active, params):
        rows, upper = damper3d.damper_rows(ARM, theta, obstacles, active, params)
        normal = baselines3d.pair_terms(ARM, theta, obstacles, active)[3]
        motion = -0.003 * normal[3, 0]  # the end-effector moves the way link 4 would approach the cube
        z = damper3d.velocity_damper_velocity(
            ARM, theta, obstacles, active, motion, params, settings=DamperSettings(iterations=200)
        )
        return rows, upper, motion, z

    rows, upper, motion, z = map(np.asarray, solved(THETA, obstacles, active, params))
    assert rows.shape == (LENGTHS.size * 2, 2 * LENGTHS.size) and np.sum(np.isfinite(upper)) >= 1
    _, J, J_pinv = map(np.asarray, kinematics(THETA, params))
    z = np.asarray(z).reshape(-1)
    dtheta = J_pinv @ motion + float(params.null_space_gain) * (z - J_pinv @ (J @ z))
    finite = np.isfinite(upper)
    assert np.all(rows[finite] @ dtheta <= upper[finite] + 1e-6)
    np.testing.assert_allclose(J @ dtheta, motion, atol=1e-6)


# The last: tracking alone behind the velocity-damper safety filter (tests/test_safety.py), in 3-D.
@pytest.mark.parametrize("method", [*BASELINES, "pseudoinverse+damper"])
def test_one_step_turns_the_near_link_away_and_keeps_the_end_effector(scene, method):
    obstacles, active = scene
    params = controller_params(jnp.float64)
    H, J, _ = map(np.asarray, kinematics(THETA, params))
    theta, info = step(ARM, obstacles, active, THETA, H[-1], H[-1], params, method=method)
    before = arm_clearance(ARM, THETA, obstacles, active)
    after = arm_clearance(ARM, theta, obstacles, active)
    assert after > before  # pushed away from the near cube
    np.testing.assert_allclose(J @ np.asarray(info.joint_step).reshape(-1), 0.0, atol=1e-9)  # tip kept
    assert np.all(np.isfinite(np.asarray(info.z)))


# Maciejewski–Klein's gradient runs through the same escape_terms3d and pseudoinverse as the
# paper's method, whose gradients at contact tests/test_posture3d.py checks.
@pytest.mark.parametrize("method", ["potential-field", "velocity-damper"])
def test_gradients_are_finite_at_contact(method):
    hulls = [near_link(3, -0.15), cube_at([30.0, 0.0, 0.0], 1.0)]  # link 4 inside the first cube
    obstacles = jax.tree.map(jnp.asarray, pad_polyhedra(hulls))
    active = jnp.array([True, True])
    params = controller_params(jnp.float64)
    fn = jp.METHODS[method].spatial
    g = jax.jit(jax.grad(lambda th, p: jnp.sum(fn(ARM, th, obstacles, active, jnp.zeros(3), p) ** 2), argnums=(0, 1)))(
        THETA, params
    )
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))


def test_the_damper_settings_are_the_methods_own():
    """Both damper z functions read the settings the registry gives the method (one set for 2-D and 3-D)."""
    method = jp.METHODS["velocity-damper"]
    assert method.settings == DamperSettings() and method.traced_setting_names() == (
        "stop_fraction",
        "rho",
        "tracking_penalty",
        "tracking_weight",
    )
    params = jp.methods.default_params("velocity-damper", jnp.float64)
    assert isinstance(params.settings, DamperSettings) and float(params.settings.stop_fraction) == 0.3
