"""Batched rollouts: vmap equals a loop, chunks equal one call, devices equal one device.

The loops' single rollouts are one compiled program: the Fig. 6 scene cut to 60 steps (as in
test_rollout.py, whose jitted rollout at that scene is the same program, so the suite's persistent
cache compiles it once), and the scene family is drawn at that shape.
"""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import quadrilaterals

import jaxposture as jp
from jaxposture import batch, config
from jaxposture.scenarios import families as suite

_rollout = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))
FIG6 = Path(jp.__file__).parent / "scenes" / "fig6_dynamic.toml"


@pytest.fixture(scope="module")
def short():
    return dataclasses.replace(config.load(FIG6), steps=60)


def test_grid_is_the_cartesian_product(short):
    params = config.build_params(short, jnp.float64)
    g = batch.grid(params, safe_distance=[0.1, 0.2], rotation_step=[1.0, 2.0, 3.0])
    assert g.safe_distance.shape == (6,) and g.damping.shape == (6,)
    np.testing.assert_allclose(g.safe_distance, [0.1, 0.1, 0.1, 0.2, 0.2, 0.2])
    np.testing.assert_allclose(g.rotation_step, [1, 2, 3, 1, 2, 3])
    np.testing.assert_allclose(g.damping, params.damping)


def test_parameter_batch_equals_a_loop_and_chunks_equal_one_call(short):
    scene = config.build_scene(short, jnp.float64)
    params = config.build_params(short, jnp.float64)
    g = batch.grid(params, safe_distance=[0.1, 0.3, 0.6], rotation_step=np.radians([5.0, 20.0]))
    summary, traj = batch.batch_rollout(scene, g, keep_trajectory=True)
    chunked, _ = batch.batch_rollout(scene, g, chunk_size=4)  # 4 + a padded 2
    for i in range(6):
        p = jax.tree.map(lambda x, i=i: x[i], g)
        single, single_traj = _rollout(scene, p)
        np.testing.assert_allclose(summary.min_clearance[i], single.min_clearance, atol=1e-9)
        np.testing.assert_allclose(traj.theta[i], single_traj.theta, atol=1e-9)
    for a, b in zip(summary, chunked):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_a_batch_too_big_for_memory_is_chunked_automatically(short, monkeypatch):
    """With a memory budget of a third of what one call of all 6 needs, the batch streams through
    in chunks (none given), with the same results as one call."""
    scene = config.build_scene(short, jnp.float64)
    g = batch.grid(config.build_params(short, jnp.float64), safe_distance=[0.1, 0.3, 0.6], rotation_step=[0.1, 0.2])
    whole, _ = batch.batch_rollout(scene, g, keep_trajectory=True)
    need = []
    real = batch.program_bytes
    monkeypatch.setattr(batch, "program_bytes", lambda c: need.append(real(c)) or need[-1])
    monkeypatch.setattr(batch, "available_bytes", lambda mesh=None: need[0] / 3 / batch.MEMORY_SHARE)
    calls = []
    chunked, _ = batch.batch_rollout(scene, g, keep_trajectory=True, progress=lambda done, total: calls.append(done))
    assert len(calls) >= 3 and calls[-1] == 6, calls
    for a, b in zip(whole, chunked):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_scene_batch_of_a_family_equals_a_loop(short):
    # Drawn at the shape of the short Fig. 6 scene (9 links, 2 polygons of ≤ 4 vertices, 60 steps),
    # so the loop runs the file's one single-rollout program.
    scenes = [
        quadrilaterals(s) for s in suite.make_family("crossing", 3, num_links=9, num_obstacles=2, steps=short.steps)
    ]
    stacked = suite.stack_scenes(scenes, jnp.float64)
    assert stacked.obstacles.vertices.shape[1:] == config.build_scene(short).obstacles.vertices.shape == (2, 4, 2)
    assert any(np.any(p.velocity != 0) for s in scenes for p in s.obstacles)  # some cross
    params = config.build_params(scenes[0], jnp.float64)
    summary, _ = batch.batch_rollout(stacked, params, scene_axes=0, params_axes=None)
    for i, s in enumerate(scenes):
        _, P, V, _ = stacked.obstacles.vertices.shape  # (scenes, polygons, vertices, 2)
        one = config.build_scene(s, jnp.float64, num_vertices=V, num_polygons=P)
        np.testing.assert_allclose(summary.min_clearance[i], _rollout(one, params)[0].min_clearance, atol=1e-9)


def test_nothing_batched_is_refused(short):
    scene = config.build_scene(short)
    with pytest.raises(ValueError, match="nothing is batched"):
        batch.batch_rollout(scene, config.build_params(short), params_axes=None)


SHARDED = r"""
import dataclasses, json, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from jaxposture import batch, config
assert len(jax.devices()) == 4, jax.devices()
s = dataclasses.replace(config.load(sys.argv[1]), steps=60)
scene, params = config.build_scene(s, jnp.float64), config.build_params(s, jnp.float64)
g = batch.grid(params, safe_distance=[0.1, 0.3, 0.6], rotation_step=np.radians([5.0, 20.0]))
many, _ = batch.batch_rollout(scene, g, keep_trajectory=True)  # over the 4 devices
print(json.dumps([x.tolist() for x in many]))
"""


def test_sharded_over_four_cpu_devices_equals_one_device(short):
    """The grid of test_parameter_batch_equals_a_loop_and_chunks_equal_one_call, over 4 devices in
    a subprocess, against this process's one device (the program that test compiled)."""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()  # keep conftest's
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run(
        [sys.executable, "-c", SHARDED, str(FIG6)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    many = json.loads(out.stdout.strip().splitlines()[-1])
    scene, params = config.build_scene(short, jnp.float64), config.build_params(short, jnp.float64)
    g = batch.grid(params, safe_distance=[0.1, 0.3, 0.6], rotation_step=np.radians([5.0, 20.0]))
    one, _ = batch.batch_rollout(scene, g, keep_trajectory=True, mesh=batch.device_mesh(jax.devices()[:1]))
    assert len(many) == len(one)
    for a, b in zip(many, one):
        np.testing.assert_allclose(a, b, atol=1e-9)


CORES = r"""
import json, jax
from jaxposture.batch import cpu_device_per_core
first = cpu_device_per_core()
again = cpu_device_per_core()  # the backend has not started, but the count is now chosen
print(json.dumps([first, again, len(jax.devices("cpu")), cpu_device_per_core()]))
"""


@pytest.mark.parametrize("chosen", [None, "env", "flag"])
def test_a_cpu_device_per_core_unless_the_user_chose(chosen):
    """In a fresh process: one CPU device per usable CPU, set once; a count the user chose
    (JAX_NUM_CPU_DEVICES, or XLA_FLAGS beside other flags) is kept; after the backend starts
    nothing changes."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"}
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "host_platform_device_count" not in f]
    if chosen == "flag":
        flags.insert(0, "--xla_force_host_platform_device_count=3")
    env["XLA_FLAGS"], env["JAX_PLATFORMS"] = " ".join(flags), "cpu"
    if chosen == "env":
        env["JAX_NUM_CPU_DEVICES"] = "1"
    out = subprocess.run([sys.executable, "-c", CORES], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    first, again, devices, after_start = json.loads(out.stdout.strip().splitlines()[-1])
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    expected = {None: (True, False, cpus, False), "env": (False, False, 1, False), "flag": (False, False, 3, False)}
    assert (first, again, devices, after_start) == expected[chosen]


@pytest.mark.parametrize("dimension", [2, 3])
def test_no_method_calls_lapack(dimension):
    """No rollout of a registered method (behind the damper filter too) lowers to a LAPACK call
    on CPU (every one is a ``lapack_…`` custom call): a LAPACK call per matrix is slow under vmap,
    and in jaxlib 0.10.2 a program with LAPACK calls can hang on several CPU devices (the 3-D
    damper's QP did, sharded over two; batch.cpu_device_per_core)."""
    from jaxposture import methods, scenarios
    from jaxposture.rollout import rollout

    # 3-D: the boxes of spatial_static, whose kernel traces in a fraction of a hull's time.
    path = {2: FIG6, 3: FIG6.with_name("spatial_static.toml")}[dimension]
    scene = dataclasses.replace(scenarios.load(path), steps=5)
    built = scenarios.build_scene(scene)
    for name in methods.names(dimension):
        for safety in ("none", "damper"):
            params = scenarios.build_params(scene.with_controller(method=name, safety=safety))
            method = methods.with_safety(name, safety)
            text = jax.jit(lambda s, p, m=method: rollout(s, p, method=m)).lower(built, params).as_text()
            assert "lapack_" not in text, method
