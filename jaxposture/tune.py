"""Tuning the controller's gains by gradient descent through whole episodes (optax).

The loss of one episode accumulates three soft terms over its T steps, in the ``lax.scan`` carry
(no trajectory is stored), with each step under ``jax.checkpoint`` so reverse mode keeps only the
(n,) joint angles per step and recomputes the rest:

.. math::

   L = \\frac{w_c}{T}\\sum_k \\frac{\\operatorname{softplus}(\\beta(d^* - c_k))}{\\beta d^*}
     + \\frac{w_e}{T}\\sum_k \\Big(\\frac{e_k}{10^{-3} R}\\Big)^2
     + \\frac{w_v}{T}\\sum_k \\frac{\\lVert\\Delta\\theta_k\\rVert^2}{n\\,\\Delta\\theta_{max}^2}

c_k the clearance, d* the scene's d_s when tuning starts (a fixed target: measured against the
tuned d_s the optimiser would simply lower d_s), e_k the tracking error, R the arm's length,
Δθ_k the joint step and Δθ_max its bound. The first term is a soft minimum (a softplus barrier)
of clearance against d*; it is ≈ (d* - c)/d* inside the safe distance and ≈ 0 outside.

Tuned (kept valid by construction): d_s, Δω (one global value), the null-space gain and the
damping through softplus, the tracking gain through 2·sigmoid (the file's range is (0, 2]).
The singular threshold and the joint-step bound stay fixed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import compiling, config
from .batch import batch_rollout
from .params import ControllerParams
from .rollout import advance
from .scene import Scene

TUNED = ("safe_distance", "rotation_step", "null_space_gain", "tracking_gain", "damping")


class Weights(NamedTuple):
    """Loss weights (see the module docstring) and the barrier's sharpness β [1/length]."""

    clearance: float = 1.0
    tracking: float = 0.01
    speed: float = 0.1
    sharpness: float = 10.0


class Raw(NamedTuple):
    """Unconstrained values of the tuned parameters (all () arrays)."""

    safe_distance: jax.Array
    rotation_step: jax.Array
    null_space_gain: jax.Array
    tracking_gain: jax.Array
    damping: jax.Array


def _softplus_inverse(y: jax.Array) -> jax.Array:
    return y + jnp.log(-jnp.expm1(-y))


def to_raw(params: ControllerParams) -> Raw:
    """The tuned fields of ``params`` as unconstrained values (inverse of :func:`from_raw`)."""
    return Raw(
        safe_distance=_softplus_inverse(params.safe_distance),
        rotation_step=_softplus_inverse(jnp.mean(params.rotation_step)),
        null_space_gain=_softplus_inverse(jnp.maximum(params.null_space_gain, 1e-6)),
        tracking_gain=jnp.log(params.tracking_gain / (2.0 - jnp.minimum(params.tracking_gain, 2.0 - 1e-6))),
        damping=_softplus_inverse(jnp.maximum(params.damping, 1e-6)),
    )


def from_raw(raw: Raw, base: ControllerParams) -> ControllerParams:
    """``base`` with the tuned fields replaced: softplus (> 0), tracking gain 2·sigmoid (0, 2)."""
    return dataclasses.replace(
        base,
        safe_distance=jax.nn.softplus(raw.safe_distance),
        rotation_step=jax.nn.softplus(raw.rotation_step),
        null_space_gain=jax.nn.softplus(raw.null_space_gain),
        tracking_gain=2.0 * jax.nn.sigmoid(raw.tracking_gain),
        damping=jax.nn.softplus(raw.damping),
    )


def episode_loss(
    scene: Scene, params: ControllerParams, target_distance: jax.Array, weights: Weights = Weights(),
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
    raw: Raw, scenes: Scene, base: ControllerParams, target_distance: jax.Array,
    weights: Weights = Weights(), method: str = "posture",
) -> jax.Array:
    """() mean :func:`episode_loss` over ``scenes`` (leading batch axis), params from ``raw``."""
    params = from_raw(raw, base)
    per_scene = jax.vmap(episode_loss, in_axes=(0, None, None, None, None))
    return jnp.mean(per_scene(scenes, params, target_distance, weights, method))


# Compiled once per shape and dtype, shared by every call of :func:`tune`.
loss_and_grad = compiling.jit(jax.value_and_grad(loss), static_argnames=("weights", "method"))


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
    """The tuned values in scenario-file keys and units (degrees for Δω)."""
    return {
        "safe_distance": float(params.safe_distance),
        "rotation_step_deg": math.degrees(float(jnp.mean(params.rotation_step))),
        "null_space_gain": float(params.null_space_gain),
        "tracking_gain": float(params.tracking_gain),
        "damping": float(params.damping),
    }


def optimizer(name: str, learning_rate: float) -> optax.GradientTransformation:
    """An optax optimiser by name (adam, sgd, adamw, …), gradients clipped to norm 1."""
    make = getattr(optax, name, None)
    if name.startswith("_") or not callable(make):
        raise config.ConfigError(f"--optimizer: optax has no optimiser {name!r} (e.g. adam, sgd, adamw)")
    return optax.chain(optax.clip_by_global_norm(1.0), make(learning_rate))


def tune(
    scenes: Scene, base: ControllerParams, iterations: int, opt: optax.GradientTransformation,
    weights: Weights = Weights(), method: str = "posture",
    progress: Callable[[int, float, dict[str, float]], None] | None = None,
) -> TuneResult:
    """``iterations`` optimiser steps on :func:`loss` over ``scenes`` from ``base``.

    The loss is not convex (the controller switches branches), so an adam step can make it
    worse; the result keeps the iterate of lowest training loss, which may be ``base`` itself.
    """
    target = base.safe_distance

    @jax.jit
    def update(raw, state, grad):
        updates, state = opt.update(grad, state, raw)
        return optax.apply_updates(raw, updates), state

    raw = to_raw(base)
    state = opt.init(raw)
    losses, history = [], []
    best, best_raw = 0, raw
    start = time.perf_counter()
    for i in range(iterations + 1):
        value, grad = loss_and_grad(raw, scenes, base, target, weights, method)
        if not np.isfinite(float(value)) or not all(np.isfinite(np.asarray(g)).all() for g in grad):
            raise FloatingPointError(f"tune: non-finite loss or gradient at iteration {i}")
        losses.append(float(value))
        if losses[-1] < losses[best]:
            best, best_raw = i, raw
        history.append(file_values(from_raw(raw, base)))
        if progress is not None:
            progress(i, float(value), history[-1])
        if i < iterations:
            raw, state = update(raw, state, grad)
    return TuneResult(from_raw(best_raw, base), best, losses, history, time.perf_counter() - start)


def evaluate(scenarios: list[config.Scenario], params: ControllerParams, method: str = "posture") -> dict[str, float]:
    """Success rate, mean min clearance and RMS tracking error of ``params`` on ``scenarios``.

    Success: collision-free and max tracking error ≤ 1e-3 of the arm's length.
    """
    from .suite import stack_scenes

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


def plot_loss(path, losses: list[float], title: str) -> None:
    """Loss against iteration, one PNG at ``path`` (Agg canvas, no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(6.0, 3.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(np.arange(len(losses)), losses, marker="o", markersize=3, label="loss of the current parameters")
    ax.axhline(losses[0], color="0.5", linestyle="--", linewidth=1, label="defaults (iteration 0)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("training loss [1]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def run_tune(
    scenario: config.Scenario,
    out,
    *,
    family: str | None = None,
    scenes: int = 8,
    iterations: int = 20,
    learning_rate: float = 0.05,
    optimizer_name: str = "adam",
    train_steps: int | None = None,
    seed: int = 0,
    weights: Weights = Weights(),
    dtype=jnp.float32,
    progress: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Tune on ``scenario`` (or on ``scenes`` suite scenes of ``family``, 75/25 train/test split),
    write ``out``/tuned.toml, history.json and loss.png, and return the held-out comparison.
    ``dtype`` is that of the whole computation (float64 needs ``jax_enable_x64``).
    """
    import json
    from pathlib import Path

    from . import suite
    from .runner import write_atomically
    from .suite import stack_scenes

    if iterations < 0:
        raise config.ConfigError(f"--iterations: must be ≥ 0, got {iterations}")
    method = scenario.controller["method"]
    n = scenario.lengths.size
    short = min(scenario.steps, 200)
    spatial = scenario.dimension == 3
    families = suite.SPATIAL_FAMILIES if spatial else suite.FAMILIES  # a family of the scenario's dimension
    if family is not None:
        if family not in families:
            raise config.ConfigError(f"--family: unknown family {family!r} for a {scenario.dimension}-D scenario "
                                     f"(valid: {', '.join(families)})")
        if scenes < 2:
            raise config.ConfigError(f"--scenes: need at least 2 (train and test), got {scenes}")
        pool = [s.with_controller(**{k: v for k, v in scenario.controller.items() if k != "method"})
                for s in suite.make_family(family, scenes, seed=seed, num_links=n, steps=short)]
        split = max(1, min(scenes - 1, round(0.75 * scenes)))
        train, test = pool[:split], pool[split:]
        held_out = f"{len(test)} held-out {family} scenes (seeds {seed + split}…{seed + scenes - 1}, {short} steps)"
    else:
        check = families[0]  # clutter or clutter3d
        train = [scenario]
        test = [s.with_controller(**{k: v for k, v in scenario.controller.items() if k != "method"})
                for s in suite.make_family(check, 4, seed=1000 + seed, num_links=n, steps=short)]
        held_out = f"{len(test)} held-out {check} scenes (seeds {1000 + seed}…{1003 + seed}, {short} steps, {n} links)"
    base = config.build_params(scenario, dtype)
    batch = truncate(stack_scenes(train, base.safe_distance.dtype), train_steps)
    progress(f"tuning on {len(train)} scene(s) × {batch.num_steps} steps, {iterations} iterations of {optimizer_name} (lr {learning_rate:g})")

    def report(i, value, values):
        shown = ", ".join(f"{k}={v:.4g}" for k, v in values.items())
        progress(f"iteration {i:>3}/{iterations}: loss {value:.5g}  ({shown})")

    result = tune(batch, base, iterations, optimizer(optimizer_name, learning_rate), weights, method, report)
    progress(f"tuned in {result.wall_s:.1f} s (compile included); keeping iteration {result.best_iteration} "
             f"(lowest training loss); evaluating on {held_out}")
    before = evaluate(test, base, method)
    after = evaluate(test, result.params, method)
    tuned_values = file_values(result.params)
    tuned_scenario = scenario.with_controller(**tuned_values)

    def write(folder: Path) -> None:
        if scenario.dimension == 3:
            from .config3d import to_toml
        else:
            to_toml = suite.to_toml
        (folder / "tuned.toml").write_text(to_toml(tuned_scenario))
        history = {"loss": result.loss, "params": result.history, "weights": weights._asdict(),
                   "train_scenes": [s.name for s in train], "train_steps": batch.num_steps,
                   "best_iteration": result.best_iteration,
                   "held_out": {"scenes": [s.name for s in test], "defaults": before, "tuned": after}}
        (folder / "history.json").write_text(json.dumps(history, indent=2) + "\n")
        plot_loss(folder / "loss.png", result.loss,
                  f"{scenario.name}: training loss falls as {optimizer_name} tunes the gains "
                  f"({len(train)} scene{'s' if len(train) > 1 else ''}, {batch.num_steps} steps)")

    write_atomically(Path(out), write)
    return {"before": before, "after": after, "defaults": file_values(base), "tuned": tuned_values,
            "held_out": held_out, "wall_s": result.wall_s, "loss": result.loss,
            "best_iteration": result.best_iteration}
