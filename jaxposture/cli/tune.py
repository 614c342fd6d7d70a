"""``jaxposture tune``: the controller's gains by gradient descent through whole episodes (optax)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Callable

from .. import scenarios
from ..scenarios import ConfigError, Scenario, stack_scenes
from ..scenarios import families as suite
from .files import write_atomically
from .progress import Bar, add_quiet


def _like(scenario: Scenario, others: list[Scenario]) -> list[Scenario]:
    """``others`` with ``scenario``'s [controller] table (its method and settings included)."""
    return [s.with_controller(**scenario.controller) for s in others]


def run_tune(
    scenario: Scenario,
    out,
    *,
    family: str | None = None,
    scenes: int = 8,
    iterations: int = 20,
    learning_rate: float = 0.05,
    optimizer_name: str = "adam",
    train_steps: int | None = None,
    seed: int = 0,
    weights=None,
    dtype=None,
    progress: Callable[[str], None] = lambda message: None,
    tick: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Tune on ``scenario`` (or on ``scenes`` random scenes of ``family``, 75/25 train/test split),
    write ``out``/tuned.toml, history.json and loss.png, and return the held-out comparison.
    ``dtype`` is that of the whole computation (float64 needs ``jax_enable_x64``);
    ``tick(done, total, loss)`` is called after each of the ``iterations + 1`` loss evaluations.
    """
    import jax.numpy as jnp

    from .. import plotting
    from ..tune import Weights, evaluate, file_values, optimizer, truncate, tune  # optax: loaded only to tune

    weights = Weights() if weights is None else weights
    dtype = jnp.float32 if dtype is None else dtype
    if iterations < 0:
        raise ConfigError(f"--iterations: must be ≥ 0, got {iterations}")
    method = scenario.method_name
    n = scenario.lengths.size
    short = min(scenario.steps, 200)
    families = suite.families(scenario.dimension)  # a family of the scenario's dimension
    if family is not None:
        if family not in families:
            raise ConfigError(
                f"--family: unknown family {family!r} for a {scenario.dimension}-D scenario "
                f"(valid: {', '.join(families)})"
            )
        if scenes < 2:
            raise ConfigError(f"--scenes: need at least 2 (train and test), got {scenes}")
        pool = _like(scenario, suite.make_family(family, scenes, seed=seed, num_links=n, steps=short))
        split = max(1, min(scenes - 1, round(0.75 * scenes)))
        train, test = pool[:split], pool[split:]
        held_out = f"{len(test)} held-out {family} scenes (seeds {seed + split}…{seed + scenes - 1}, {short} steps)"
    else:
        check = families[0]  # clutter or clutter3d
        train = [scenario]
        test = _like(scenario, suite.make_family(check, 4, seed=1000 + seed, num_links=n, steps=short))
        held_out = f"{len(test)} held-out {check} scenes (seeds {1000 + seed}…{1003 + seed}, {short} steps, {n} links)"
    base = scenarios.build_params(scenario, dtype)
    batch = truncate(stack_scenes(train, base.safe_distance.dtype), train_steps)
    progress(
        f"tuning on {len(train)} scene(s) × {batch.num_steps} steps, {iterations} iterations of {optimizer_name} "
        f"(lr {learning_rate:g})"
    )

    def report(i, value, values):
        shown = ", ".join(f"{k}={v:.4g}" for k, v in values.items())
        progress(f"iteration {i:>3}/{iterations}: loss {value:.5g}  ({shown})")
        if tick is not None:
            tick(i + 1, iterations + 1, value)

    result = tune(batch, base, iterations, optimizer(optimizer_name, learning_rate), weights, method, report)
    progress(
        f"tuned in {result.wall_s:.1f} s (compile included); keeping iteration {result.best_iteration} "
        f"(lowest training loss); evaluating on {held_out}"
    )
    before = evaluate(test, base, method)
    after = evaluate(test, result.params, method)
    tuned_values = file_values(result.params)
    tuned_scenario = scenario.with_controller(**tuned_values)

    def write(folder: Path) -> None:
        (folder / "tuned.toml").write_text(scenarios.to_toml(tuned_scenario))
        history = {
            "loss": result.loss,
            "params": result.history,
            "weights": weights._asdict(),
            "train_scenes": [s.name for s in train],
            "train_steps": batch.num_steps,
            "best_iteration": result.best_iteration,
            "held_out": {"scenes": [s.name for s in test], "defaults": before, "tuned": after},
        }
        (folder / "history.json").write_text(json.dumps(history, indent=2) + "\n")
        plotting.plot_loss(
            folder / "loss.png",
            result.loss,
            f"{scenario.name}: training loss falls as {optimizer_name} tunes the gains "
            f"({len(train)} scene{'s' if len(train) > 1 else ''}, {batch.num_steps} steps)",
        )

    write_atomically(Path(out), write)
    return {
        "before": before,
        "after": after,
        "defaults": file_values(base),
        "tuned": tuned_values,
        "held_out": held_out,
        "wall_s": result.wall_s,
        "loss": result.loss,
        "best_iteration": result.best_iteration,
    }


def _tune_with(args: argparse.Namespace, scenario: Scenario, out: Path, bar: Bar) -> dict[str, Any]:
    import jax.numpy as jnp

    return run_tune(
        scenario,
        out,
        family=args.family,
        scenes=args.scenes,
        iterations=args.iterations,
        learning_rate=args.learning_rate,
        optimizer_name=args.optimizer,
        train_steps=args.train_steps,
        seed=args.seed,
        dtype=jnp.float64,
        progress=bar.say,
        tick=lambda done, total, loss: bar.update_to(done, total, loss=f"{loss:.4g}"),
    )


def command(args: argparse.Namespace) -> int:
    import jax

    # float64: a whole episode's float32 gradient is mostly rounding (docs/tuning.md).
    jax.config.update("jax_enable_x64", True)
    scenario = scenarios.load(args.config)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name or 'scenario'}_tune"
    with Bar(max(args.iterations, 0) + 1, scenario.name or "tune", "iteration", args.quiet) as bar:
        report = _tune_with(args, scenario, out, bar)
    loss = report["loss"]
    best = report["best_iteration"]
    print(
        f"{scenario.name}: training loss {loss[0]:.4g} (defaults) → {loss[best]:.4g} at iteration {best} of "
        f"{len(loss) - 1}, kept ({report['wall_s']:.1f} s, compile included)"
    )
    print(f"  {'parameter':<20} {'default':>10} {'tuned':>10}")
    for key, value in report["defaults"].items():
        print(f"  {key:<20} {value:>10.4g} {report['tuned'][key]:>10.4g}")
    print(f"  on {report['held_out']}:")
    print(f"  {'metric':<20} {'default':>10} {'tuned':>10}")
    for key in ("success_rate", "collision_free_rate", "min_clearance", "rms_tracking_error"):
        print(f"  {key:<20} {report['before'][key]:>10.4g} {report['after'][key]:>10.4g}")
    print(f"  wrote {out}/ (tuned.toml, history.json, loss.png)")
    return 0


def add_parser(sub) -> None:
    tu = sub.add_parser(
        "tune",
        help="tune the controller's gains by gradient descent through episodes (optax)",
        description="Differentiate whole episodes with respect to d_s, Δω, the gains and the method's own "
        "settings, run an optax optimiser, keep the best iterate and compare it with the defaults "
        "on held-out scenes; write tuned.toml, history.json and loss.png.",
    )
    tu.add_argument("config", help="scenario TOML: its arm and method, and the scene trained on without --family")
    tu.add_argument("--family", help="train on random scenes of this family instead (75/25 train/test split)")
    tu.add_argument("--scenes", type=int, default=8, help="random scenes with --family, train and test (default 8)")
    tu.add_argument("--iterations", type=int, default=20, help="optimiser steps (default 20)")
    tu.add_argument("--learning-rate", type=float, default=0.05, help="learning rate (default 0.05)")
    tu.add_argument("--optimizer", default="adam", help="an optax optimiser by name (default adam)")
    tu.add_argument("--train-steps", type=int, help="cut training episodes to this many steps (default: whole)")
    tu.add_argument("--seed", type=int, default=0, help="first random-scene seed (default 0)")
    tu.add_argument("--out", help="output folder (default: runs/<scenario name>_tune)")
    add_quiet(tu)
    tu.set_defaults(func=command)
