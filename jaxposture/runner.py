"""One scenario from file to results: roll it out, write trajectory, metrics and figures.

Output is written into a temporary folder beside the destination and renamed into place, so
an interrupted run never leaves a half-written result.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import numpy as np

from . import compiling, config
from .rollout import rollout

_rollout = compiling.jit(rollout, static_argnames=("method", "keep_trajectory"))


class RunResult(NamedTuple):
    metrics: dict[str, Any]
    arrays: dict[str, np.ndarray]


def simulate(scenario: config.Scenario) -> RunResult:
    """Roll out ``scenario`` with its [controller]; the arrays of trajectory.npz and the metrics."""
    scene = config.build_scene(scenario)
    params = config.build_params(scenario)
    method = scenario.controller["method"]
    start = time.perf_counter()
    summary, trajectory = jax.block_until_ready(_rollout(scene, params, method=method))
    wall = time.perf_counter() - start
    steps = np.arange(scenario.steps + 1)
    obstacles = np.asarray(scene.obstacles.vertices)[None] + (
        steps[:, None, None, None] * scenario.dt * np.asarray(scene.obstacles.velocity)[None, :, None, :]
    )
    arrays = {
        "theta": np.asarray(trajectory.theta),
        "joints": np.asarray(trajectory.joints),
        "target": np.asarray(scene.targets),
        "obstacles": obstacles.astype(np.float32),
        "active": np.asarray(scene.obstacles.active),
        "clearance": np.asarray(trajectory.clearance),
        "tracking_error": np.asarray(trajectory.tracking_error),
        "z_norm": np.asarray(trajectory.z_norm),
        "joint_speed": np.asarray(trajectory.joint_speed),
    }
    first = int(summary.first_contact_step)
    metrics = {
        "scenario": scenario.name,
        "min_clearance": float(summary.min_clearance),
        "max_tracking_error": float(summary.max_tracking_error),
        "collision_free": first < 0,
        "first_contact_step": first if first >= 0 else None,
        "steps": scenario.steps,
        "wall_time_s": wall,
        "max_joint_speed": float(summary.max_joint_speed),
        "first_unreachable_step": None if int(summary.first_unreachable_step) < 0 else int(summary.first_unreachable_step),
        "arm_length": scenario.reach,
        **scenario.controller,
        "link_lengths": scenario.lengths.tolist(),
        "link_radius": scenario.link_radius,
        "dt": scenario.dt,
    }
    return RunResult(metrics, arrays)


def _json_safe(metrics: dict[str, Any]) -> dict[str, Any]:
    """Non-finite floats as null (strict JSON has no Infinity): e.g. clearance with no obstacle."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in metrics.items()}


def write_atomically(out: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a fresh temporary folder, then move it to ``out`` (replacing it)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private (0700); give it mkdir's mode
        write(tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_figures(folder: Path, result: RunResult, title: str) -> None:
    """snapshots.png, metrics.png and episode.gif; 3-D episodes (joints (T+1, n+1, 3)) are drawn
    by :mod:`jaxposture.plotting3d`, the metrics plot is the same for both."""
    from . import plotting

    a, m = result.arrays, result.metrics
    scene = plotting
    if a["joints"].shape[-1] == 3:
        from . import plotting3d as scene
    scene.plot_snapshots(folder / "snapshots.png", a["joints"], a["obstacles"], a["active"], a["target"], title=title)
    plotting.plot_metrics(folder / "metrics.png", a["clearance"], a["tracking_error"], m["safe_distance"], dt=m["dt"], title=title)
    scene.animate(folder / "episode.gif", a["joints"], a["obstacles"], a["active"], a["target"], title=title)


def run_scenario(
    scenario: config.Scenario,
    out: Path,
    figures: bool = True,
    progress: Callable[[str], None] = lambda message: None,
) -> RunResult:
    """Simulate and write ``out``/trajectory.npz, metrics.json and (optionally) figures."""
    progress(f"rolling out {scenario.name} ({scenario.steps} steps, {scenario.lengths.size} links, {len(scenario.obstacles)} obstacles)")
    result = simulate(scenario)
    progress(f"rolled out in {result.metrics['wall_time_s']:.2f} s")

    def write(folder: Path) -> None:
        np.savez_compressed(folder / "trajectory.npz", **result.arrays)
        (folder / "metrics.json").write_text(json.dumps(_json_safe(result.metrics), indent=2) + "\n")
        if figures:
            progress("drawing figures")
            title = f"{scenario.name}: {result.metrics['method']}"
            write_figures(folder, result, title)

    write_atomically(out, write)
    return result
