"""jaxposture.diagnosis: the recorded episode is the rollout's, and the reading of a failure
says what the record shows (synthetic records, built by hand, for each finding)."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture import config, diagnosis

ROOT = Path(__file__).resolve().parents[1]


def test_the_record_is_the_rollouts_episode():
    scenario = config.load(ROOT / "configs" / "fig6_dynamic.toml")
    scenario = dataclasses.replace(scenario, steps=40)
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    rec = jax.jit(diagnosis.record)(scene, params)
    _, trajectory = jax.jit(jp.rollout)(scene, params)
    np.testing.assert_array_equal(rec.theta, trajectory.theta)
    np.testing.assert_allclose(np.min(rec.clearance, axis=(1, 2)), trajectory.clearance, rtol=1e-6)
    np.testing.assert_allclose(rec.tracking_error, trajectory.tracking_error, rtol=1e-6)
    assert rec.share.shape == (40,) and np.all((rec.share >= 0) & (rec.share <= 1))
    assert np.all(rec.strongest_positive >= 0) and np.all(rec.strongest_negative <= 0)
    assert np.any(rec.strongest_positive > 0) or np.any(rec.strongest_negative < 0)  # avoidance acted


def _record(steps=50, n=6, P=2, contact=None, error=None):
    """A synthetic record: every link 1.0 from every polygon, a gently bent arm, s = 1, no escapes;
    ``contact`` = (step, link, polygon) puts that pair at -0.01 from that step on."""
    clearance = np.ones((steps + 1, n, P))
    if contact is not None:
        k, link, polygon = contact
        clearance[k:, link, polygon] = -0.01
    theta = np.tile(np.full(n, -0.1), (steps + 1, 1))
    tracking = np.zeros(steps + 1) if error is None else error
    return diagnosis.Record(theta, clearance, tracking, np.ones(steps), np.zeros((steps, n)), np.zeros((steps, n)))


STATIC = np.zeros((2, 2))


def test_a_success_has_no_failure():
    assert diagnosis.classify(_record(), STATIC, reach=10.0) is None


def test_a_base_link_contact():
    found = diagnosis.classify(_record(contact=(20, 1, 0)), STATIC, reach=10.0)
    assert found["kind"] == "collision" and found["step"] == 20 and found["link"] == 2 and found["base_link"]
    assert diagnosis.cause(found) == "base links"


def test_a_moving_obstacle():
    moving = np.array([[0.0, 0.0], [-1.0, 0.0]])
    found = diagnosis.classify(_record(contact=(20, 4, 1)), moving, reach=10.0)
    assert found["moving"] and not found["base_link"] and diagnosis.cause(found) == "moving obstacle"
    assert not diagnosis.classify(_record(contact=(20, 4, 0)), moving, reach=10.0)["moving"]


def test_cancelled_escapes_on_the_touching_link():
    rec = _record(contact=(20, 4, 0))
    rec.strongest_positive[15, 4], rec.strongest_negative[15, 4] = 0.10, -0.09  # nearly cancel
    found = diagnosis.classify(rec, STATIC, reach=10.0)
    assert found["cancelled"] and diagnosis.cause(found) == "cancelled escapes"
    rec.strongest_negative[15, 4] = -0.02  # one clearly wins
    assert not diagnosis.classify(rec, STATIC, reach=10.0)["cancelled"]


def test_folding_and_its_rate():
    rec = _record(contact=(40, 4, 0))
    rec.theta[40] = [0.5, -0.3, 0.3, -0.3, 0.3, -0.3]  # four sign changes along θ_2 … θ_6, none at the start
    found = diagnosis.classify(rec, STATIC, reach=10.0)
    assert (found["folds_start"], found["folds_before"]) == (0, 4)
    assert found["fold_rate"] == pytest.approx(10.0) and diagnosis.cause(found) == "folding"


def test_a_spent_budget():
    rec = _record(contact=(40, 4, 0))
    rec.share[20:40] = 0.0  # 20 of the 30 steps before contact
    rec.theta[40] = [0.5, -0.3, 0.3, -0.3, 0.3, -0.3]  # folded too: the spent budget is read first
    found = diagnosis.classify(rec, STATIC, reach=10.0)
    assert found["share_before"] == pytest.approx(10 / 30) and found["bound_binds"] == pytest.approx(20 / 30)
    assert diagnosis.cause(found) == "budget spent"
    rec.share[20:40] = 0.8  # the bound binds, but leaves most of the null-space motion
    assert diagnosis.cause(diagnosis.classify(rec, STATIC, reach=10.0)) == "folding"


def test_tracking_lost_without_contact():
    error = np.zeros(51)
    error[33:] = 0.02  # 2e-3 of a 10-unit arm
    found = diagnosis.classify(_record(error=error), STATIC, reach=10.0)
    assert found["kind"] == "tracking" and found["step"] == 33 and found["link"] is None
    assert diagnosis.cause(found) == "tracking"


def test_sign_changes_ignore_the_first_joint_and_near_zero_angles():
    assert diagnosis.sign_changes(np.array([-3.0, 0.2, 0.0005, 0.3, -0.1])) == 1
    assert diagnosis.sign_changes(np.array([1.0, -0.2, -0.2])) == 0


def test_only_planar_scenes():
    scenario = config.load(ROOT / "configs" / "spatial_static.toml")
    with pytest.raises(TypeError, match="planar"):
        diagnosis.record(config.build_scene(scenario), config.build_params(scenario))


def test_the_record_works_for_any_method_and_dtype():
    scenario = dataclasses.replace(config.load(ROOT / "configs" / "fig6_dynamic.toml"), steps=5)
    scene = config.build_scene(scenario, jnp.float64)
    rec = diagnosis.record(scene, config.build_params(scenario, jnp.float64), "pseudoinverse")
    assert rec.theta.dtype == jnp.float64 and rec.theta.shape == (6, 9)
