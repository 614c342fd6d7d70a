"""Joint limits (end of Sect. 4): Δθ̃ pruned to the next joint's range, and no joint ever leaves it."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxposture as jp
from jaxposture import config
from jaxposture.planar import posture
from jaxposture.scenarios import families as suite

_run = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))


def _limited(scenario, margins_deg):
    low = scenario.initial_angles - np.radians(margins_deg[:, 0])
    high = scenario.initial_angles + np.radians(margins_deg[:, 1])
    return dataclasses.replace(scenario, joint_limits=np.stack([low, high], axis=1))


@settings(max_examples=12, deadline=None)
@given(
    family=st.sampled_from(suite.FAMILIES),
    seed=st.integers(0, 10_000),
    margins=st.lists(st.floats(0.0, 25.0), min_size=14, max_size=14),
)
def test_no_joint_ever_leaves_its_range(family, seed, margins):
    scenario = _limited(suite.make_scene(family, seed, num_links=7, steps=80), np.reshape(margins, (7, 2)))
    scene = config.build_scene(scenario, jnp.float64, num_vertices=8, num_polygons=8)
    _, traj = _run(scene, config.build_params(scenario, jnp.float64))
    theta = np.asarray(traj.theta)
    assert np.all(np.isfinite(theta))
    assert np.all(theta >= scenario.joint_limits[:, 0] - 1e-12)
    assert np.all(theta <= scenario.joint_limits[:, 1] + 1e-12)


def test_escape_rotation_is_pruned_by_the_next_joint():
    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.8, 1.6, 1.4, 1.2]), base=jnp.zeros(2), radius=jnp.asarray(0.0))
    theta = jnp.radians(jnp.array([60.0, -30.0, -20.0, -10.0, 0.0]))
    H = jp.joint_positions(arm, theta)
    mid = (H[3] + H[4]) / 2 + jnp.array([0.0, 0.15])  # an obstacle just above link 4
    poly = mid[None, :] + jnp.array([[-0.3, 0.0], [0.3, 0.0], [0.3, 0.5], [-0.3, 0.5]])
    params = jp.controller_params(jnp.float64, safe_distance=0.7)
    free, _ = posture.desired_rotations(arm, theta, poly[None], jnp.array([True]), jnp.zeros(2), params)
    assert abs(float(free[3])) > 1e-3  # link 4 turns away without limits
    # Joint 5 (links 4–5) may not change at all: link 4 must turn with link 5.
    limits = jnp.stack([theta - 1.0, theta + 1.0], axis=1).at[4].set(jnp.stack([theta[4], theta[4]]))
    limited_arm = dataclasses.replace(arm, joint_limits=limits)
    pruned, _ = posture.desired_rotations(limited_arm, theta, poly[None], jnp.array([True]), jnp.zeros(2), params)
    np.testing.assert_allclose(pruned[3], pruned[4], atol=1e-12)


def test_limits_in_the_file_are_checked_and_used():
    from pathlib import Path

    import pytest
    import tomllib

    data = tomllib.loads((Path(jp.__file__).parent / "scenes" / "fig6_dynamic.toml").read_text())
    data["arm"]["joint_limits_deg"] = [[-120, 120]] * 9
    scene = config.build_scene(config.parse(data))
    np.testing.assert_allclose(scene.arm.joint_limits, np.radians([[-120, 120]] * 9), rtol=1e-6)
    data["arm"]["joint_limits_deg"][1] = [-30, -50]
    with pytest.raises(config.ConfigError, match=r"^arm\.joint_limits_deg\[1\]: the lower bound"):
        config.parse(data)
    data["arm"]["joint_limits_deg"][1] = [-30, 50]
    with pytest.raises(config.ConfigError, match=r"^arm\.initial_angles_deg\[1\]: -40° is outside"):
        config.parse(data)


def test_out_of_reach_path_is_flagged_and_stays_finite():
    arm = jp.PlanarArm(lengths=jnp.array([1.0, 1.0, 1.0]), base=jnp.zeros(2), radius=jnp.asarray(0.0))
    theta0 = jnp.radians(jnp.array([30.0, -20.0, -10.0]))
    start = jp.end_effector(arm, theta0)
    targets = start[None, :] + jnp.linspace(0.0, 1.0, 41)[:, None] * (jnp.array([5.0, 0.0]) - start)[None, :]
    scene = jp.Scene(arm, jp.no_obstacles(jnp.float64), targets, theta0, jnp.asarray(0.01))
    summary, traj = _run(scene, jp.controller_params(jnp.float64))
    reach_step = int(np.argmax(np.linalg.norm(np.asarray(targets), axis=1) > 3.0))
    assert int(summary.first_unreachable_step) == reach_step
    assert np.all(np.isfinite(np.asarray(traj.theta))) and np.all(np.isfinite(np.asarray(traj.joints)))
    assert float(summary.max_joint_speed) * 0.01 <= float(jp.controller_params().max_joint_step) + 1e-9
