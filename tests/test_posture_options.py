"""The posture method's options (jaxposture.core.posture_settings): neutral values give the paper's
steps ("posture-paper") to the bit, each option does what its docstring says, and the options
jit, vmap, differentiate and parse from a scenario file, planar and spatial."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import beside_link_3

import jaxposture as jp
from jaxposture import config, methods
from jaxposture.core.posture_settings import PostureSettings
from jaxposture.core.pytree import replace
from jaxposture.planar import posture

ROOT = Path(__file__).resolve().parents[1]
NEUTRAL = PostureSettings()


def _episode(name, steps=25):
    scenario = dataclasses.replace(config.load(ROOT / "configs" / name), steps=steps)
    return config.build_scene(scenario, jnp.float64), config.build_params(
        scenario.with_controller(method="posture-paper"), jnp.float64
    )


@pytest.mark.parametrize("name", ["fig6_dynamic.toml", "spatial_static.toml"])
def test_neutral_settings_are_the_papers_steps_to_the_bit(name):
    scene, paper = _episode(name, steps=160)  # long enough for obstacles to come within d_s
    _, expected = jp.rollout(scene, paper, "posture-paper")
    _, got = jp.rollout(scene, replace(paper, settings=NEUTRAL), "posture")
    if name.startswith("spatial"):
        # Two programs: XLA fuses the 3-D pseudoinverse's closed forms differently in each, so a
        # rounding difference at some step grows to ~1e-9 rad by step 160 (float64); to rounding.
        np.testing.assert_allclose(got.theta, expected.theta, rtol=0, atol=1e-7)
    else:
        np.testing.assert_array_equal(got.theta, expected.theta)
    # and the options change it (the test can fail: a setting that is ignored changes nothing)
    _, changed = jp.rollout(scene, replace(paper, settings=methods.get("posture").settings), "posture")
    assert np.max(np.abs(np.asarray(changed.theta) - np.asarray(expected.theta))) > 1e-6


def _near_scene():
    arm, theta, vertices, active, right = beside_link_3(0.3)
    motion = 0.05 * right
    return arm, theta, vertices, active, motion


def test_joint_clip_saturates_each_entry_of_z():
    arm, theta, vertices, active, motion = _near_scene()
    params = jp.controller_params(jnp.float64, max_joint_step=0.01)
    z = posture.posture_velocity(arm, theta, vertices, active, motion, params)
    assert np.max(np.abs(z)) > 0.03  # the scene's z is larger than the clip below
    clipped = posture.posture_velocity(
        arm, theta, vertices, active, motion, replace(params, settings=PostureSettings(joint_clip=2.0))
    )
    np.testing.assert_allclose(clipped, np.clip(z, -0.02, 0.02), atol=1e-12)


def test_the_distance_exponent_scales_each_escape_by_ds_over_d():
    arm, theta, vertices, active, _ = _near_scene()
    H = jp.joint_positions(arm, theta)
    args = (H[3], H[3] - H[2], vertices, active, arm.radius, jnp.asarray(0.7), jnp.asarray(0.1))
    plain, d = posture.escape_angles(*args)
    scheduled, _ = posture.escape_angles(*args, jnp.asarray(2.0))
    near = np.asarray(plain) != 0
    assert near.any()
    expected = np.asarray(plain) * (0.7 / np.maximum(np.asarray(d), 0.7 / 20)) ** 2
    np.testing.assert_allclose(np.asarray(scheduled)[near], expected[near], rtol=1e-12)


def test_substeps_compose_passes_on_a_part_of_the_step():
    arm, theta, vertices, active, motion = _near_scene()
    params = jp.controller_params(jnp.float64)
    two = posture.posture_velocity(
        arm, theta, vertices, active, motion, replace(params, settings=PostureSettings(substeps=2))
    )
    half = replace(params, rotation_step=params.rotation_step / 2)
    first = posture.posture_velocity(arm, theta, vertices, active, motion / 2, half)
    second = posture.posture_velocity(arm, theta + first, vertices, active, motion / 2, half)
    np.testing.assert_allclose(two, first + second, atol=1e-12)
    assert (
        np.max(
            np.abs(np.asarray(two) - np.asarray(posture.posture_velocity(arm, theta, vertices, active, motion, params)))
        )
        > 1e-6
    )


def test_vmap_over_a_setting_matches_a_loop_and_its_gradient_matches_finite_differences():
    scene, paper = _episode("fig6_dynamic.toml", steps=20)
    base = replace(paper, settings=PostureSettings(distance_exponent=jnp.asarray(1.0), joint_clip=jnp.asarray(4.0)))

    def loss(p):
        params = replace(base, settings=replace(base.settings, distance_exponent=p))
        _, trajectory = jp.rollout(scene, params, "posture")
        return jnp.sum(trajectory.theta[-1] ** 2)

    exponents = jnp.array([0.0, 0.5, 1.0])
    batched = jax.jit(jax.vmap(loss))(exponents)
    looped = [float(loss(p)) for p in exponents]
    np.testing.assert_allclose(batched, looped, rtol=1e-10)
    g = jax.grad(loss)(jnp.asarray(1.0))
    h = 1e-5
    fd = (loss(jnp.asarray(1.0 + h)) - loss(jnp.asarray(1.0 - h))) / (2 * h)
    assert np.isfinite(g) and abs(float(g)) > 1e-8
    np.testing.assert_allclose(g, fd, rtol=1e-4)


def test_a_scenario_file_sets_the_options_and_refuses_bad_ones(tmp_path):
    text = (ROOT / "configs" / "fig6_dynamic.toml").read_text()
    good = tmp_path / "good.toml"
    good.write_text(text.replace("[controller]", '[controller]\nmethod = "posture"\nsubsteps = 3\njoint_clip = 2.5', 1))
    settings = config.build_params(config.load(good)).settings
    assert settings.substeps == 3 and float(settings.joint_clip) == 2.5
    assert float(settings.distance_exponent) == methods.get("posture").settings.distance_exponent
    for line, message in (
        ("substeps = 0", "substeps: expected a whole number"),
        ("joint_clip = 500", "joint_clip: must be in"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace("[controller]", f'[controller]\nmethod = "posture"\n{line}', 1))
        with pytest.raises(config.ConfigError, match=message):
            config.load(bad)
    paper = tmp_path / "paper.toml"
    paper.write_text(text.replace("[controller]", '[controller]\nmethod = "posture-paper"\nsubsteps = 2', 1))
    with pytest.raises(config.ConfigError, match="substeps"):
        config.load(paper)  # the paper's steps have no options
