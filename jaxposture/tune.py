"""Tuning the controller's gains by gradient descent through whole episodes (optax).

The loss of one episode accumulates three soft terms over its T steps, in the ``lax.scan`` carry
(no trajectory is stored). :data:`loss_and_grad` differentiates it in forward mode (a handful of
tuned values); each step is under ``jax.checkpoint`` as well, so reverse mode (``jax.grad`` of
:func:`loss`) keeps only the (n,) joint angles per step and recomputes the rest:

.. math::

   L = \\frac{w_c}{T}\\sum_k \\frac{\\operatorname{softplus}(\\beta(d^* - c_k))}{\\beta d^*}
     + \\frac{w_e}{T}\\sum_k \\Big(\\frac{e_k}{10^{-3} R}\\Big)^2
     + \\frac{w_v}{T}\\sum_k \\frac{\\lVert\\Delta\\theta_k\\rVert^2}{n\\,\\Delta\\theta_{max}^2}

c_k the clearance, d* the scene's d_s when tuning starts (a fixed target: measured against the
tuned d_s the optimiser would simply lower d_s), e_k the tracking error, R the arm's length,
Δθ_k the joint step and Δθ_max its bound. The first term is a soft minimum (a softplus barrier)
of clearance against d*; it is ≈ (d* - c)/d* inside the safe distance and ≈ 0 outside.

Tuned (kept valid by construction): d_s, Δω (one global value), the null-space gain and the
damping through softplus, the tracking gain through 2·sigmoid (the file's range is (0, 2]), and
the method's own traced settings, through a sigmoid onto their bounds or a softplus where they
have none. The singular threshold and the joint-step bound stay fixed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, NamedTuple

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax

from . import methods
from .batch import batch_rollout
from .core import compiling
from .core.params import ControllerParams
from .core.pytree import replace, traced_fields
from .rollout import advance
from .scenarios import ConfigError, Scenario, stack_scenes
from .scene import Scene

TUNED = ("safe_distance", "rotation_step", "null_space_gain", "tracking_gain", "damping")


class Weights(NamedTuple):
    """Loss weights (see the module docstring) and the barrier's sharpness β [1/length]."""

    clearance: float = 1.0
    tracking: float = 0.01
    speed: float = 0.1
    sharpness: float = 10.0


class Raw(NamedTuple):
    """Unconstrained values of the tuned parameters (all () arrays); ``settings`` maps each of
    the method's traced settings to its unconstrained value (empty for a method without)."""

    safe_distance: jax.Array
    rotation_step: jax.Array
    null_space_gain: jax.Array
    tracking_gain: jax.Array
    damping: jax.Array
    settings: dict = {}  # noqa: RUF012 - a NamedTuple default, never mutated


def _softplus_inverse(y: jax.Array) -> jax.Array:
    return y + jnp.log(-jnp.expm1(-y))


def _logit(p: jax.Array) -> jax.Array:
    return jnp.log(p / (1.0 - p))


def to_raw(params: ControllerParams, bounds: dict | None = None) -> Raw:
    """The tuned fields of ``params`` as unconstrained values (inverse of :func:`from_raw`).

    ``bounds``: per setting, its open interval (:attr:`jaxposture.methods.Method.bounds`)."""
    bounds = bounds or {}
    own = {}
    for name in traced_fields(params.settings):
        value = jnp.asarray(getattr(params.settings, name), params.safe_distance.dtype)
        if name in bounds:
            low, high = bounds[name]
            own[name] = _logit((value - low) / (high - low))
        else:
            own[name] = _softplus_inverse(jnp.maximum(value, 1e-6))
    return Raw(
        safe_distance=_softplus_inverse(params.safe_distance),
        rotation_step=_softplus_inverse(jnp.mean(params.rotation_step)),
        null_space_gain=_softplus_inverse(jnp.maximum(params.null_space_gain, 1e-6)),
        tracking_gain=jnp.log(params.tracking_gain / (2.0 - jnp.minimum(params.tracking_gain, 2.0 - 1e-6))),
        damping=_softplus_inverse(jnp.maximum(params.damping, 1e-6)),
        settings=own,
    )


def from_raw(raw: Raw, base: ControllerParams, bounds: dict | None = None) -> ControllerParams:
    """``base`` with the tuned fields replaced: softplus (> 0), tracking gain 2·sigmoid (0, 2),
    a bounded setting low + (high - low)·sigmoid."""
    bounds = bounds or {}
    settings = base.settings
    if raw.settings:
        own = {}
        for name, value in raw.settings.items():
            if name in bounds:
                low, high = bounds[name]
                own[name] = low + (high - low) * jax.nn.sigmoid(value)
            else:
                own[name] = jax.nn.softplus(value)
        settings = replace(settings, **own)
    return dataclasses.replace(
        base,
        safe_distance=jax.nn.softplus(raw.safe_distance),
        rotation_step=jax.nn.softplus(raw.rotation_step),
        null_space_gain=jax.nn.softplus(raw.null_space_gain),
        tracking_gain=2.0 * jax.nn.sigmoid(raw.tracking_gain),
        damping=jax.nn.softplus(raw.damping),
        settings=settings,
    )


def episode_loss(
    scene: Scene,
    params: ControllerParams,
    target_distance: jax.Array,
    weights: Weights = Weights(),
    method: str = "posture",
) -> jax.Array:
    """() the loss of one episode (module docstring); target_distance is d* [length]."""
    n = scene.theta0.size  # joint coordinates: n planar, 2n spatial
    reach = jnp.sum(scene.arm.lengths)
    beta = weights.sharpness

    def barrier(c):
        c = jnp.minimum(c, 10.0 * target_distance)  # no obstacle: clearance is inf
        return jax.nn.softplus(beta * (target_distance - c)) / (beta * target_distance)

    @jax.checkpoint
    def step(carry, k):
        theta, total = carry
        theta_next, info, c, e = advance(scene, params, method, theta, k)
        term = (
            weights.clearance * barrier(c)
            + weights.tracking * (e / (1e-3 * reach)) ** 2
            + weights.speed * jnp.sum(info.joint_step**2) / (n * params.max_joint_step**2)
        )
        return (theta_next, total + term), None

    start = (scene.theta0, jnp.zeros((), scene.theta0.dtype))
    (_, total), _ = jax.lax.scan(step, start, jnp.arange(scene.num_steps))
    return total / scene.num_steps


def loss(
    raw: Raw,
    scenes: Scene,
    base: ControllerParams,
    target_distance: jax.Array,
    weights: Weights = Weights(),
    method: str = "posture",
) -> jax.Array:
    """() mean :func:`episode_loss` over ``scenes`` (leading batch axis), params from ``raw``."""
    params = from_raw(raw, base, methods.get(method).bounds)
    per_scene = jax.vmap(episode_loss, in_axes=(0, None, None, None, None))
    return jnp.mean(per_scene(scenes, params, target_distance, weights, method))


def _forward_value_and_grad(fun: Callable) -> Callable:
    """``jax.value_and_grad(fun)`` (in its first argument) by forward mode: one JVP per value, batched.

    A few tuned values (5 shared, a method's settings) against hundreds of steps: forward mode
    has no transpose, no recomputation under checkpoint and nothing stored per step, so on the
    Fig. 5 scene :func:`loss` compiles in about half reverse mode's time and runs faster
    (``python experiments/gradient_compile.py``; docs/performance.md). The same gradient, to
    rounding (tests/test_tune.py). The wrapper keeps ``fun``'s signature (so ``jit`` finds its
    static arguments by name).
    """

    @functools.wraps(fun)
    def value_and_grad(raw, *args, **kwargs):
        flat, unravel = jax.flatten_util.ravel_pytree(raw)
        along = lambda x: fun(unravel(x), *args, **kwargs)  # noqa: E731
        values, slopes = jax.vmap(lambda t: jax.jvp(along, (flat,), (t,)))(jnp.eye(flat.size, dtype=flat.dtype))
        return values[0], unravel(slopes)

    return value_and_grad


# Compiled once per shape and dtype, shared by every call of :func:`tune`.
loss_and_grad = compiling.jit(_forward_value_and_grad(loss), static_argnames=("weights", "method"))


def truncate(scenes: Scene, steps: int | None) -> Scene:
    """Scenes cut to their first ``steps`` control steps (None: unchanged)."""
    if steps is None or steps >= scenes.num_steps:
        return scenes
    return dataclasses.replace(scenes, targets=scenes.targets[..., : steps + 1, :])


class TuneResult(NamedTuple):
    params: ControllerParams  # the iterate with the lowest training loss (iteration 0: defaults)
    best_iteration: int
    loss: list[float]  # loss before each iteration's update, then the final loss
    history: list[dict[str, float]]  # file-unit controller values, one entry per loss entry
    wall_s: float


def file_values(params: ControllerParams) -> dict[str, float]:
    """The tuned values in scenario-file keys and units (degrees for Δω; settings in their own)."""
    return {
        "safe_distance": float(params.safe_distance),
        "rotation_step_deg": math.degrees(float(jnp.mean(params.rotation_step))),
        "null_space_gain": float(params.null_space_gain),
        "tracking_gain": float(params.tracking_gain),
        "damping": float(params.damping),
        **{name: float(getattr(params.settings, name)) for name in traced_fields(params.settings)},
    }


def optimizer(name: str, learning_rate: float) -> optax.GradientTransformation:
    """An optax optimiser by name (adam, sgd, adamw, …), gradients clipped to norm 1."""
    make = getattr(optax, name, None)
    if name.startswith("_") or not callable(make):
        raise ConfigError(f"--optimizer: optax has no optimiser {name!r} (e.g. adam, sgd, adamw)")
    return optax.chain(optax.clip_by_global_norm(1.0), make(learning_rate))


def tune(
    scenes: Scene,
    base: ControllerParams,
    iterations: int,
    opt: optax.GradientTransformation,
    weights: Weights = Weights(),
    method: str = "posture",
    progress: Callable[[int, float, dict[str, float]], None] | None = None,
) -> TuneResult:
    """``iterations`` optimiser steps on :func:`loss` over ``scenes`` from ``base``.

    The loss is not convex (the controller switches branches), so an adam step can make it
    worse; the result keeps the iterate of lowest training loss, which may be ``base`` itself.
    """
    target = base.safe_distance
    method = methods.get(method)  # looked up once, outside the compiled loss (a name is only its key)
    bounds = method.bounds

    @jax.jit
    def update(raw, state, grad):
        updates, state = opt.update(grad, state, raw)
        return optax.apply_updates(raw, updates), state

    raw = to_raw(base, bounds)
    state = opt.init(raw)
    losses, history = [], []
    best, best_raw = 0, raw
    start = time.perf_counter()
    for i in range(iterations + 1):
        value, grad = loss_and_grad(raw, scenes, base, target, weights, method)
        if not np.isfinite(float(value)) or not all(np.isfinite(np.asarray(g)).all() for g in jax.tree.leaves(grad)):
            raise FloatingPointError(f"tune: non-finite loss or gradient at iteration {i}")
        losses.append(float(value))
        if losses[-1] < losses[best]:
            best, best_raw = i, raw
        history.append(file_values(from_raw(raw, base, bounds)))
        if progress is not None:
            progress(i, float(value), history[-1])
        if i < iterations:
            raw, state = update(raw, state, grad)
    return TuneResult(from_raw(best_raw, base, bounds), best, losses, history, time.perf_counter() - start)


def evaluate(scenarios: list[Scenario], params: ControllerParams, method: str = "posture") -> dict[str, float]:
    """Success rate, mean min clearance and RMS tracking error of ``params`` on ``scenarios``.

    Success: collision-free and max tracking error ≤ 1e-3 of the arm's length.
    """
    scenes = stack_scenes(scenarios, params.safe_distance.dtype)
    summary, trajectory = batch_rollout(
        scenes, params, scene_axes=0, params_axes=None, method=method, keep_trajectory=True
    )
    reach = np.asarray([s.reach for s in scenarios])
    ok = (summary.first_contact_step < 0) & (summary.max_tracking_error <= 1e-3 * reach)
    return {
        "success_rate": float(np.mean(ok)),
        "collision_free_rate": float(np.mean(summary.first_contact_step < 0)),
        "min_clearance": float(np.mean(summary.min_clearance)),
        "rms_tracking_error": float(np.sqrt(np.mean(trajectory.tracking_error**2))),
    }
