"""``jaxposture bench``: arm-steps per second by batch size, compile time and step latency, as measured."""

from __future__ import annotations

import argparse
import json

from .. import bench
from .common import load_or_builtin
from .progress import Bar, add_quiet


def jax_device() -> str:
    """The devices JAX runs on, in words."""
    import jax

    d = jax.devices()
    return f"{len(d)}× {d[0].device_kind}" if len(d) > 1 else d[0].device_kind


def command(args: argparse.Namespace) -> int:
    scenario = load_or_builtin(args.config)
    batches = [args.batch] if args.batch else list(bench.DEFAULT_BATCHES)
    rows = []
    loop_arms = min(16, max(batches))
    with Bar(len(batches) + 3, "bench", "stage", args.quiet) as bar:  # each batch, latency, loop, memory
        for b in batches:
            bar.say(f"batch {b}: compiling and timing {args.steps} steps")
            rows.append(bench.throughput(scenario, b, args.steps))
            bar.update_to(len(rows))
        bar.say("on-line step latency")
        latency = bench.step_latency(scenario)
        bar.update_to(len(rows) + 1)
        bar.say(f"Python loop over {loop_arms} arms")
        loop = bench.python_loop(scenario, loop_arms, min(args.steps, 25))
        bar.update_to(len(rows) + 2)
        bar.say("memory per arm")
        memory = bench.memory_per_arm(scenario, max(batches), args.steps)
        bar.update_to(len(rows) + 3)
    device = jax_device()
    print(
        f"{scenario.name}: {scenario.lengths.size} links, {len(scenario.obstacles)} obstacles, float32, "
        f"clearance every step; {device}"
    )
    print(f"{'batch':>7} {'arm-steps/s':>13} {'compile s':>10} {'vs loop':>8}")
    for r in rows:
        print(
            f"{r['batch']:>7} {r['arm_steps_per_s']:>13,.0f} {r['compile_s']:>10.2f} "
            f"{r['arm_steps_per_s'] / loop['arm_steps_per_s']:>7.0f}×"
        )
    print(f"Python loop over arms of the single-arm step: {loop['arm_steps_per_s']:,.0f} arm-steps/s")
    print(
        f"one jitted posture_step from Python: median {latency['step_latency_us']:.0f} µs, "
        f"p90 {latency['step_latency_p90_us']:.0f} µs"
    )
    print(
        f"memory per arm at batch {max(batches)} (XLA's account of the program, {args.steps} steps): "
        f"{memory['bytes_per_arm'] / 1024:.1f} KiB, {memory['bytes_per_arm_with_trajectory'] / 1024:.1f} KiB "
        "with the trajectory"
    )
    if args.figure:
        from .. import plotting

        plotting.plot_throughput(
            args.figure,
            [r["batch"] for r in rows],
            [r["arm_steps_per_s"] for r in rows],
            loop_arm_steps_per_s=loop["arm_steps_per_s"],
            title=f"{scenario.name} on {device}: batched rollouts against a Python loop",
        )
    if args.json:
        last = rows[-1]
        print(
            json.dumps(
                {
                    "batch": last["batch"],
                    "steps": last["steps"],
                    "arm_steps_per_s": last["arm_steps_per_s"],
                    "compile_s": last["compile_s"],
                    **latency,
                    **memory,
                    "loop_arm_steps_per_s": loop["arm_steps_per_s"],
                    "device": device,
                    "rows": rows,
                }
            )
        )
    return 0


def add_parser(sub) -> None:
    be = sub.add_parser(
        "bench",
        help="arm-steps per second by batch size, compile time, step latency",
        description="Time batched rollouts of a scenario on this machine against a Python loop over arms, "
        "and one on-line control step; every figure is measured in this run.",
    )
    be.add_argument("config", nargs="?", help="scenario TOML (default: the built-in Fig. 5 scene)")
    be.add_argument("--batch", type=int, help="one batch size (default: 1, 64, 1024, 4096, 16384)")
    be.add_argument("--steps", type=int, default=100, help="steps per timed rollout (default 100)")
    be.add_argument("--figure", help="also draw throughput against batch size into this PNG")
    be.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    add_quiet(be)
    be.set_defaults(func=command)
