"""The velocity-damper baseline: its QP solver against an exact oracle, its constraints on the
solved step, Eq. 3 giving the QP's step back, a whole Fig. 5 episode, and jit/vmap/grad."""

import dataclasses
import itertools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import beside_link_3

import jaxposture as jp
from jaxposture import config
from jaxposture.core import qp as qp_solver
from jaxposture.core.linalg import null_space_part
from jaxposture.planar import damper
from jaxposture.rollout import rollout

ROOT = Path(__file__).resolve().parents[1]
PARAMS = jp.controller_params(jnp.float64)


def _loss(arm, theta, vertices, active, motion, params):
    """Σ_i i·z_i of the method's z (velocity_damper_velocity), with (Δθ_qp, z). The step is
    traced again beside the method; XLA computes the identical QP solve once."""
    step = damper.velocity_damper_step(arm, theta, vertices, active, motion, params)
    z = null_space_part(jp.jacobian(arm, theta), step, motion, params)
    return jnp.sum(z * jnp.arange(5.0)), (step, z)


# One compiled function for every test on _scene's unlimited arm: the QP's step Δθ_qp, the
# method's z, and the loss's gradient w.r.t. theta and params (its forward pass is the step's, so
# it costs no more to compile than the gradient alone).
_step_z_and_grad = jax.jit(jax.value_and_grad(_loss, argnums=(1, 5), has_aux=True))


def _step_and_z(*args):
    """(Δθ_qp, z) from the file's one compiled function."""
    return _step_z_and_grad(*args)[0][1]


def _loss_grad(*args):
    """(∂/∂theta, ∂/∂params) of Σ_i i·z_i, from the file's one compiled function."""
    return _step_z_and_grad(*args)[1]


@jax.jit
def _rows_and_qp(arm, theta, vertices, active, motion, params):
    """The damper rows and bounds, J, the plain pseudoinverse step J⁺ẋ_e and the step's QP
    (damper_qp), in one compiled function (eager, each op would compile on its own)."""
    rows, bound = damper.damper_rows(arm, theta, vertices, active, params)
    J = jp.jacobian(arm, theta)
    plain = jp.pseudoinverse(J, params.damping, params.singular_threshold) @ motion
    return rows, bound, J, plain, damper.damper_qp(arm, theta, vertices, active, motion, params)


def _active_set_oracle(P, q, G, h):
    """argmin ½xᵀPx + qᵀx s.t. G x ≤ h, by trying every active set (tiny problems only): the
    KKT point with feasible x and multipliers ≥ 0 is the unique optimum of a strictly convex QP."""
    n = q.shape[0]
    for size in range(n + 1):
        for active in itertools.combinations(range(len(h)), size):
            Ga = G[list(active)].reshape(size, n)
            kkt = np.block([[P, Ga.T], [Ga, np.zeros((size, size))]])
            if np.linalg.matrix_rank(kkt) < n + size:
                continue
            solution = np.linalg.solve(kkt, np.concatenate([-q, h[list(active)]]))
            x, multipliers = solution[:n], solution[n:]
            if np.all(G @ x <= h + 1e-9) and np.all(multipliers >= -1e-9):
                return x
    raise AssertionError("no KKT point: the problem is infeasible")


def _random_qp(rng, n=3, m=4):
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.5 * np.eye(n)
    q = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    centre = rng.normal(size=n) * 0.3  # feasible by construction
    lower = A @ centre - rng.uniform(0.1, 1.0, m)
    upper = A @ centre + rng.uniform(0.1, 1.0, m)
    lower[rng.random(m) < 0.5] = -np.inf
    box_lower, box_upper = centre - rng.uniform(0.2, 1.0, n), centre + rng.uniform(0.2, 1.0, n)
    return P, q, A, lower, upper, box_lower, box_upper


def test_solve_qp_matches_an_active_set_enumeration():
    rng = np.random.default_rng(0)
    problems = [_random_qp(rng) for _ in range(24)]
    stacked = [np.stack(parts) for parts in zip(*problems)]
    solve = jax.jit(jax.vmap(lambda *qp: qp_solver.solve_qp(*qp, iterations=3000)))
    x = np.asarray(solve(*stacked))
    for (P, q, A, lower, upper, box_lower, box_upper), got in zip(problems, x):
        finite = np.isfinite(lower)
        eye = np.eye(len(q))
        G = np.concatenate([A, -A[finite], eye, -eye])
        h = np.concatenate([upper, -lower[finite], box_upper, -box_lower])
        np.testing.assert_allclose(got, _active_set_oracle(P, q, G, h), atol=1e-7)  # float64


def test_soft_rows_are_an_exact_l1_penalty():
    # One variable, target 1, soft row x ≤ 0 at price μ: x* = max(1 - μ, 0), exactly 0 once μ ≥ 1.
    solve = jax.jit(
        lambda mu: qp_solver.solve_qp(
            jnp.eye(1),
            -jnp.ones(1),
            jnp.ones((1, 1)),
            jnp.full(1, -jnp.inf),
            jnp.zeros(1),
            jnp.full(1, -10.0),
            jnp.full(1, 10.0),
            penalty=mu[None],
            iterations=500,
        )
    )
    for mu in [0.25, 0.5, 2.0]:
        np.testing.assert_allclose(solve(jnp.asarray(mu)), [max(1.0 - mu, 0.0)], atol=1e-8)


def _scene(gap=0.3):
    """The scene of tests/_shapes.beside_link_3: every test here has its shapes (one compile each)."""
    return beside_link_3(gap)


def test_damper_holds_and_tracking_is_kept_where_the_pseudoinverse_step_violates_it():
    arm, theta, vertices, active, right = _scene(gap=0.3)  # clearance 0.2 < d_s
    params = jp.controller_params(jnp.float64, max_joint_step=0.5)  # box inactive
    motion = 0.1 * right + jnp.array([0.0, -0.02])  # the end-effector moves toward the obstacle's side
    rows, bound, J, plain, _ = _rows_and_qp(arm, theta, vertices, active, motion, params)
    assert np.max(rows @ plain - bound) > 0.01  # the pseudoinverse step breaks a damper
    step, z = _step_and_z(arm, theta, vertices, active, motion, params)
    assert np.max(rows @ step - bound) <= 1e-5  # [length/step], float64, default iterations
    np.testing.assert_allclose(J @ step, motion, atol=1e-6)  # tracking kept exactly (ℓ1 slack unused)
    # Eq. 3 (what posture_step does with a method's z) gives the QP's step back.
    np.testing.assert_allclose(jp.resolve_rates(J, motion, z, params), step, atol=1e-6)
    # The file's z (the method's body written out, compiled with its gradient) is the method's.
    method = jax.jit(damper.velocity_damper_velocity)(arm, theta, vertices, active, motion, params)
    np.testing.assert_allclose(method, z, atol=1e-12)


_long_solve = jax.jit(lambda *qp: qp_solver.solve_qp(*qp, iterations=50 * qp_solver.DamperSettings().iterations))


def test_default_iterations_solve_a_damper_qp_to_tolerance():
    # Link 3 just inside d_stop (it must back off) and the 2° box binding; the oracle is the same
    # solver run 50 times longer, checked to meet every constraint and to track.
    arm, theta, vertices, active, right = _scene(gap=0.3)
    motion = 0.1 * right + jnp.array([0.0, -0.02])
    problem = _rows_and_qp(arm, theta, vertices, active, motion, PARAMS)[-1]
    exact = np.asarray(_long_solve(*problem))
    _, _, A, _, upper, _, high, _ = (np.asarray(a) for a in problem)
    assert np.all(A[:-2] @ exact <= upper[:-2] + 1e-10) and np.all(np.abs(exact) <= high + 1e-12)
    assert np.max(np.abs(exact)) > high[0] - 1e-9  # the box binds
    np.testing.assert_allclose(A[-2:] @ exact, motion, atol=1e-10)
    step, _ = _step_and_z(arm, theta, vertices, active, motion, PARAMS)
    np.testing.assert_allclose(step, exact, atol=1e-4)  # [rad], against steps of up to 0.035


def test_tracking_gives_way_only_where_it_conflicts_with_the_dampers():
    # Closer (clearance 0.1, d_stop 0.21): backing off at the damper's rate within the 2° box
    # and tracking cannot all hold; the ℓ1 slack keeps the QP feasible, the dampers and box hold.
    arm, theta, vertices, active, right = _scene(gap=0.2)
    motion = 0.1 * right + jnp.array([0.0, -0.02])
    problem = _rows_and_qp(arm, theta, vertices, active, motion, PARAMS)[-1]
    exact = np.asarray(_long_solve(*problem))
    _, _, A, _, upper, _, high, _ = (np.asarray(a) for a in problem)
    assert np.all(A[:-2] @ exact <= upper[:-2] + 1e-10) and np.all(np.abs(exact) <= high + 1e-12)
    assert 1e-3 < np.max(np.abs(A[-2:] @ exact - motion)) < np.max(np.abs(motion))


def test_fig5_episode_is_collision_free():
    scenario = config.load(ROOT / "configs" / "fig5_static.toml").with_controller(method="velocity-damper")
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    summary, _ = jax.jit(rollout, static_argnames=("method", "keep_trajectory"))(
        scene, params, method="velocity-damper", keep_trajectory=False
    )
    assert int(summary.first_contact_step) == -1
    assert float(summary.min_clearance) > 0.0
    assert float(summary.max_tracking_error) <= 1e-3 * scenario.reach


@pytest.mark.parametrize("gap", [0.1, 0.0, -0.2])  # clearance 0, the axis touching, deep inside
def test_finite_outputs_and_gradients_at_contact_and_inside(gap):
    arm, theta, vertices, active, right = _scene(gap)
    args = (arm, theta, vertices, active, 0.03 * right)
    assert all(np.all(np.isfinite(x)) for x in _step_and_z(*args, PARAMS))
    g_theta, g_params = _loss_grad(*args, PARAMS)
    assert np.all(np.isfinite(g_theta))
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(g_params))


def test_gradient_matches_finite_differences():
    arm, theta, vertices, active, right = _scene(gap=0.3)
    args = (arm, theta, vertices, active, 0.1 * right)
    _, grad = _loss_grad(*args, PARAMS)
    eps = 1e-6
    for name in ["safe_distance", "rotation_step"]:
        g = getattr(grad, name)
        assert abs(g) > 1e-3  # the step does depend on d_s and Δω here
        shifted = [dataclasses.replace(PARAMS, **{name: getattr(PARAMS, name) + sign * eps}) for sign in (1, -1)]
        up, down = (float(jnp.sum(_step_and_z(*args, p)[1] * jnp.arange(5.0))) for p in shifted)
        np.testing.assert_allclose(g, (up - down) / (2 * eps), rtol=1e-5)  # float64


def test_vmap_equals_a_loop_and_joint_limits_hold():
    arm, theta, vertices, active, right = _scene(gap=0.4)
    limits = jnp.stack([theta - 0.01, theta + 0.01], axis=1)  # 0.57°: tighter than the 2° box
    arm = jp.PlanarArm(lengths=arm.lengths, base=arm.base, radius=arm.radius, joint_limits=limits)
    thetas = theta[None, :] + jax.random.uniform(jax.random.key(0), (4, 5), jnp.float64, -0.005, 0.005)
    motions = 0.05 * jnp.stack([right, -right, right[::-1], jnp.array([0.0, 1.0])])
    batched = jax.jit(jax.vmap(damper.velocity_damper_step, in_axes=(None, 0, None, None, 0, None)))(
        arm, thetas, vertices, active, motions, PARAMS
    )
    step = jax.jit(damper.velocity_damper_step)  # (this arm, with limits, is a pytree of its own)
    looped = jnp.stack([step(arm, t, vertices, active, m, PARAMS) for t, m in zip(thetas, motions)])
    np.testing.assert_allclose(batched, looped, atol=1e-12)  # float64
    after = thetas + batched
    assert np.all(after >= limits[None, :, 0] - 1e-12) and np.all(after <= limits[None, :, 1] + 1e-12)
    assert jp.METHODS["velocity-damper"].planar is damper.velocity_damper_velocity  # what rollouts call


def test_the_methods_settings_in_params_change_its_step():
    """A stop fraction given in params.settings (as a scenario file or a sweep gives it) reaches
    the QP: with link 3 0.3 from the polygon, d_stop = 0.05 d_s allows an approach that 0.3 d_s
    does not (one compiled function for both: the settings are traced)."""
    arm, theta, vertices, active, right = _scene(gap=0.3)
    motion = 0.1 * right + jnp.array([0.0, -0.02])
    step = jax.jit(damper.velocity_damper_step)
    default = jp.methods.default_params("velocity-damper", jnp.float64)
    loose = jp.methods.default_params("velocity-damper", jnp.float64, stop_fraction=0.05)
    a, b = (np.asarray(step(arm, theta, vertices, active, motion, p)) for p in (default, loose))
    assert np.max(np.abs(a - b)) > 1e-6
    rows, bound = damper.damper_rows(arm, theta, vertices, active, loose)
    assert np.all(np.asarray(rows) @ b <= np.asarray(bound) + 1e-5)
