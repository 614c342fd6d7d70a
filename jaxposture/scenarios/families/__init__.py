"""Seeded families of random scenes, planar and spatial, for measuring controllers.

``clutter``, ``corridor`` and ``crossing`` are planar (:mod:`.planar`); ``clutter3d``,
``corridor3d`` and ``crossing3d`` spatial (:mod:`.spatial`). A family's scenes, made by one
:func:`make_family` call, stack into one batch (:func:`stack_scenes`).
"""

from __future__ import annotations

from ...batch import stack
from ...scene import Scene
from ...spatial.obstacles import hull_sizes
from .. import build_scene
from ..schema import Scenario, default_dtype
from . import planar, spatial

FAMILIES = planar.FAMILIES
SPATIAL_FAMILIES = spatial.FAMILIES
ALL_FAMILIES = FAMILIES + SPATIAL_FAMILIES


def make_scene(family: str, seed: int, num_links: int = 10, num_obstacles: int = 8, reach: float = 20.0,
               steps: int = 400, safe_distance: float = 0.7) -> Scenario:
    """One valid random scene of ``family`` (any of :data:`ALL_FAMILIES`), reproducible from ``seed``."""
    if family in SPATIAL_FAMILIES:
        return spatial.make_scene(family, seed, num_links, num_obstacles, reach, steps, safe_distance)
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} (valid: {', '.join(ALL_FAMILIES)})")
    return planar.make_scene(family, seed, num_links, num_obstacles, reach, steps, safe_distance)


def make_family(family: str, count: int, seed: int = 0, **kwargs) -> list[Scenario]:
    """``count`` scenes of one family with seeds seed … seed+count-1."""
    return [make_scene(family, seed + i, **kwargs) for i in range(count)]


def stack_scenes(scenarios: list[Scenario], dtype=None) -> Scene:
    """One batched :class:`~jaxposture.scene.Scene` (leading axis = scene) of equal padded shape."""
    sizes = {(s.lengths.size, s.steps, s.dimension) for s in scenarios}
    if len(sizes) != 1:
        raise ValueError(f"scenes must share the number of links, steps and dimension to batch, got {sorted(sizes)}")
    dtype = dtype or default_dtype()
    P = max(len(s.obstacles) for s in scenarios)
    if scenarios[0].dimension == 3:
        counts = hull_sizes([o.hull for s in scenarios for o in s.obstacles])
        return stack([build_scene(s, dtype, num_polygons=P, sizes=counts) for s in scenarios])
    V = max(max((len(p.vertices) for p in s.obstacles), default=3) for s in scenarios)
    return stack([build_scene(s, dtype, num_vertices=V, num_polygons=P) for s in scenarios])
