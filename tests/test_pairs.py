"""core.pairs.every_pair, and the 3-D clearance built on it, against plain Python loops over the pairs."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxposture.core.pairs import every_pair
from jaxposture.spatial import obstacles as spatial_obstacles
from jaxposture.spatial.geometry import pad_polyhedra, prepare_polyhedron, signed_distance, translate_polyhedron
from jaxposture.spatial.kinematics import SpatialArm, joint_positions


def test_every_pair_is_a_loop_over_links_and_obstacles():
    rng = np.random.default_rng(0)
    starts, ends = jnp.asarray(rng.normal(size=(4, 3))), jnp.asarray(rng.normal(size=(4, 3)))
    obstacles = {"centre": jnp.asarray(rng.normal(size=(3, 3))), "scale": jnp.asarray(rng.uniform(1, 2, size=3))}

    def distance(p0, p1, o):  # depends on both ends and on every leaf, so a misplaced pair shows
        return o["scale"] * jnp.sum((p0 - o["centre"]) ** 2) + jnp.sum(p1 * o["centre"])

    got = every_pair(distance, starts, ends, obstacles)
    assert got.shape == (4, 3)
    for i in range(4):
        for j in range(3):
            one = jax.tree.map(lambda x, j=j: x[j], obstacles)
            np.testing.assert_allclose(got[i, j], distance(starts[i], ends[i], one), rtol=1e-12)


def test_the_3d_clearance_is_the_smallest_pair_distance_of_a_loop():
    corners = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    boxes = [prepare_polyhedron(np.asarray(c) + h * corners) for c, h in (((2.0, 0.5, 1.0), 0.4), ((0, 2.0, 0), 0.3))]
    wedge = prepare_polyhedron(np.array([[1, -1, 0], [2, -1, 0], [1, -2, 0], [1, -1, 1.0]]))  # fewer features: padded
    polyhedra = pad_polyhedra([*boxes, wedge])
    arm = SpatialArm(lengths=jnp.asarray([1.0, 0.9, 0.8, 0.7]), base=jnp.zeros(3), radius=jnp.asarray(0.05))
    theta = jnp.asarray([[0.3, 0.2], [0.4, -0.3], [-0.5, 0.6], [0.2, 0.1]])  # 4 links, 3 polyhedra
    H = joint_positions(arm, theta)
    each = [jax.tree.map(lambda x, j=j: x[j], polyhedra) for j in range(3)]
    pairs = np.array([[float(signed_distance(H[i], H[i + 1], o)) for o in each] for i in range(4)])
    closest = int(np.argmin(pairs.min(axis=0)))
    got = []
    for active in (np.ones(3, bool), np.arange(3) != closest):
        got.append(float(spatial_obstacles.clearance(arm, theta, polyhedra, jnp.asarray(active))))
        np.testing.assert_allclose(got[-1], pairs[:, active].min() - 0.05, atol=1e-12)
    assert got[1] > got[0] + 1e-3  # the mask took the closest obstacle away


def test_the_3d_clearance_has_the_loops_derivatives_in_the_angles_and_the_obstacles_place():
    # The clearance makes the polyhedra's rows once and its derivative rule takes the polyhedra's
    # tangents (the rows' are left out): both must give what the per-pair signed_distance gives.
    corners = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    boxes = [prepare_polyhedron(np.asarray(c) + 0.4 * corners) for c in ((1.6, 0.6, 1.0), (0.2, 1.5, 0.4))]
    polyhedra = pad_polyhedra(boxes)
    arm = SpatialArm(lengths=jnp.asarray([1.0, 0.9, 0.8]), base=jnp.zeros(3), radius=jnp.asarray(0.05))
    theta = jnp.asarray([[0.3, 0.2], [0.4, -0.3], [-0.5, 0.6]])
    active = jnp.array([True, True])

    def ours(theta, offset):
        return spatial_obstacles.clearance(arm, theta, translate_polyhedron(polyhedra, offset), active)

    def loop(theta, offset):
        moved = translate_polyhedron(polyhedra, offset)
        H = joint_positions(arm, theta)
        each = [jax.tree.map(lambda x, j=j: x[j], moved) for j in range(2)]
        pairs = [signed_distance(H[i], H[i + 1], o) for i in range(3) for o in each]
        return jnp.min(jnp.stack(pairs)) - 0.05

    offset = jnp.asarray([[0.1, -0.2, 0.05], [0.0, 0.1, -0.1]])
    got, want = jax.grad(ours, argnums=(0, 1))(theta, offset), jax.grad(loop, argnums=(0, 1))(theta, offset)
    assert float(jnp.max(jnp.abs(want[1]))) > 0.1  # the closest pair moves with its obstacle
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-12)
