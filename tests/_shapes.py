"""Scene helpers shared by tests (not a test module)."""

import dataclasses

import numpy as np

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
