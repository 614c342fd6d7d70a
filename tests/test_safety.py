"""The velocity-damper safety filter: any registered method's final step, passed through the
damper's QP, meets the dampers and keeps tracking; it jits, vmaps and differentiates; a scenario
file and compare name it; in 3-D it runs behind a spatial method too."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import beside_link_3

import jaxposture as jp
from jaxposture import compare, config, methods
from jaxposture.core.qp import DamperSettings
from jaxposture.planar import damper

ROOT = Path(__file__).resolve().parents[1]


def _scene(gap=0.3):
    """The scene of tests/_shapes.beside_link_3: every test here has its shapes (one compile each)."""
    return beside_link_3(gap)


step = jax.jit(jp.posture_step, static_argnames="method")
rows_of = jax.jit(damper.damper_rows)


@pytest.mark.parametrize("name", ["pseudoinverse", "posture", "potential-field"])
def test_the_filtered_step_meets_the_dampers_and_tracks(name):
    arm, theta, vertices, active, right = _scene()
    params = jp.methods.default_params(name, jnp.float64, safe_distance=0.7, max_joint_step=0.5)
    H = jp.joint_positions(arm, theta)
    target = H[-1]
    next_target = target + 0.1 * right + jnp.array([0.0, -0.02])  # toward the obstacle's side
    rows, bound = map(np.asarray, rows_of(arm, theta, vertices, active, params, DamperSettings()))  # the filter's
    _, raw = step(arm, vertices, active, theta, target, next_target, params, method=name)
    _, safe = step(arm, vertices, active, theta, target, next_target, params, method=name + "+damper")
    J = np.asarray(jp.jacobian(arm, theta))
    assert np.max(rows @ np.asarray(safe.joint_step) - bound) <= 1e-5  # float64, default iterations
    np.testing.assert_allclose(J @ np.asarray(safe.joint_step), np.asarray(safe.end_effector_motion), atol=1e-6)
    if name == "pseudoinverse":  # the plain step breaks a damper here, so the filter changed it
        assert np.max(rows @ np.asarray(raw.joint_step) - bound) > 0.01


def test_where_nothing_is_near_the_filter_keeps_the_methods_step():
    arm, theta, vertices, active, right = _scene()
    far = vertices + 50.0
    params = jp.controller_params(jnp.float64)
    target = jp.end_effector(arm, theta)
    args = (arm, far, active, theta, target, target + 0.01 * right, params)
    _, raw = step(*args, method="posture")
    _, safe = step(*args, method="posture+damper")
    np.testing.assert_allclose(safe.joint_step, raw.joint_step, atol=1e-6)


def test_jit_vmap_and_grad_through_a_filtered_rollout():
    scenario = dataclasses.replace(config.load(ROOT / "configs" / "fig6_dynamic.toml"), steps=20)
    scene, params = config.build_scene(scenario, jnp.float64), config.build_params(scenario, jnp.float64)
    roll = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))
    summary, _ = roll(scene, params, method="pseudoinverse+damper", keep_trajectory=False)
    many = jax.vmap(
        lambda d: (
            roll(
                scene,
                dataclasses.replace(params, safe_distance=d),
                method="pseudoinverse+damper",
                keep_trajectory=False,
            )[0].min_clearance
        )
    )(jnp.array([0.3, 0.3]))
    np.testing.assert_allclose(many, summary.min_clearance, rtol=1e-9)
    g = jax.jit(
        jax.grad(lambda p: roll(scene, p, method="pseudoinverse+damper", keep_trajectory=False)[0].min_clearance)
    )(params)
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(g))


def test_a_scenario_file_and_compare_name_it(tmp_path):
    text = (
        (ROOT / "configs" / "fig6_dynamic.toml")
        .read_text()
        .replace("[controller]", '[controller]\nsafety = "damper"', 1)
    )
    path = tmp_path / "safe.toml"
    path.write_text(text)
    scenario = config.load(path)
    assert scenario.controller["safety"] == "damper" and scenario.method_name == "posture+damper"
    assert config.load(ROOT / "configs" / "fig6_dynamic.toml").method_name == "posture"
    path.write_text(text.replace('safety = "damper"', 'safety = "qp"'))
    with pytest.raises(config.ConfigError, match=r"^controller\.safety: unknown filter 'qp'"):
        config.load(path)
    rows, success = compare.compare(("clutter",), 3, 6, 30, ("pseudoinverse",), safety=("none", "damper"))
    assert [r["method"] for r in rows] == ["pseudoinverse", "pseudoinverse+damper"]
    assert rows[1]["collision_free"] >= rows[0]["collision_free"]
    assert "pseudoinverse+damper" not in methods.names()  # derived, not registered


def test_every_registered_method_can_run_behind_it():
    for name in methods.names():
        filtered = methods.get(name + "+damper")
        assert filtered.dimensions == methods.get(name).dimensions
        assert filtered is methods.get(name + "+damper")  # one value per method: compiled once
    with pytest.raises(ValueError, match="unknown safety filter"):
        methods.with_safety("posture", "qp")
