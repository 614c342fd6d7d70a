"""Every null-space method on the scene suite, batched: the table behind `jaxposture compare`."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from . import config, suite
from .batch import batch_rollout
from .control import METHODS


def compare(
    families: tuple[str, ...] = suite.FAMILIES,
    scenes: int = 100,
    num_links: int = 10,
    steps: int = 400,
    methods: tuple[str, ...] | None = None,
    progress: Callable[[str], None] = lambda message: None,
) -> list[dict]:
    """One row per (family, method): success (collision-free and max tracking error ≤ 1e-3 of
    the arm's length), collision-free rate, mean of the per-scene minimum clearance, median of the
    per-scene maximum tracking error, largest joint speed, and wall time per arm-step (compile
    included: each method compiles once per family)."""
    methods = tuple(sorted(METHODS)) if methods is None else methods
    rows = []
    for family in families:
        scenarios = suite.make_family(family, scenes, num_links=num_links, steps=steps)
        stacked = suite.stack_scenes(scenarios)
        params = config.build_params(scenarios[0])
        reach = np.array([s.reach for s in scenarios])
        for method in methods:
            progress(f"{family}: {method} on {scenes} scenes")
            start = time.perf_counter()
            summary, _ = batch_rollout(stacked, params, scene_axes=0, params_axes=None, method=method)
            wall = time.perf_counter() - start
            free = summary.first_contact_step < 0
            ok = free & (summary.max_tracking_error <= 1e-3 * reach)
            rows.append({
                "family": family, "method": method, "scenes": scenes, "success": float(ok.mean()),
                "collision_free": float(free.mean()), "mean_min_clearance": float(np.mean(summary.min_clearance)),
                "median_max_tracking_error": float(np.median(summary.max_tracking_error)),
                "max_joint_speed": float(np.max(summary.max_joint_speed)),
                "us_per_arm_step": wall / (scenes * steps) * 1e6,
            })
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| family | method | success | collision-free | mean min clearance | median max tracking error | µs / arm-step |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['family']} | {r['method']} | {r['success']:.3f} | {r['collision_free']:.3f} | "
                     f"{r['mean_min_clearance']:.3f} | {r['median_max_tracking_error']:.2e} | {r['us_per_arm_step']:.1f} |")
    return "\n".join(lines) + "\n"
