"""Throughput and latency as measured on this machine: batched rollouts, one on-line step.

Nothing here is hard-coded: every figure is timed in the run that reports it, and the batched
figure is compared with a Python loop over arms of the single-arm step in the same run.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import scenarios
from .arms import clearance
from .batch import compiled_rollout, place_evenly, program_bytes
from .core import compiling
from .scenarios import Scenario
from .scene import Scene
from .step import posture_step

DEFAULT_BATCHES = (1, 64, 1024, 4096, 16384)


def batched_scene(scene: Scene, batch: int, seed: int = 0) -> Scene:
    """``batch`` copies of the scene with slightly different start angles (random starts)."""
    noise = np.random.default_rng(seed).normal(scale=1e-3, size=(batch,) + scene.theta0.shape)
    theta0 = jnp.asarray(np.asarray(scene.theta0)[None] + noise, scene.theta0.dtype)
    return dataclasses.replace(scene, theta0=theta0)


_SCENE_AXES = Scene(arm=None, obstacles=None, targets=None, theta0=0, dt=None)


def _time(fn: Callable[[], Any], repeats: int) -> float:
    """Best wall time of ``repeats`` calls, seconds."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def throughput(scenario: Scenario, batch: int, steps: int, method: str = "posture", repeats: int = 3) -> dict:
    """Arm-steps per second of a metrics-only batched rollout, and its compile time."""
    scenario = dataclasses.replace(scenario, steps=steps)
    scene = batched_scene(scenarios.build_scene(scenario), batch)
    params = scenarios.build_params(scenario)
    fn = compiled_rollout(method, False, _SCENE_AXES, None)
    scene = place_evenly(scene, _SCENE_AXES)
    start = time.perf_counter()
    compiled = fn.lower(scene, params).compile()
    compile_s = time.perf_counter() - start
    seconds = _time(lambda: compiled(scene, params), repeats)
    return {
        "batch": batch,
        "steps": steps,
        "seconds": seconds,
        "compile_s": compile_s,
        "arm_steps_per_s": batch * steps / seconds,
    }


def memory_per_arm(scenario: Scenario, batch: int, steps: int, method: str = "posture") -> dict:
    """Peak bytes per arm of the batched rollout, by XLA's account of the compiled program
    (:func:`jaxposture.batch.program_bytes`), without and with the per-step trajectory."""
    scenario = dataclasses.replace(scenario, steps=steps)
    scene = batched_scene(scenarios.build_scene(scenario), batch)
    params = scenarios.build_params(scenario)
    out = {}
    for keep, key in ((False, "bytes_per_arm"), (True, "bytes_per_arm_with_trajectory")):
        compiled = compiled_rollout(method, keep, _SCENE_AXES, None).lower(scene, params).compile()
        out[key] = program_bytes(compiled) / batch
    return out


def step_latency(scenario: Scenario, calls: int = 2000) -> dict:
    """Median and 90th-percentile wall time of one jitted ``posture_step`` called from Python."""
    scene = scenarios.build_scene(scenario)
    params = scenarios.build_params(scenario)
    step = compiling.jit(posture_step, static_argnames="method")
    args = (scene.arm, scene.obstacles.at(jnp.zeros((), scene.dt.dtype)), scene.obstacles.active)
    theta = scene.theta0
    jax.block_until_ready(step(*args, theta, scene.targets[0], scene.targets[1], params))
    times = np.empty(calls)
    targets = list(scene.targets[: min(calls + 1, scene.targets.shape[0])])
    for i in range(calls):
        k = i % (len(targets) - 1)
        start = time.perf_counter()
        theta, _ = step(*args, theta, targets[k], targets[k + 1], params)
        theta.block_until_ready()
        times[i] = time.perf_counter() - start
        if k == len(targets) - 2:
            theta = scene.theta0
    return {
        "step_latency_us": float(np.median(times) * 1e6),
        "step_latency_p90_us": float(np.percentile(times, 90) * 1e6),
    }


def python_loop(scenario: Scenario, arms: int, steps: int) -> dict:
    """The same work as a Python loop: each arm stepped (and its clearance measured, as the
    batched rollout does every step) by the jitted single-arm step."""
    scene = scenarios.build_scene(dataclasses.replace(scenario, steps=steps))
    params = scenarios.build_params(scenario)
    arm, obstacles = scene.arm, scene.obstacles

    @compiling.jit
    def step(theta, k):
        theta, _ = posture_step(
            arm, obstacles.at(k * scene.dt), obstacles.active, theta, scene.targets[k], scene.targets[k + 1], params
        )
        return theta, clearance(arm, theta, obstacles.at((k + 1) * scene.dt), obstacles.active)

    thetas = batched_scene(scene, arms).theta0
    jax.block_until_ready(step(thetas[0], 0))
    start = time.perf_counter()
    for a in range(arms):
        theta = thetas[a]
        for k in range(steps):
            theta, c = step(theta, k)
        c.block_until_ready()
    seconds = time.perf_counter() - start
    return {"arms": arms, "steps": steps, "seconds": seconds, "arm_steps_per_s": arms * steps / seconds}
