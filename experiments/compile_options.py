"""XLA:CPU's default (MLIR) fusion emitters against its elemental ones, on the package's programs.

    python experiments/compile_options.py [--rounds 2]

The reason for ``jaxposture/core/compiling.py``. Each program is compiled with both settings, the
settings interleaved, ``--rounds`` times each (per-program ``compiler_options``, so both run in
this one process), then run alternately; prints the process CPU seconds of XLA's compile (the
best round), the median wall time of a run, and their ratios elemental / default.
"""

import argparse
import dataclasses
import time

import jax
import numpy as np
from _common import ROOT

from jaxposture import batch, bench, config, tune
from jaxposture.rollout import rollout
from jaxposture.scenarios import families as suite

SETTINGS = {"default": {"xla_cpu_use_fusion_emitters": True}, "elemental": {"xla_cpu_use_fusion_emitters": False}}


def programs():
    """(name, function, args, runs) for each program: what the CLI, batch, tune and users compile."""
    out = []
    for name in ("fig5_static", "fig6_dynamic", "spatial_static"):
        scenario = config.load(ROOT / "configs" / f"{name}.toml")
        scene, params = config.build_scene(scenario), config.build_params(scenario)
        out.append((f"{name}: rollout", lambda s, p: rollout(s, p), (scene, params), 40))
        clearance = jax.grad(lambda p, s: rollout(s, p, keep_trajectory=False)[0].min_clearance)
        out.append((f"{name}: gradient of min clearance", clearance, (params, scene), 10))
    scenario = config.load(ROOT / "configs" / "fig6_dynamic.toml")
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    damper = lambda s, p: rollout(s, p, method="velocity-damper", keep_trajectory=False)[0]  # noqa: E731
    out.append(("fig6_dynamic: velocity-damper rollout", damper, (scene, params), 30))
    scenario = config.load(ROOT / "configs" / "fig5_static.toml")
    scene, params = config.build_scene(scenario), config.build_params(scenario)
    short = dataclasses.replace(scene, targets=scene.targets[:101])
    for size in (64, 1024, 4096):
        thetas = bench.batched_scene(short, size).theta0
        many = jax.vmap(lambda th: rollout(dataclasses.replace(short, theta0=th), params, keep_trajectory=False)[0])
        out.append((f"fig5_static: {size} arms x 100 steps", many, (thetas,), 20 if size < 4096 else 8))
    family = suite.stack_scenes(suite.make_family("clutter", 64, num_links=10, steps=200))
    family_params = config.build_params(scenario)
    for method in ("posture", "velocity-damper"):
        many = jax.vmap(lambda s, m=method: rollout(s, family_params, method=m, keep_trajectory=False)[0])
        out.append((f"64 clutter scenes x 200 steps, {method}", many, (family,), 10))
    scenes = tune.truncate(batch.stack([config.build_scene(scenario)]), 50)
    loss = jax.value_and_grad(lambda raw: tune.loss(raw, scenes, params, params.safe_distance))
    out.append(("fig5_static: tuning loss + gradient, 50 steps", loss, (tune.to_raw(params),), 20))
    return out


def compile_timed(fn, args, options, round_):
    """(executable, process CPU seconds of XLA's compile)."""

    def program(*a):
        return fn(*a)

    program.__name__ = f"round_{round_}"  # another module name: JAX would reuse the last executable
    lowered = jax.jit(program, compiler_options=options).lower(*args)
    start = time.process_time()
    compiled = lowered.compile()
    return compiled, time.process_time() - start


def run_times(executables, args, runs):
    """Median wall seconds of each executable, their runs interleaved (the machine drifts)."""
    times = {name: [] for name in executables}
    for compiled in executables.values():
        jax.block_until_ready(compiled(*args))
    for _ in range(runs):
        for name, compiled in executables.items():
            start = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            times[name].append(time.perf_counter() - start)
    return {name: float(np.median(t)) for name, t in times.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    print(f"{'program (float32)':46s} {'compile s CPU':>19s} {'ratio':>6s} {'run ms':>19s} {'ratio':>6s}")
    print(f"{'':46s} {'default':>9s} {'element.':>9s} {'':6s} {'default':>9s} {'element.':>9s}")
    totals = {name: 0.0 for name in SETTINGS}
    for name, fn, fn_args, runs in programs():
        compile_s = {setting: np.inf for setting in SETTINGS}
        for round_ in range(args.rounds):
            executables = {}
            for setting, options in SETTINGS.items():
                executables[setting], seconds = compile_timed(fn, fn_args, options, round_)
                compile_s[setting] = min(compile_s[setting], seconds)
        run_ms = {s: 1e3 * t for s, t in run_times(executables, fn_args, runs).items()}
        for s in SETTINGS:
            totals[s] += compile_s[s]
        print(
            f"{name:46s} {compile_s['default']:9.2f} {compile_s['elemental']:9.2f} "
            f"{compile_s['elemental'] / compile_s['default']:6.2f} {run_ms['default']:9.2f} "
            f"{run_ms['elemental']:9.2f} {run_ms['elemental'] / run_ms['default']:6.2f}",
            flush=True,
        )
    print(
        f"{'all of them':46s} {totals['default']:9.2f} {totals['elemental']:9.2f} "
        f"{totals['elemental'] / totals['default']:6.2f}"
    )


if __name__ == "__main__":
    main()
