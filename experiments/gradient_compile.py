"""How long the gradient programs take to compile (the first wait of anyone who tunes gains).

    python experiments/gradient_compile.py

Compiles, without running, on the Fig. 5 scene cut to 50 steps (float64): the tuning loss and its
gradient (`tune.loss_and_grad`, forward mode, and the same by reverse mode, jax.value_and_grad of
`tune.loss`, for the ratio), the forward rollout of each method, and the gradient of a
rollout's minimum clearance; prints process CPU seconds (trace, lowering and XLA's compile, each
and in all), wall seconds and the arithmetic operations before and after XLA's optimisation for
each, and the CPU time of one tuning loss + gradient on 8 suite scenes, both ways. To compare two
versions of the code, run this at each (`git checkout <commit>`) on an otherwise idle machine; the
operation counts do not move from run to run as the times do.
"""

import time

import jax
import jax.numpy as jnp
from _common import ROOT, timed

from jaxposture import batch, config, methods, tune
from jaxposture.core import compiling
from jaxposture.rollout import rollout

jax.config.update("jax_enable_x64", True)
scenario = config.load(ROOT / "configs" / "fig5_static.toml")
scene = tune.truncate(batch.stack([config.build_scene(scenario, jnp.float64)]), 50)
params = config.build_params(scenario, jnp.float64)
one = jax.tree.map(lambda x: x[0], scene)


jax.jit(lambda x: x + 1)(1.0)  # JAX's backend started before the first timing


reverse = compiling.jit(jax.value_and_grad(tune.loss), static_argnames=("weights", "method"))
timed("tuning loss and gradient (posture)", tune.loss_and_grad, tune.to_raw(params), scene, params, jnp.asarray(0.7))
timed("the same, reverse mode", reverse, tune.to_raw(params), scene, params, jnp.asarray(0.7))
for method in ("posture", "potential-field", "maciejewski-klein", "velocity-damper"):
    own = methods.default_params(method, jnp.float64)  # each method with its own defaults and settings
    timed(f"rollout, {method}", jax.jit(lambda s, p, m=method: rollout(s, p, method=m)), one, own)
clearance = jax.grad(lambda p, s: rollout(s, p, method="pseudoinverse")[0].min_clearance)
timed("gradient of the min clearance", jax.jit(clearance), params, one)

# The same tuning gradient in 3-D: spatial_static (9 links, 4 boxes), 50 steps.
spatial = config.load(ROOT / "configs" / "spatial_static.toml")
scene3d = tune.truncate(batch.stack([config.build_scene(spatial, jnp.float64)]), 50)
params3d = config.build_params(spatial, jnp.float64)
args3d = (tune.to_raw(params3d), scene3d, params3d, params3d.safe_distance)
timed("3-D tuning loss and gradient", tune.loss_and_grad, *args3d)

# The geometry alone: every link of an 11-link arm against 8 polygons of 6 vertices.
from jaxposture.planar import geometry

H = jnp.asarray(jax.random.normal(jax.random.PRNGKey(0), (12, 2)))
V = jnp.asarray(jax.random.normal(jax.random.PRNGKey(1), (8, 6, 2)))
for name in ("signed_distance", "turning_terms"):
    fn = getattr(geometry, name)

    def total(H, V, fn=fn):
        out = jax.vmap(jax.vmap(fn, in_axes=(None, None, 0)), in_axes=(0, 0, None))(H[:-1], H[1:], V)
        return sum(jnp.sum(o) for o in (out if isinstance(out, tuple) else (out,)))

    timed(f"geometry.{name}, values", jax.jit(total), H, V)
    timed(f"geometry.{name}, gradient", jax.jit(jax.grad(total, argnums=(0, 1))), H, V)

# And what the derivatives cost when run: one tuning loss + gradient on 8 suite scenes x 100 steps.
from jaxposture.scenarios import families as suite

batch8 = tune.truncate(
    suite.stack_scenes(suite.make_family("clutter", 8, seed=0, num_links=11, steps=200), jnp.float64), 100
)
for name, fn in (("run: tuning loss + gradient, 8 x 100", tune.loss_and_grad), ("the same, reverse mode", reverse)):
    run = fn.lower(tune.to_raw(params), batch8, params, jnp.asarray(0.7)).compile()
    jax.block_until_ready(run(tune.to_raw(params), batch8, params, jnp.asarray(0.7)))
    best = float("inf")
    for _ in range(5):
        cpu = time.process_time()
        jax.block_until_ready(run(tune.to_raw(params), batch8, params, jnp.asarray(0.7)))
        best = min(best, time.process_time() - cpu)
    print(f"{name:36s} {best:7.3f} s CPU (best of 5)")
