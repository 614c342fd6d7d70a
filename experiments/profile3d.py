"""The 3-D path against the planar one, measured in one process (docs/performance.md#the-3-d-path).

    python experiments/profile3d.py [--batch 1024] [--rounds 3]

Prints, float32, this machine:
* CPU time per segment–polyhedron pair of the clearance and the posture escape kernel, the
  unrolled kernel (jaxposture.spatial.contact) against the array form it replaced
  (geometry._signed_distance_arrays, geometry.escape_terms), over a batch of arms of spatial_static
  (the per-polyhedron rows made per pair here, as the clearance does; the posture loop makes them once);
* the unrolled kernel's size: jaxpr operations of contact.contact for a box, per edge and per vertex;
* batched rollout throughput of spatial_static and of the planar Fig. 5 scene at the same batch,
  timed alternately (best of each round), and their ratio;
* compile time (process CPU and wall seconds) and median latency of one jitted 3-D posture_step.
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import ROOT

from jaxposture import arms, bench, scenarios
from jaxposture.batch import compiled_rollout, cpu_device_per_core, place_evenly
from jaxposture.core import compiling
from jaxposture.spatial import contact
from jaxposture.spatial import geometry as g3
from jaxposture.spatial.posture import _fast_pair, _pair
from jaxposture.step import posture_step

jax.config.update("jax_cpu_enable_async_dispatch", False)
cpu_device_per_core()  # as the command line: a CPU device per core, the batch sharded over them
compiling.vectorize_wide_kernels()  # and the wide kernels vectorised
parser = argparse.ArgumentParser()
parser.add_argument("--batch", type=int, default=1024)
parser.add_argument("--rounds", type=int, default=3)
args = parser.parse_args()

spatial = scenarios.load(ROOT / "configs" / "spatial_static.toml")
planar = scenarios.load(ROOT / "configs" / "fig5_static.toml")
scene = scenarios.build_scene(spatial)
params = scenarios.build_params(spatial)
obstacles = scene.obstacles.at(jnp.zeros((), scene.dt.dtype))
rng = np.random.default_rng(0)
theta = jnp.asarray(np.asarray(scene.theta0)[None] + rng.normal(scale=1e-2, size=(args.batch, *scene.theta0.shape)))
theta = theta.astype(jnp.float32)
H = jax.vmap(lambda th: arms.joint_positions(scene.arm, th))(theta)
pairs = args.batch * (H.shape[1] - 1) * obstacles.vertices.shape[0]


def per_pair_ns(pair):
    """CPU ns per pair of ``pair(p0, p1, polyhedron) -> outputs`` over every link and polyhedron."""
    each = jax.vmap(jax.vmap(pair, in_axes=(None, None, 0)), in_axes=(0, 0, None))
    f = compiling.jit(jax.vmap(lambda h: each(h[:-1], h[1:], obstacles)))
    jax.block_until_ready(f(H))
    best = np.inf
    for _ in range(10):
        cpu = time.process_time()
        jax.block_until_ready(f(H))
        best = min(best, time.process_time() - cpu)
    return best / pairs * 1e9


z = jnp.array([0.0, 0.0, 1.0], jnp.float32)
step, d_s = params.rotation_step, params.safe_distance


def escape(fast):
    def pair(p0, p1, poly):
        rest = (True, scene.arm.radius, d_s, step, None)
        # The angles alone, as the posture code consumes them: a second output (d) would be a
        # second consumer, into which XLA copies the whole kernel.
        if fast:
            return _fast_pair(p1, p1 - p0, z, poly, contact.rows(poly), *rest)[0]
        return _pair(g3.escape_terms, p1, p1 - p0, z, poly, *rest)[0]

    return pair


device = f"{len(jax.devices())}× {jax.devices()[0].device_kind}"
print(f"spatial_static, batch {args.batch}, {pairs // args.batch} pairs per arm, float32; {device}")
print(f"{'kernel':34s} {'ns/pair (CPU)':>14}")
for name, fn in (
    ("clearance, array form", g3._signed_distance_arrays),
    ("clearance, unrolled", g3.signed_distance),
    ("escape angles, array form", escape(False)),
    ("escape angles, unrolled", escape(True)),
):
    print(f"{name:34s} {per_pair_ns(fn):14.1f}", flush=True)


def kernel_operations(vertices, edges):
    """jaxpr operations of one contact.contact on rows of these sizes (6 faces, 3 directions: a box's)."""
    ones = lambda *shape: jnp.ones(shape, jnp.float32)  # noqa: E731
    rows = contact.Rows(
        vertices=ones(vertices, 3), starts=ones(edges, 3), edges=ones(edges, 3), edge_inv_sq=ones(edges),
        normals=ones(6, 3), offsets=ones(6), directions=ones(3, 3), scale=ones(),
    )  # fmt: skip
    ends = jnp.zeros(6, jnp.float32)  # traced, so that the segment's own arithmetic is counted too
    kernel = lambda x, r: contact.contact((x[0], x[1], x[2]), (x[3], x[4], x[5]), r)  # noqa: E731
    return len(jax.make_jaxpr(kernel)(ends, rows).jaxpr.eqns)


box = kernel_operations(8, 12)
per_edge, per_vertex = (kernel_operations(8, 24) - box) / 12, (kernel_operations(16, 12) - box) / 8
print(f"kernel's jaxpr operations: {box} for a box, {per_edge:.0f} per edge, {per_vertex:.0f} per vertex")

programs = {}
for name, scenario in (("spatial_static", spatial), ("fig5_static", planar)):
    s = bench.batched_scene(scenarios.build_scene(scenario), args.batch)
    s = place_evenly(s, bench._SCENE_AXES)  # over the devices, as bench
    p = scenarios.build_params(scenario)
    start = time.perf_counter()
    compiled = compiled_rollout("posture", False, bench._SCENE_AXES, None).lower(s, p).compile()
    programs[name] = (compiled, s, p, time.perf_counter() - start, scenario.steps)
best = {name: np.inf for name in programs}
for _ in range(args.rounds):  # alternately: a shared machine drifts
    for name, (compiled, s, p, _, steps) in programs.items():
        best[name] = min(best[name], bench._time(lambda c=compiled, s=s, p=p: c(s, p), 2) / (args.batch * steps))
print(f"\n{'rollout (posture)':20s} {'arm-steps/s':>12} {'compile s':>10}")
for name, (_, _, _, compile_s, _) in programs.items():
    print(f"{name:20s} {1 / best[name]:12,.0f} {compile_s:10.2f}")
print(f"3-D / planar throughput: {best['fig5_static'] / best['spatial_static']:.2f}")

step_fn = compiling.jit(posture_step, static_argnames="method")
cpu, wall = time.process_time(), time.perf_counter()
targets = scene.targets
step_fn.lower(scene.arm, obstacles, scene.obstacles.active, scene.theta0, targets[0], targets[1], params).compile()
print(f"3-D posture_step compile: {time.process_time() - cpu:.2f} s CPU, {time.perf_counter() - wall:.2f} s wall")
latency = bench.step_latency(spatial, calls=1000)
median, p90 = latency["step_latency_us"], latency["step_latency_p90_us"]
print(f"one jitted 3-D posture_step: median {median:.0f} µs, p90 {p90:.0f} µs")
