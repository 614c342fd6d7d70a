"""The ``jaxposture`` command: argument parsing, printing and files only; no numerics here."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import compiling, config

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
    if m["first_unreachable_step"] is not None:
        print(f"  OUT OF REACH        the target leaves the arm's reach from step {m['first_unreachable_step']}")
    print(f"  wall time           {m['wall_time_s']:.2f} s ({m['steps']} steps, compile included)")
    print(f"  wrote               {out}/")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from . import runner, sweep

    scenario = config.load(args.config)
    axes = {
        "safe_distance": sweep.parse_range(args.safe_distance, "safe_distance"),
        "rotation_step_deg": sweep.parse_range(args.rotation_step, "rotation_step"),
    }
    for item in args.param:
        name, _, text = item.partition("=")
        if name not in sweep.SWEEPABLE:
            raise config.ConfigError(f"--param {item}: cannot sweep {name!r} (valid: {', '.join(sweep.SWEEPABLE)})")
        axes[name] = sweep.parse_range(text, name)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name or 'scenario'}_sweep"
    cells = int(np.prod([len(v) for v in axes.values()]))
    _progress(f"sweeping {cells} cells of {scenario.name} ({scenario.steps} steps each)")
    result = sweep.run_sweep(scenario, axes, chunk_size=args.chunk, progress=lambda d, t: _progress(f"{d}/{t} cells"))

    def write(folder: Path) -> None:
        arrays = {f"axis_{k}": v for k, v in result["axes"].items()}
        arrays.update({k: v for k, v in result.items() if k != "axes"})
        np.savez_compressed(folder / "sweep.npz", **arrays)
        summary = {
            "scenario": scenario.name,
            "method": scenario.controller["method"],
            "steps": scenario.steps,
            "axes": {k: v.tolist() for k, v in result["axes"].items()},
            "cells": {k: result[k].tolist() for k in ("collision_free", "min_clearance", "max_tracking_error", "tracking_ok")},
        }
        (folder / "sweep.json").write_text(json.dumps(summary) + "\n")
        if not args.no_figures and len(axes) == 2:
            from . import plotting

            plotting.plot_heatmaps(
                folder / "heatmaps.png", result["axes"]["rotation_step_deg"], result["axes"]["safe_distance"],
                {
                    "collision-free": result["collision_free"],
                    "min clearance [length]": result["min_clearance"],
                    "max tracking error [length]": result["max_tracking_error"],
                },
                x_label="Δω [deg]", y_label="d_s [length]",
                title=f"{scenario.name}: where the {scenario.controller['method']} controller stays safe",
            )

    runner.write_atomically(out, write)
    ok = int(np.sum(result["collision_free"] & result["tracking_ok"]))
    print(f"{scenario.name}: {ok}/{cells} cells collision-free with tracking error ≤ 1e-3 of the arm's length")
    print(f"  wrote {out}/")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp

    from . import tune

    # float64: the float32 gradient of a whole episode is dominated by rounding (on the Fig. 5
    # scene, 800 steps, its d_s component is +5.6 or -7.8 depending on the build; float64: -4.04).
    jax.config.update("jax_enable_x64", True)
    scenario = config.load(args.config)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name or 'scenario'}_tune"
    report = tune.run_tune(
        scenario, out, family=args.family, scenes=args.scenes, iterations=args.iterations,
        learning_rate=args.learning_rate, optimizer_name=args.optimizer, train_steps=args.train_steps,
        seed=args.seed, dtype=jnp.float64, progress=_progress,
    )
    loss = report["loss"]
    best = report["best_iteration"]
    print(f"{scenario.name}: training loss {loss[0]:.4g} (defaults) → {loss[best]:.4g} at iteration {best} of {len(loss) - 1}, kept ({report['wall_s']:.1f} s, compile included)")
    print(f"  {'parameter':<20} {'default':>10} {'tuned':>10}")
    for key, value in report["defaults"].items():
        print(f"  {key:<20} {value:>10.4g} {report['tuned'][key]:>10.4g}")
    print(f"  on {report['held_out']}:")
    print(f"  {'metric':<20} {'default':>10} {'tuned':>10}")
    for key in ("success_rate", "collision_free_rate", "min_clearance", "rms_tracking_error"):
        print(f"  {key:<20} {report['before'][key]:>10.4g} {report['after'][key]:>10.4g}")
    print(f"  wrote {out}/ (tuned.toml, history.json, loss.png)")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    import json

    from . import bench

    scenario = _load(args.config)
    batches = [args.batch] if args.batch else list(bench.DEFAULT_BATCHES)
    rows = []
    for b in batches:
        _progress(f"batch {b}: compiling and timing {args.steps} steps")
        rows.append(bench.throughput(scenario, b, args.steps))
    _progress("on-line step latency")
    latency = bench.step_latency(scenario)
    loop_arms = min(16, max(batches))
    _progress(f"Python loop over {loop_arms} arms")
    loop = bench.python_loop(scenario, loop_arms, min(args.steps, 25))
    device = jax_device()
    print(f"{scenario.name}: {scenario.lengths.size} links, {len(scenario.obstacles)} obstacles, float32, clearance every step; {device}")
    print(f"{'batch':>7} {'arm-steps/s':>13} {'compile s':>10} {'vs loop':>8}")
    for r in rows:
        print(f"{r['batch']:>7} {r['arm_steps_per_s']:>13,.0f} {r['compile_s']:>10.2f} {r['arm_steps_per_s'] / loop['arm_steps_per_s']:>7.0f}×")
    print(f"Python loop over arms of the single-arm step: {loop['arm_steps_per_s']:,.0f} arm-steps/s")
    print(f"one jitted posture_step from Python: median {latency['step_latency_us']:.0f} µs, p90 {latency['step_latency_p90_us']:.0f} µs")
    if args.figure:
        from . import plotting

        plotting.plot_throughput(
            args.figure, [r["batch"] for r in rows], [r["arm_steps_per_s"] for r in rows],
            loop_arm_steps_per_s=loop["arm_steps_per_s"],
            title=f"{scenario.name} on {device}: batched rollouts against a Python loop",
        )
    if args.json:
        last = rows[-1]
        print(json.dumps({
            "batch": last["batch"], "steps": last["steps"], "arm_steps_per_s": last["arm_steps_per_s"],
            "compile_s": last["compile_s"], **latency, "loop_arm_steps_per_s": loop["arm_steps_per_s"],
            "device": device, "rows": rows,
        }))
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    import json

    from . import compare, runner, suite
    from .control import METHODS

    known = suite.FAMILIES + suite.SPATIAL_FAMILIES
    families = tuple(args.family) if args.family else (suite.SPATIAL_FAMILIES if args.dimension == 3 else suite.FAMILIES)
    for f in families:
        if f not in known:
            raise config.ConfigError(f"--family: unknown family {f!r} (valid: {', '.join(known)})")
    seed = compare.SEED if args.seed is None else args.seed
    methods = tuple(args.method) if args.method else None
    for m in methods or ():
        if m not in METHODS:
            raise config.ConfigError(f"--method: unknown method {m!r} (valid: {', '.join(sorted(METHODS))})")
    if args.scenes < 1 or args.steps < 1 or args.links < 3:
        raise config.ConfigError("--scenes and --steps must be ≥ 1 and --links ≥ 3")
    rows, success = compare.compare(families, args.scenes, args.links, args.steps, methods, seed=seed,
                                    progress=_progress)
    table = compare.markdown(rows)
    out = Path(args.out) if args.out else Path("runs") / "compare"
    lost = compare.defeats(success) if "posture" in (methods or METHODS) else {}

    def write(folder: Path) -> None:
        (folder / "compare.md").write_text(table)
        (folder / "compare.json").write_text(json.dumps({"rows": rows, "posture_defeated": lost}, indent=1) + "\n")
        if args.no_figures:
            return
        from . import plotting

        plotting.plot_compare(folder / "compare.png", rows,
                              title=f"{args.scenes} held-out scenes per family, {args.links} links, "
                                    f"{args.steps} steps: success and clearance by method")
        for family, case in lost.items():  # one scene where the paper's method loses, both runs drawn
            if case is None:
                continue
            index, winner = case
            scenario = suite.make_scene(family, seed + index, num_links=args.links, steps=args.steps)
            for method in ("posture", winner):
                result = runner.simulate(scenario.with_controller(method=method))
                m = result.metrics
                verdict = "collision-free" if m["collision_free"] else f"contact at step {m['first_contact_step']}"
                a = result.arrays
                title = f"{scenario.name}, {method}: {verdict}, max tracking error {m['max_tracking_error']:.1e}"
                figure = folder / f"defeat_{family}_{method}.png"
                if scenario.dimension == 3:
                    from . import plotting3d

                    plotting3d.plot_snapshots(figure, a["joints"], a["obstacles"], a["active"], a["target"], title=title)
                else:
                    plotting.plot_snapshots(figure, a["joints"], a["obstacles"], a["active"], a["target"],
                                            link_radius=m["link_radius"] or None, title=title)

    runner.write_atomically(out, write)
    print(table, end="")
    for family, case in lost.items():
        if case is not None:
            print(f"{family}: the paper's method fails on {family}-{args.links}-{seed + case[0]}, where {case[1]} succeeds")
    print(f"wrote {out}/")
    return 0


def jax_device() -> str:
    import jax

    d = jax.devices()
    return f"{len(d)}× {d[0].device_kind}" if len(d) > 1 else d[0].device_kind


def _synchronous_cpu_dispatch() -> None:
    """Run CPU computations synchronously: one on-line control step then costs ~30 µs instead
    of ~100 µs of asynchronous dispatch, and batched throughput is unchanged. JAX reads this only
    before its CPU client exists, so it is set first thing (in-process callers that already ran
    JAX keep their setting)."""
    import jax

    jax.config.update("jax_cpu_enable_async_dispatch", False)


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

    sw = sub.add_parser("sweep", help="a d_s × Δω grid (and more) over one scenario, batched")
    sw.add_argument("config", help="scenario TOML")
    sw.add_argument("--safe-distance", required=True, metavar="START:STOP:NUM", help="d_s values")
    sw.add_argument("--rotation-step", required=True, metavar="START:STOP:NUM", help="Δω values [deg]")
    sw.add_argument("--param", action="append", default=[], metavar="NAME=START:STOP:NUM",
                    help="sweep a further controller key too (repeatable), e.g. null_space_gain=0.5:1:3")
    sw.add_argument("--chunk", type=int, help="cells per compiled call (default: all)")
    sw.add_argument("--out", help="output folder (default: runs/<scenario name>_sweep)")
    sw.add_argument("--no-figures", action="store_true", help="write only sweep.npz and sweep.json")
    sw.set_defaults(func=_cmd_sweep)

    be = sub.add_parser("bench", help="arm-steps per second by batch size, compile time, step latency")
    be.add_argument("config", nargs="?", help="scenario TOML (default: the built-in Fig. 5 scene)")
    be.add_argument("--batch", type=int, help="one batch size (default: 1, 64, 1024, 4096, 16384)")
    be.add_argument("--steps", type=int, default=100, help="steps per timed rollout (default 100)")
    be.add_argument("--figure", help="also draw throughput against batch size into this PNG")
    be.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    be.set_defaults(func=_cmd_bench)

    tu = sub.add_parser("tune", help="tune the controller's gains by gradient descent through episodes (optax)")
    tu.add_argument("config", help="scenario TOML: its arm, and the scene trained on without --family")
    tu.add_argument("--family", help="train on suite scenes of this family instead (75/25 train/test split)")
    tu.add_argument("--scenes", type=int, default=8, help="suite scenes with --family, train and test (default 8)")
    tu.add_argument("--iterations", type=int, default=20, help="optimiser steps (default 20)")
    tu.add_argument("--learning-rate", type=float, default=0.05, help="learning rate (default 0.05)")
    tu.add_argument("--optimizer", default="adam", help="an optax optimiser by name (default adam)")
    tu.add_argument("--train-steps", type=int, help="cut training episodes to this many steps (default: whole)")
    tu.add_argument("--seed", type=int, default=0, help="first suite seed (default 0)")
    tu.add_argument("--out", help="output folder (default: runs/<scenario name>_tune)")
    tu.set_defaults(func=_cmd_tune)

    co = sub.add_parser("compare", help="every null-space method on the random scene suite, batched")
    co.add_argument("--family", action="append",
                    help="clutter, corridor, crossing, or the 3-D clutter3d, corridor3d, crossing3d "
                         "(repeatable; default: every family of --dimension)")
    co.add_argument("--dimension", type=int, choices=(2, 3), default=2,
                    help="without --family: the planar families (2, default) or the 3-D ones (3)")
    co.add_argument("--scenes", type=int, default=100, help="scenes per family (default 100)")
    co.add_argument("--links", type=int, default=10, help="links per arm (default 10)")
    co.add_argument("--steps", type=int, default=400, help="control steps per scene (default 400)")
    co.add_argument("--method", action="append", help="a method (repeatable; default: every method)")
    co.add_argument("--seed", type=int, default=None, help="first scene seed (default: the held-out range, 100000)")
    co.add_argument("--out", help="output folder (default: runs/compare)")
    co.add_argument("--no-figures", action="store_true", help="write only compare.md and compare.json")
    co.set_defaults(func=_cmd_compare)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _synchronous_cpu_dispatch()
    try:
        compiling.use_default_emitters()  # a bad JAXPOSTURE_XLA_EMITTERS is refused before any work
    except ValueError as error:
        print(f"jaxposture: error: {error}", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except config.ConfigError as error:
        print(f"jaxposture: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the output folder cannot be written: say so in one line
        print(f"jaxposture: error: cannot write output: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
