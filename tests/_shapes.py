"""Scene helpers shared by tests (not a test module)."""

import dataclasses

import jax.numpy as jnp
import numpy as np

import jaxposture as jp
from jaxposture import config


def quadrilaterals(scenario):
    """Each polygon cut to the hull of its extreme vertices in x and y: inside the original, so
    the scene stays valid, and it pads to V = 4 (gradient programs of the unrolled geometry
    compile several times faster at V = 4 than at 8)."""
    polygons = []
    for p in scenario.obstacles:
        v = p.vertices
        keep = sorted(
            {int(np.argmin(v[:, 0])), int(np.argmax(v[:, 0])), int(np.argmin(v[:, 1])), int(np.argmax(v[:, 1]))}
        )
        polygons.append(config.Polygon(v[keep], p.velocity) if len(v) > 4 and len(keep) >= 3 else p)
    return dataclasses.replace(scenario, obstacles=tuple(polygons))


def beside_link_3(gap):
    """A 5-link arm and a 0.6 × 0.6 rectangle to the right of link 3's middle, its near edge
    parallel to the link at ``gap`` from the link's axis (clearance gap - radius, radius 0.1), and
    a far, inactive padding slot: (arm, theta, vertices, active, the unit vector to the right)."""
    arm = jp.PlanarArm(lengths=jnp.array([2.0, 1.8, 1.6, 1.4, 1.2]), base=jnp.zeros(2), radius=jnp.asarray(0.1))
    theta = jnp.radians(jnp.array([60.0, -30.0, -20.0, -10.0, 0.0]))
    H = jp.joint_positions(arm, theta)
    along = (H[3] - H[2]) / jnp.linalg.norm(H[3] - H[2])
    right = jnp.array([along[1], -along[0]])
    corners = jnp.array([[-0.3, 0.0], [0.3, 0.0], [0.3, 0.6], [-0.3, 0.6]]) + jnp.array([[0.0, gap]])
    rectangle = (H[2] + H[3])[None, :] / 2 + corners[:, :1] * along[None, :] + corners[:, 1:] * right[None, :]
    return arm, theta, jnp.stack([rectangle, rectangle + 100.0]), jnp.array([True, False]), right
