"""``jaxposture sweep``: a grid of controller values over one scenario, as one batched program."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .. import scenarios, sweep
from .files import write_atomically
from .progress import Bar, add_quiet


def command(args: argparse.Namespace) -> int:
    scenario = scenarios.load(args.config)
    axes = {
        "safe_distance": sweep.parse_range(args.safe_distance, "safe_distance"),
        "rotation_step_deg": sweep.parse_range(args.rotation_step, "rotation_step"),
    }
    valid = sweep.sweepable_names(scenario.controller["method"])
    for item in args.param:
        name, _, text = item.partition("=")
        if name not in valid:
            raise scenarios.ConfigError(f"--param {item}: cannot sweep {name!r} (valid: {', '.join(valid)})")
        axes[name] = sweep.parse_range(text, name)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name or 'scenario'}_sweep"
    cells = int(np.prod([len(v) for v in axes.values()]))
    with Bar(cells, scenario.name or "sweep", "cell", args.quiet) as bar:
        bar.say(f"sweeping {cells} cells of {scenario.name} ({scenario.steps} steps each)")

        def chunk_done(done: int, total: int) -> None:  # once per compiled chunk
            bar.update_to(done)
            if not bar.drawn:
                bar.say(f"{done}/{total} cells")

        result = sweep.run_sweep(scenario, axes, chunk_size=args.chunk, progress=chunk_done)

    def write(folder: Path) -> None:
        arrays = {f"axis_{k}": v for k, v in result["axes"].items()}
        arrays.update({k: v for k, v in result.items() if k != "axes"})
        np.savez_compressed(folder / "sweep.npz", **arrays)
        summary = {
            "scenario": scenario.name,
            "method": scenario.controller["method"],
            "steps": scenario.steps,
            "axes": {k: v.tolist() for k, v in result["axes"].items()},
            "cells": {
                k: result[k].tolist() for k in ("collision_free", "min_clearance", "max_tracking_error", "tracking_ok")
            },
        }
        (folder / "sweep.json").write_text(json.dumps(summary) + "\n")
        if not args.no_figures and len(axes) == 2:
            from .. import plotting

            plotting.plot_heatmaps(
                folder / "heatmaps.png",
                result["axes"]["rotation_step_deg"],
                result["axes"]["safe_distance"],
                {
                    "collision-free": result["collision_free"],
                    "min clearance [length]": result["min_clearance"],
                    "max tracking error [length]": result["max_tracking_error"],
                },
                x_label="Δω [deg]",
                y_label="d_s [length]",
                title=f"{scenario.name}: where the {scenario.controller['method']} controller stays safe",
            )

    write_atomically(out, write)
    ok = int(np.sum(result["collision_free"] & result["tracking_ok"]))
    print(f"{scenario.name}: {ok}/{cells} cells collision-free with tracking error ≤ 1e-3 of the arm's length")
    print(f"  wrote {out}/")
    return 0


def add_parser(sub) -> None:
    sw = sub.add_parser(
        "sweep",
        help="a d_s × Δω grid (and more) over one scenario, batched",
        description="Run every cell of a grid of controller values on one scenario as one compiled, batched "
        "program; write sweep.npz, sweep.json and heatmaps.png.",
    )
    sw.add_argument("config", help="scenario TOML")
    sw.add_argument("--safe-distance", required=True, metavar="START:STOP:NUM", help="d_s values (or one number)")
    sw.add_argument(
        "--rotation-step", required=True, metavar="START:STOP:NUM", help="Δω values in degrees (or one number)"
    )
    sw.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=START:STOP:NUM",
        help="sweep a further controller key or method setting too (repeatable), e.g. "
        "null_space_gain=0.5:1:3 or, for the velocity damper, stop_fraction=0.1:0.5:5",
    )
    sw.add_argument("--chunk", type=int, help="cells per compiled call (default: all at once)")
    sw.add_argument("--out", help="output folder (default: runs/<scenario name>_sweep)")
    sw.add_argument("--no-figures", action="store_true", help="write only sweep.npz and sweep.json")
    add_quiet(sw)
    sw.set_defaults(func=command)
