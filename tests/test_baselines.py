"""The baselines share the paper's signature: they batch, jit and differentiate alike."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shapes import quadrilaterals

import jaxposture as jp
from jaxposture import batch, config
from jaxposture.scenarios import families as suite

_run = jax.jit(jp.rollout, static_argnames=("method", "keep_trajectory"))


def _triangles(scenario):
    """Each polygon cut to a triangle of three of its vertices (inside it, so the scene stays
    valid): V = 3, and each rollout program compiles ~10 % faster than at V = 4."""
    polygons = []
    for p in quadrilaterals(scenario).obstacles:
        v = p.vertices
        keep = sorted({int(np.argmin(v[:, 0])), int(np.argmax(v[:, 0])), int(np.argmin(v[:, 1]))})
        keep = keep if len(keep) == 3 else [0, 1, 2]
        polygons.append(config.Polygon(v[keep], p.velocity))
    return dataclasses.replace(scenario, obstacles=tuple(polygons))


@pytest.mark.parametrize("method", ["potential-field", "maciejewski-klein"])
def test_baseline_avoids_where_the_pseudoinverse_hits_and_batches(method):
    scenarios = [_triangles(s) for s in suite.make_family("clutter", 4, num_links=7, steps=120)]
    stacked = suite.stack_scenes(scenarios, jnp.float64)
    params = config.build_params(scenarios[0], jnp.float64)
    summary, _ = batch.batch_rollout(stacked, params, scene_axes=0, params_axes=None, method=method)
    plain, _ = batch.batch_rollout(stacked, params, scene_axes=0, params_axes=None, method="pseudoinverse")
    assert np.all(np.isfinite(summary.min_clearance))
    assert np.mean(summary.min_clearance) > np.mean(plain.min_clearance)  # it does push away
    one = jax.tree.map(lambda x: x[0], stacked)
    # The single run keeps only the summary, as the batch does (a smaller program to compile).
    single, _ = _run(one, params, method=method, keep_trajectory=False)
    np.testing.assert_allclose(summary.min_clearance[0], single.min_clearance, atol=1e-9)


@pytest.mark.parametrize("method", ["potential-field", "maciejewski-klein"])
def test_baseline_gradients_are_finite_at_contact(method):
    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.8, 1.6, 1.4, 1.2]), base=jnp.zeros(2), radius=jnp.asarray(0.0))
    theta = jnp.radians(jnp.array([60.0, -30.0, -20.0, -10.0, 0.0]))
    H = jp.joint_positions(arm, theta)
    corner = (H[3] + H[4]) / 2
    poly = corner[None, :] + jnp.array([[-0.3, 0.0], [0.3, 0.0], [0.3, 0.5], [-0.3, 0.5]])
    params = jp.controller_params(jnp.float64)
    fn = jp.METHODS[method]
    g = jax.jit(jax.grad(lambda th: jnp.sum(fn(arm, th, poly[None], jnp.array([True]), jnp.zeros(2), params) ** 2)))(
        theta
    )
    assert np.all(np.isfinite(g))
    assert method in jp.METHODS
