"""Where the on-line step's latency goes: one jitted posture_step called from Python, planar and 3-D.

    python experiments/step_latency.py [--calls 1000] [--rounds 2]

For fig5_static and spatial_static, float32, set up as the command line sets JAX up (synchronous
dispatch, a CPU device per core, the wide kernels vectorised), each in a fresh process, the
processes alternated over the rounds: once free to run on every core, once pinned to one core
(``os.sched_setaffinity`` before JAX starts, as ``taskset -c 0`` would). Prints, in µs: the median
and 90th percentile of one dispatched ``posture_step`` (as ``jaxposture bench`` times it); a
trivial program taking the same arguments, none pruned (the dispatch alone); and the step run 100
times in one program (``lax.fori_loop``), per step, median of calls // 20 calls.
docs/performance.md#the-on-line-step reads it.
"""

import argparse
import json
import os
import time

from _common import ROOT, run_child

SCENES = ("fig5_static", "spatial_static")


def child(scene_name: str, calls: int) -> dict:
    """The three timings for one scene in this process (JAX starts here)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxposture import bench, scenarios
    from jaxposture.batch import cpu_device_per_core
    from jaxposture.core import compiling
    from jaxposture.step import posture_step

    jax.config.update("jax_cpu_enable_async_dispatch", False)  # as the command line sets JAX up
    cpu_device_per_core()
    compiling.vectorize_wide_kernels()

    scenario = scenarios.load(ROOT / "configs" / f"{scene_name}.toml")
    scene, params = scenarios.build_scene(scenario), scenarios.build_params(scenario)
    args = (scene.arm, scene.obstacles.at(jnp.zeros((), scene.dt.dtype)), scene.obstacles.active)
    target, following = scene.targets[0], scene.targets[1]

    def median_us(fn, repeats, per=1):
        jax.block_until_ready(fn(*args, scene.theta0, target, following, params))
        times = np.empty(repeats)
        for i in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(fn(*args, scene.theta0, target, following, params))
            times[i] = time.perf_counter() - start
        return float(np.median(times) * 1e6 / per)

    def hundred(arm, obstacles, active, theta, a, b, p):
        return jax.lax.fori_loop(0, 100, lambda _, th: posture_step(arm, obstacles, active, th, a, b, p)[0], theta)

    latency = bench.step_latency(scenario, calls)
    return {
        "step": latency["step_latency_us"],
        "step_p90": latency["step_latency_p90_us"],
        "dispatch": median_us(compiling.jit(lambda *xs: xs[3] + xs[4][0], keep_unused=True), calls),
        "in_program": median_us(compiling.jit(hundred), max(calls // 20, 20), per=100),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--child", nargs=2, metavar=("SCENE", "CORES"), help=argparse.SUPPRESS)
    options = parser.parse_args()
    if options.child:
        scene_name, cores = options.child
        if cores == "one":
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        print(json.dumps(child(scene_name, options.calls)))
        return
    cpus, inner = len(os.sched_getaffinity(0)), max(options.calls // 20, 20)
    print(f"{cpus} CPUs; µs, medians of {options.calls} calls (in-program: per step of 100, {inner} calls)")
    print(f"{'scene':16s} {'cores':6s} {'step':>8s} {'p90':>8s} {'dispatch':>9s} {'in-program':>11s}")
    for _ in range(options.rounds):
        for scene_name in SCENES:
            for cores in ("all", "one"):
                r = run_child(__file__, ["--calls", str(options.calls), "--child", scene_name, cores])
                print(
                    f"{scene_name:16s} {cores:6s} {r['step']:8.0f} {r['step_p90']:8.0f} {r['dispatch']:9.0f}"
                    f" {r['in_program']:11.1f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
