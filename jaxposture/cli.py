"""The ``jaxposture`` command: argument parsing, printing and files only; no numerics here."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import config

BUILTIN = Path(__file__).parent / "scenes"


def _progress(message: str) -> None:
    print(f"[jaxposture] {message}", file=sys.stderr, flush=True)


def _load(path: str | None) -> config.Scenario:
    return config.load(path if path else BUILTIN / "fig5_static.toml")


def _cmd_run(args: argparse.Namespace) -> int:
    from . import runner

    scenario = _load(args.config).with_controller(
        method=args.method, safe_distance=args.safe_distance, rotation_step_deg=args.rotation_step
    )
    out = Path(args.out) if args.out else Path("runs") / (scenario.name or "scenario")
    result = runner.run_scenario(scenario, out, figures=not args.no_figures, progress=_progress)
    m = result.metrics
    verdict = (
        "collision-free"
        if m["collision_free"]
        else f"CONTACT first at step {m['first_contact_step']} of {m['steps']}"
    )
    print(f"{scenario.name}: {m['method']} — {verdict}")
    print(f"  min clearance       {m['min_clearance']:.4f} (d_s = {m['safe_distance']:g})")
    print(f"  max tracking error  {m['max_tracking_error']:.3e} ({m['max_tracking_error'] / m['arm_length']:.1e} of the arm's length)")
    print(f"  wall time           {m['wall_time_s']:.2f} s ({m['steps']} steps, compile included)")
    print(f"  wrote               {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxposture", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario and write its trajectory, metrics and figures")
    run.add_argument("config", nargs="?", help="scenario TOML (default: the built-in Fig. 5 scene)")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>)")
    run.add_argument("--method", help="null-space method, overriding controller.method")
    run.add_argument("--safe-distance", type=float, help="d_s, overriding controller.safe_distance")
    run.add_argument("--rotation-step", type=float, metavar="DEG", help="Δω in degrees")
    run.add_argument("--no-figures", action="store_true", help="write only trajectory.npz and metrics.json")
    run.set_defaults(func=_cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except config.ConfigError as error:
        print(f"jaxposture: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
