"""Penetration recovery: the signed distance drives a link out of an obstacle it is inside."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp

_run = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))


def _scene(velocity):
    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.8, 1.6, 1.4, 1.2, 1.0]), base=jnp.zeros(2), radius=jnp.asarray(0.0))
    theta0 = jnp.radians(jnp.array([50.0, -30.0, -20.0, -10.0, 0.0, 0.0]))
    H = jp.joint_positions(arm, theta0)
    mid = (H[3] + H[4]) / 2
    # A square whose lower edge lies 0.15 below link 4: the link starts inside it.
    square = mid[None, :] + jnp.array([[-0.4, -0.15], [0.4, -0.15], [0.4, 0.65], [-0.4, 0.65]])
    obstacles = jp.Obstacles(square[None], jnp.asarray(velocity)[None, :], jnp.array([True]))
    targets = jnp.broadcast_to(H[-1], (301, 2))  # the end-effector holds still
    return jp.Scene(arm, obstacles, targets, theta0, jnp.asarray(0.01))


@pytest.mark.parametrize("velocity", [[0.0, 0.0], [0.0, -0.1], [0.0, -0.3]])  # static, pressing on the arm
def test_a_link_inside_an_obstacle_is_driven_out(velocity):
    scene = _scene(velocity)
    params = jp.controller_params(jnp.float64, safe_distance=0.3)
    _, traj = _run(scene, params)
    clearance = np.asarray(traj.clearance)
    assert clearance[0] < -0.05  # starts penetrating
    assert clearance[60] > 0.2  # out, and back near d_s, within 60 steps (0.6 s)
    if velocity[1] == 0.0:
        assert clearance[-1] > 0.25  # and stays out of a static one
    assert np.all(np.isfinite(np.asarray(traj.theta)))
    assert float(np.max(np.asarray(traj.tracking_error))) < 1e-2
    _, plain = _run(scene, params, method="pseudoinverse")
    assert np.asarray(plain.clearance)[60] < 0.0  # without the null-space motion it stays inside
