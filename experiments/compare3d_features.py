"""Where compare's 3-D posture program spends its time, by polyhedron feature (docs/performance.md#compare-in-3-d).

    python experiments/compare3d_features.py [--family clutter3d] [--scenes 128] [--steps 100] [--rounds 1]

Builds compare's own program for `posture` (every scene leaf batched, the scenes sharded over a
CPU device per core) on one family's scenes (10 links, 8 polyhedra padded as compare pads them),
then runs it with every polyhedron cut to the first of one kind of feature: its edges, its faces
(normals and points together), its vertices or its edge directions. The kernel is branchless, so
its cost follows the padded counts, not the values; the cut scenes' trajectories mean nothing.
The cuts do not isolate one kind of candidate each: one face also shortens the clip; one vertex
shortens only each edge direction's separating axis (a dot with every vertex), since each edge is
one segment pair (spatial/contact.py) and the vertices have no candidates of their own. Each
variant runs in a fresh process with JAX's compilation cache off, so each compiles cold, the
variants alternated over the rounds.
Prints the wall seconds of one lower and compile, and µs per arm-step: the best of three runs
after a warm-up call.
"""

import argparse
import json
import os
import time

from _common import run_child

VARIANTS = ("all", "one edge", "one face", "one vertex", "one direction")


def child(family: str, scenes: int, steps: int, variant: str) -> dict:
    import jax

    from jaxposture import scenarios
    from jaxposture.batch import compiled_rollout, cpu_device_per_core, place_evenly
    from jaxposture.compare import SEED
    from jaxposture.core import compiling
    from jaxposture.core.pytree import replace
    from jaxposture.scenarios import families

    jax.config.update("jax_cpu_enable_async_dispatch", False)  # as the command line sets JAX up
    jax.config.update("jax_enable_compilation_cache", False)  # the compile is measured, as bench does
    cpu_device_per_core()
    compiling.vectorize_wide_kernels()

    family_scenes = families.make_family(family, scenes, seed=SEED, num_links=10, steps=steps)
    stacked = scenarios.stack_scenes(family_scenes)
    params = scenarios.build_params(family_scenes[0].with_controller(method="posture"))
    first = lambda x: x[:, :, :1]  # noqa: E731  (scenes, polyhedra, features, ...)
    fields = {
        "all": (),
        "one edge": ("edges",),
        "one face": ("normals", "face_points"),
        "one vertex": ("vertices",),
        "one direction": ("edge_directions",),
    }[variant]
    polyhedra = stacked.obstacles.polyhedra
    polyhedra = replace(polyhedra, **{name: first(getattr(polyhedra, name)) for name in fields})
    stacked = replace(stacked, obstacles=replace(stacked.obstacles, polyhedra=polyhedra))
    stacked = place_evenly(stacked, 0)
    program = compiled_rollout("posture", True, 0, None)  # as compare.run_method
    start = time.perf_counter()
    compiled = program.lower(stacked, params).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(stacked, params))
    runs = []
    for _ in range(3):
        start = time.perf_counter()
        jax.block_until_ready(compiled(stacked, params))
        runs.append(time.perf_counter() - start)
    counts = {name: int(getattr(polyhedra, name).shape[2]) for name in ("vertices", "edges", "normals")}
    counts["directions"] = int(polyhedra.edge_directions.shape[2])
    return {"compile_s": compile_s, "us_per_arm_step": min(runs) / (scenes * steps) * 1e6, **counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", default="clutter3d", choices=("clutter3d", "corridor3d", "crossing3d"))
    parser.add_argument("--scenes", type=int, default=128)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--child", choices=VARIANTS, help=argparse.SUPPRESS)
    options = parser.parse_args()
    if options.child:
        print(json.dumps(child(options.family, options.scenes, options.steps, options.child)))
        return
    cpus = len(os.sched_getaffinity(0))
    print(f"{options.family}, {options.scenes} scenes, {options.steps} steps, posture, float32, {cpus} CPUs")
    print(f"{'polyhedra':14s} {'V':>3s} {'E':>3s} {'F':>3s} {'D':>3s} {'compile s':>10s} {'µs/arm-step':>12s}")
    for _ in range(options.rounds):
        for variant in VARIANTS:
            argv = ["--family", options.family, "--scenes", str(options.scenes), "--steps", str(options.steps)]
            r = run_child(__file__, [*argv, "--child", variant])
            print(
                f"{variant:14s} {r['vertices']:3d} {r['edges']:3d} {r['normals']:3d} {r['directions']:3d}"
                f" {r['compile_s']:10.1f} {r['us_per_arm_step']:12.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
