"""One step and whole episodes: jit equals eager, vmap equals a loop, no recompilation.

The file is compile-bound, so its tests share compiled programs: one jitted step (``_step``) and
one jitted rollout (``_run``) at one scene shape; eager runs are kept only where a test compares
jit with eager (an eager ``lax.scan`` compiles a program of its own).
"""

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxposture as jp
from jaxposture import config

FIG6 = config.load(Path(jp.__file__).parent / "scenes" / "fig6_dynamic.toml")


_TRACES = []  # one entry per trace (i.e. compile) of _run


def rollout(scene, params, method="posture", keep_trajectory=True):
    """jp.rollout, counting its traces; named as it is so that its programs are those of
    jax.jit(jp.rollout) (e.g. test_batch.py's at this scene), shared through the persistent cache."""
    _TRACES.append((method, keep_trajectory))  # runs only while tracing
    return jp.rollout(scene, params, method=method, keep_trajectory=keep_trajectory)


_run = jax.jit(rollout, static_argnames=("method", "keep_trajectory"))
_step = jax.jit(jp.posture_step, static_argnames="method")


def _short(scenario, steps=60):
    return dataclasses.replace(scenario, steps=steps)


@pytest.fixture(scope="module")
def scene():
    return config.build_scene(_short(FIG6), dtype=jnp.float64)


def _params(**kw):
    return jp.controller_params(jnp.float64, **{"safe_distance": 0.3, **kw})


def test_step_jit_equals_eager(scene):
    args = (
        scene.arm,
        scene.obstacles.vertices,
        scene.obstacles.active,
        scene.theta0,
        scene.targets[0],
        scene.targets[1],
        _params(),
    )
    eager = jp.posture_step(*args)
    jitted = _step(*args)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted)):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_step_vmap_equals_loop(scene):
    rng = np.random.default_rng(0)
    thetas = scene.theta0[None, :] + jnp.asarray(rng.normal(scale=0.05, size=(6, scene.theta0.shape[0])))
    ds = jnp.asarray([0.1, 0.2, 0.3, 0.5, 0.8, 1.2])

    def args(theta, d):
        params = dataclasses.replace(_params(), safe_distance=d)
        return (
            scene.arm,
            scene.obstacles.vertices,
            scene.obstacles.active,
            theta,
            scene.targets[0],
            scene.targets[1],
            params,
        )

    batched = jax.jit(jax.vmap(lambda theta, d: jp.posture_step(*args(theta, d))[0]))(thetas, ds)
    for i in range(6):  # the loop runs the file's one jitted step
        np.testing.assert_allclose(batched[i], _step(*args(thetas[i], ds[i]))[0], atol=1e-12)


def test_rollout_jit_equals_eager_and_vmap_equals_loop(scene):
    params = _params()
    eager_summary, eager_traj = jp.rollout(scene, params)
    summary, traj = _run(scene, params)
    np.testing.assert_allclose(traj.theta, eager_traj.theta, atol=1e-9)
    np.testing.assert_allclose(summary.min_clearance, eager_summary.min_clearance, atol=1e-9)

    steps = jnp.radians(jnp.asarray([2.0, 5.0, 10.0, 20.0]))

    def one(w):
        p = dataclasses.replace(params, rotation_step=w)
        return _run(scene, p, keep_trajectory=False)[0]

    batched = jax.vmap(one)(steps)
    for i, w in enumerate(steps):
        single = one(w)
        for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(single)):
            np.testing.assert_allclose(a[i], b, atol=1e-9)


def test_trajectory_and_summary_agree(scene):
    summary, traj = _run(scene, _params())
    assert traj.theta.shape == (61, 9) and traj.joints.shape == (61, 10, 2)
    np.testing.assert_allclose(summary.min_clearance, traj.clearance.min())
    np.testing.assert_allclose(summary.max_tracking_error, traj.tracking_error.max())
    np.testing.assert_allclose(
        traj.joints[:, -1], jax.vmap(jp.end_effector, in_axes=(None, 0))(scene.arm, traj.theta), atol=1e-12
    )
    metrics_only, nothing = _run(scene, _params(), keep_trajectory=False)
    assert nothing is None
    np.testing.assert_allclose(metrics_only.min_clearance, summary.min_clearance)


def test_new_parameter_values_reuse_the_compiled_program(scene):
    # The file's _run (maybe compiled already): after the first call, no new value traces again.
    values = [(d_s, w) for d_s in (0.2, 0.3, 0.5) for w in (5.0, 10.0)]
    first = len(_TRACES)
    for i, (d_s, w) in enumerate(values):
        _run(scene, _params(rotation_step=math.radians(w), safe_distance=d_s), keep_trajectory=False)
        if i == 0:
            assert len(_TRACES) - first <= 1
            first = len(_TRACES)
    assert len(_TRACES) == first


def test_pseudoinverse_method_ignores_obstacles(scene):
    params = _params()
    # No obstacles at the scene's padded shape (every slot inactive, as no_obstacles pads), so
    # both runs are one compiled program.
    nothing = jax.tree.map(jnp.zeros_like, scene.obstacles)
    empty = jp.Scene(scene.arm, nothing, scene.targets, scene.theta0, scene.dt)
    assert not np.any(empty.obstacles.active) and np.all(scene.obstacles.active)
    with_obstacles = _run(scene, params, method="pseudoinverse")[1].theta
    without = _run(empty, params, method="pseudoinverse")[1].theta
    np.testing.assert_allclose(with_obstacles, without, atol=1e-12)
    with pytest.raises(ValueError, match="unknown method"):
        jp.rollout(scene, params, method="nope")


def test_z_norm_has_a_finite_gradient_at_zero():
    """z is exactly 0 whenever no obstacle is near, so ‖z‖ must not give a NaN gradient there."""
    import importlib

    norm = importlib.import_module("jaxposture.core.numerics").safe_norm
    g = jax.grad(norm)(jnp.zeros(4))
    assert np.all(np.isfinite(g)) and np.all(g == 0)
    x = jnp.array([3.0, 4.0])
    np.testing.assert_allclose(jax.grad(norm)(x), x / 5.0, rtol=1e-12)  # float64
