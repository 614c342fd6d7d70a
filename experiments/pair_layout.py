"""The 3-D clearance's kernel under vmap, batch-major against pairs-major (docs/performance.md#pairs-major-under-vmap).

    python experiments/pair_layout.py [--batch 1024] [--rounds 3]

Prints process CPU ns per link–polyhedron pair (float32, one CPU device, spatial_static's 9 links
and 4 polyhedra, the smallest pair distance of each arm, as the clearance takes it before its
mask and the link radius):
* batch-major: ``jax.vmap`` of the pairs' ``vmap`` (``core.pairs.every_pair``), as the clearance
  ran before, so the kernel's values lie (batch, pairs);
* pairs-major: ``jax.vmap`` of ``core.pairs.reduce_pairs``, as the clearance runs now: (pairs, batch).
Both must give the same values (asserted); timed alternately, ten calls per round, the median of all.
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import ROOT

from jaxposture import arms, scenarios
from jaxposture.core import compiling
from jaxposture.core.pairs import every_pair, flat_pairs, reduce_pairs
from jaxposture.spatial import contact
from jaxposture.spatial.geometry import signed_distance_given_rows

parser = argparse.ArgumentParser()
parser.add_argument("--batch", type=int, default=1024)
parser.add_argument("--rounds", type=int, default=3)
args = parser.parse_args()

scene = scenarios.build_scene(scenarios.load(ROOT / "configs" / "spatial_static.toml"))
polyhedra = scene.obstacles.at(jnp.zeros((), jnp.float32))
rows = jax.vmap(contact.rows)(polyhedra)
noise = np.random.default_rng(0).normal(scale=1e-2, size=(args.batch, *scene.theta0.shape))
theta = jnp.asarray(np.asarray(scene.theta0)[None] + noise, jnp.float32)
H = jax.vmap(lambda th: arms.joint_positions(scene.arm, th))(theta)  # (B, n + 1, 3)
pairs = args.batch * (H.shape[1] - 1) * rows.vertices.shape[0]


def batch_major(h, polyhedra, rows):
    d = every_pair(lambda p0, p1, o: signed_distance_given_rows(p0, p1, *o), h[:-1], h[1:], (polyhedra, rows))
    return jnp.min(d)


def _term(_, pair):  # module-level: reduce_pairs caches on it
    return signed_distance_given_rows(pair[0], pair[1], *pair[2])


def _closest(d):
    return jnp.min(d, axis=0)


def pairs_major(h, polyhedra, rows):
    return reduce_pairs(_term, _closest, None, flat_pairs(h[:-1], h[1:], (polyhedra, rows)))


programs = {name: compiling.jit(jax.vmap(f, in_axes=(0, None, None))) for name, f in
            (("batch-major", batch_major), ("pairs-major", pairs_major))}  # fmt: skip
values = [np.asarray(f(H, polyhedra, rows)) for f in programs.values()]
print(f"spatial_static, batch {args.batch}, {pairs // args.batch} pairs per arm, float32, one CPU device")
assert np.max(np.abs(values[0] - values[1])) <= 1e-6, "the two layouts disagree"
times = {name: [] for name in programs}
for _ in range(args.rounds):
    for name, f in programs.items():
        for _ in range(10):
            cpu = time.process_time()
            jax.block_until_ready(f(H, polyhedra, rows))
            times[name].append(time.process_time() - cpu)
median = {name: float(np.median(t)) for name, t in times.items()}
for name, seconds in median.items():
    print(f"{name:12s} {seconds / pairs * 1e9:8.1f} ns/pair (CPU)")
print(f"batch-major / pairs-major: {median['batch-major'] / median['pairs-major']:.1f}")
