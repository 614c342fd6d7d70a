"""Every null-space method on the scene suite, batched: the table behind `jaxposture compare`.

The scenes are seeded from :data:`SEED` on, a range disjoint from the seeds the defaults of every
method were chosen on (``experiments/choose_defaults.py``, ``experiments/choose_baseline_gains.py``
use seeds 0…47), so the table measures held-out scenes.
"""

from __future__ import annotations

import time
from typing import Callable

import jax
import numpy as np

from . import methods as registry
from . import scenarios
from .batch import compiled_rollout, place_evenly
from .rollout import Summary, Trajectory
from .scenarios import families as suite

SEED = 100_000


def run_method(stacked, params, method: str) -> tuple[Summary, Trajectory, float, float]:
    """One method on a stacked family: summary, trajectory, compile seconds, run seconds.

    The scenes are sharded over the devices (a CPU's cores, see batch.cpu_device_per_core) when
    they divide evenly; otherwise they run on one."""
    fn = compiled_rollout(method, True, 0, None)  # every scene leaf batched, params shared
    stacked = place_evenly(stacked, 0)  # this process's devices: each process runs the whole table
    start = time.perf_counter()
    compiled = fn.lower(stacked, params).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    summary, trajectory = jax.block_until_ready(compiled(stacked, params))
    return summary, trajectory, compile_s, time.perf_counter() - start


def compare(
    families: tuple[str, ...] = suite.FAMILIES,
    scenes: int = 100,
    num_links: int = 10,
    steps: int = 400,
    methods: tuple[str, ...] | None = None,
    seed: int = SEED,
    progress: Callable[[str], None] = lambda message: None,
    safety: tuple[str, ...] = ("none",),
    tick: Callable[[int, int], None] | None = None,
    keep: Callable[[str, str, np.ndarray, Summary, Trajectory], None] | None = None,
) -> tuple[list[dict], dict[str, dict[str, np.ndarray]]]:
    """Every method on ``scenes`` suite scenes per family, each with its own default gains.

    ``methods`` None runs every registered method that has a z function for the families' arms;
    each runs once per entry of ``safety`` (``jaxposture.methods.SAFETY``), its rows named after
    it (``posture``, ``posture+damper``). ``tick(done, total)`` is called after each of these runs,
    and ``keep(family, method, success, summary, trajectory)`` with its per-scene results (leading
    axis the scenes), to keep what it wants of them (the CLI's figures of a lost scene).

    Returns:
      rows: one dict per (family, method): success (collision-free and max tracking error ≤ 1e-3
        of the arm's length), collision-free rate, mean of the per-scene minimum clearance, RMS
        tracking error over all steps and scenes, median of the per-scene maximum tracking
        error, mean joint speed (of the fastest joint, over steps and scenes) [rad/s], compile
        seconds (trace included; a load where a compilation cache holds the program) and run
        microseconds per arm-step (compile excluded).
      success: per family and method, the (scenes,) bool success of each scene, for finding the
        scenes where one method beats another.
    """
    rows, success = [], {}
    runs = {f: registry.names(suite.dimension_of(f)) if methods is None else methods for f in families}
    total, done = sum(len(m) for m in runs.values()) * len(safety), 0
    for family in families:
        family_methods = runs[family]
        family_scenes = suite.make_family(family, scenes, seed=seed, num_links=num_links, steps=steps)
        stacked = scenarios.stack_scenes(family_scenes)
        reach = np.array([s.reach for s in family_scenes])
        success[family] = {}
        for base, filter_ in ((m, f) for m in family_methods for f in safety):
            method = registry.with_safety(base, filter_)
            progress(f"{family}: {method} on {scenes} scenes")
            params = scenarios.build_params(family_scenes[0].with_controller(method=base, safety=filter_))
            summary, trajectory, compile_s, run_s = run_method(stacked, params, method)
            free = np.asarray(summary.first_contact_step) < 0
            ok = free & (np.asarray(summary.max_tracking_error) <= 1e-3 * reach)
            success[family][method] = ok
            if keep is not None:
                keep(family, method, ok, summary, trajectory)
            rows.append(
                {
                    "family": family,
                    "method": method,
                    "scenes": scenes,
                    "steps": steps,
                    "success": float(ok.mean()),
                    "collision_free": float(free.mean()),
                    "mean_min_clearance": float(np.mean(summary.min_clearance)),
                    "rms_tracking_error": float(
                        np.sqrt(np.mean(np.asarray(trajectory.tracking_error, np.float64) ** 2))
                    ),
                    "median_max_tracking_error": float(np.median(summary.max_tracking_error)),
                    "mean_joint_speed": float(np.mean(trajectory.joint_speed)),
                    "compile_s": compile_s,
                    "us_per_arm_step": run_s / (scenes * steps) * 1e6,
                }
            )
            done += 1
            if tick is not None:
                tick(done, total)
    return rows, success


def markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table, one line per (family, method)."""
    lines = [
        "| family | method | success | collision-free | mean min clearance | RMS tracking error | "
        "median max tracking error | mean joint speed [rad/s] | µs / arm-step |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['family']} | {r['method']} | {r['success']:.3f} | {r['collision_free']:.3f} | "
            f"{r['mean_min_clearance']:.3f} | {r['rms_tracking_error']:.2e} | "
            f"{r['median_max_tracking_error']:.2e} | {r['mean_joint_speed']:.3f} | {r['us_per_arm_step']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def defeats(success: dict[str, dict[str, np.ndarray]], method: str = "posture") -> dict[str, tuple[int, str] | None]:
    """Per family, the first scene (index, winning method) where ``method`` fails and another
    method succeeds, preferring the method with the highest success on that family; None if none."""
    found = {}
    for family, by_method in success.items():
        others = sorted((m for m in by_method if m != method), key=lambda m: -by_method[m].mean())
        found[family] = None
        for other in others:
            wins = np.flatnonzero(~by_method[method] & by_method[other])
            if wins.size:
                found[family] = (int(wins[0]), other)
                break
    return found
