"""Tuning: the loss gradient against finite differences, descent, and finite gradients at contact."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import quadrilaterals

from jaxposture import config, tune
from jaxposture.arms import clearance
from jaxposture.batch import stack
from jaxposture.cli.tune import run_tune
from jaxposture.planar.kinematics import joint_positions
from jaxposture.scenarios import families as suite

STEPS = 20


def _tiny(seed=0, safe_distance=1.5):
    """A 6-link clutter scene of 20 steps with two quadrilaterals; d_s large enough that avoidance acts."""
    s = suite.make_scene("clutter", seed, num_links=6, num_obstacles=2, steps=STEPS)
    return quadrilaterals(s.with_controller(safe_distance=safe_distance))


def _problem(scenario):
    """One scene, float64, padded to (P, V) = (2, 4): every test here, run_tune's included, has
    this shape and dtype, so they all reuse one compiled gradient."""
    base = config.build_params(scenario, jnp.float64)
    return stack([config.build_scene(scenario, jnp.float64, num_vertices=4, num_polygons=2)]), base


def _value_and_grad(raw, scenes, base, target):
    return tune.loss_and_grad(raw, scenes, base, target, tune.Weights(), "posture")  # as tune.tune calls it


def _loss(*args):
    return _value_and_grad(*args)[0]  # the same compiled program: no second compile


def test_raw_round_trip():
    base = config.build_params(_tiny(), jnp.float64)
    back = tune.from_raw(tune.to_raw(base), base)
    for name in tune.TUNED:
        np.testing.assert_allclose(getattr(back, name), getattr(base, name), rtol=1e-12)  # float64


@pytest.mark.parametrize("shift", [0.0, 0.3, -0.3])
def test_gradient_matches_central_differences(shift):
    scenes, base = _problem(_tiny(0))
    target = base.safe_distance
    raw = jax.tree.map(lambda x: x + shift, tune.to_raw(base))
    _, grad = _value_and_grad(raw, scenes, base, target)
    eps = 1e-6
    checked = 0
    for name in tune.TUNED:
        up = raw._replace(**{name: getattr(raw, name) + eps})
        down = raw._replace(**{name: getattr(raw, name) - eps})
        fd = (float(_loss(up, scenes, base, target)) - float(_loss(down, scenes, base, target))) / (2 * eps)
        g = float(getattr(grad, name))
        # float64: central-difference error O(eps²) plus rounding O(1e-16 / eps); rtol 1e-4.
        assert g == pytest.approx(fd, rel=1e-4, abs=1e-8), name
        checked += abs(fd) > 1e-6
    assert checked >= 3  # the check means something: most parameters move the loss


def test_forward_mode_gradient_equals_reverse_mode():
    scenes, base = _problem(_tiny(0))
    raw = jax.tree.map(lambda x: x + 0.3, tune.to_raw(base))
    value, grad = _value_and_grad(raw, scenes, base, base.safe_distance)
    reverse = jax.jit(jax.value_and_grad(tune.loss), static_argnames=("weights", "method"))
    value_r, grad_r = reverse(raw, scenes, base, base.safe_distance, tune.Weights(), "posture")
    assert float(value) == pytest.approx(float(value_r), rel=1e-12)
    assert jax.tree.structure(grad) == jax.tree.structure(grad_r)  # the settings included
    paths = jax.tree_util.tree_flatten_with_path(grad)[0]
    checked = 0
    for (path, g), g_r in zip(paths, jax.tree.leaves(grad_r)):
        assert float(g) == pytest.approx(float(g_r), rel=1e-9, abs=1e-14), jax.tree_util.keystr(path)
        checked += abs(float(g_r)) > 1e-6
    assert checked >= 4  # shared values and a setting move this loss


def test_loss_decreases_with_adam():
    scenes, base = _problem(_tiny(1))
    result = tune.tune(scenes, base, 10, tune.optimizer("adam", 0.05))
    assert len(result.loss) == 11
    assert result.loss[-1] < result.loss[0]
    assert result.loss[result.best_iteration] == min(result.loss)
    assert result.params.safe_distance > 0 and 0 < result.params.tracking_gain < 2


def _with_square(scenario, gap):
    """Scenario with one square whose nearest edge is ``gap`` from link 3's surface (< 0: inside)."""
    theta = jnp.asarray(scenario.initial_angles)
    arm = config.build_scene(scenario, jnp.float64).arm
    H = np.asarray(joint_positions(arm, theta))
    a, b = H[3], H[4]
    d = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-d[1], d[0]])
    half = 0.3
    centre = (a + b) / 2 + normal * (scenario.link_radius + gap + half)
    square = np.array([centre + half * (sx * d + sy * normal) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    return dataclasses.replace(scenario, obstacles=(config.Polygon(square, np.zeros(2)),))


@pytest.mark.parametrize("gap", [0.0, -0.05])  # link 3 exactly touching a square, and 0.05 inside one
def test_gradient_finite_at_contact(gap):
    scenes, base = _problem(_with_square(_tiny(0), gap))
    c0 = clearance(
        jax.tree.map(lambda x: x[0], scenes.arm),
        scenes.theta0[0],
        scenes.obstacles.vertices[0],
        scenes.obstacles.active[0],
    )
    assert float(c0) == pytest.approx(gap, abs=1e-9)  # the link really touches / penetrates
    value, grad = _value_and_grad(tune.to_raw(base), scenes, base, base.safe_distance)
    assert np.isfinite(float(value))
    assert all(np.isfinite(float(g)) for g in jax.tree.leaves(grad))


def test_run_tune_writes_outputs(tmp_path):
    s = _tiny(0)
    out = tmp_path / "tuned"
    report = run_tune(s, out, iterations=2, dtype=jnp.float64)  # trains on s, evaluates on 4 clutter scenes
    assert {p.name for p in out.iterdir()} == {"tuned.toml", "history.json", "loss.png"}
    import json

    history = json.loads((out / "history.json").read_text())
    assert len(history["loss"]) == len(history["params"]) == 3
    tuned = config.load(out / "tuned.toml")
    assert tuned.controller["safe_distance"] == pytest.approx(report["tuned"]["safe_distance"], rel=1e-6)
    assert set(report["before"]) == set(report["after"])
