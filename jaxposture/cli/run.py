"""``jaxposture run``: one scenario, its trajectory, metrics and figures written to a folder."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Callable

import numpy as np

from ..episode import RunResult, json_safe, simulate
from ..scenarios import Scenario
from .common import load_or_builtin, progress
from .files import write_atomically


def write_figures(folder: Path, result: RunResult, title: str) -> None:
    """snapshots.png, metrics.png and episode.gif, planar or spatial as the joints say."""
    from .. import plotting

    a, m = result.arrays, result.metrics
    plotting.plot_snapshots(
        folder / "snapshots.png", a["joints"], a["obstacles"], a["active"], a["target"], title=title
    )
    plotting.plot_metrics(
        folder / "metrics.png", a["clearance"], a["tracking_error"], m["safe_distance"], dt=m["dt"], title=title
    )
    plotting.animate(folder / "episode.gif", a["joints"], a["obstacles"], a["active"], a["target"], title=title)


def run_scenario(
    scenario: Scenario,
    out: Path,
    figures: bool = True,
    progress: Callable[[str], None] = lambda message: None,
) -> RunResult:
    """Simulate and write ``out``/trajectory.npz, metrics.json and (optionally) figures."""
    progress(
        f"rolling out {scenario.name} ({scenario.steps} steps, {scenario.lengths.size} links, "
        f"{len(scenario.obstacles)} obstacles)"
    )
    result = simulate(scenario)
    progress(f"rolled out in {result.metrics['wall_time_s']:.2f} s")

    def write(folder: Path) -> None:
        np.savez_compressed(folder / "trajectory.npz", **result.arrays)
        (folder / "metrics.json").write_text(json.dumps(json_safe(result.metrics), indent=2) + "\n")
        if figures:
            progress("drawing figures")
            write_figures(folder, result, f"{scenario.name}: {scenario.method_name}")

    write_atomically(out, write)
    return result


def command(args: argparse.Namespace) -> int:
    scenario = load_or_builtin(args.config).with_controller(
        method=args.method, safe_distance=args.safe_distance, rotation_step_deg=args.rotation_step, safety=args.safety
    )
    out = Path(args.out) if args.out else Path("runs") / (scenario.name or "scenario")
    result = run_scenario(scenario, out, figures=not args.no_figures, progress=progress)
    m = result.metrics
    verdict = (
        "collision-free" if m["collision_free"] else f"CONTACT first at step {m['first_contact_step']} of {m['steps']}"
    )
    print(f"{scenario.name}: {scenario.method_name} — {verdict}")
    print(f"  min clearance       {m['min_clearance']:.4f} (d_s = {m['safe_distance']:g})")
    print(
        f"  max tracking error  {m['max_tracking_error']:.3e} "
        f"({m['max_tracking_error'] / m['arm_length']:.1e} of the arm's length)"
    )
    if m["first_unreachable_step"] is not None:
        print(f"  OUT OF REACH        the target leaves the arm's reach from step {m['first_unreachable_step']}")
    print(f"  wall time           {m['wall_time_s']:.2f} s ({m['steps']} steps, compile included)")
    print(f"  wrote               {out}/")
    return 0


def add_parser(sub) -> None:
    run = sub.add_parser(
        "run",
        help="run one scenario; write its trajectory, metrics and figures",
        description="Roll out one scenario file and write trajectory.npz, metrics.json, snapshots.png, "
        "metrics.png and episode.gif into a folder.",
    )
    run.add_argument("config", nargs="?", help="scenario TOML (default: the built-in Fig. 5 scene)")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>)")
    run.add_argument("--method", help="null-space method, overriding controller.method (see `jaxposture compare`)")
    run.add_argument("--safe-distance", type=float, help="d_s, overriding controller.safe_distance")
    run.add_argument(
        "--rotation-step", type=float, metavar="DEG", help="Δω in degrees, overriding controller.rotation_step_deg"
    )
    run.add_argument(
        "--safety",
        choices=("none", "damper"),
        help="run the method behind a safety filter, overriding controller.safety",
    )
    run.add_argument("--no-figures", action="store_true", help="write only trajectory.npz and metrics.json")
    run.set_defaults(func=command)
