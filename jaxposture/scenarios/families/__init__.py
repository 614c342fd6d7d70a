"""Seeded families of random scenes, planar and spatial, for measuring controllers.

``clutter``, ``corridor`` and ``crossing`` are planar (:mod:`.planar`); ``clutter3d``,
``corridor3d`` and ``crossing3d`` spatial (:mod:`.spatial`). A family's scenes, made by one
:func:`make_family` call, stack into one batch (:func:`jaxposture.scenarios.stack_scenes`).
"""

from __future__ import annotations

from .. import stack_scenes
from ..schema import Scenario
from . import planar, spatial

FAMILIES = planar.FAMILIES
SPATIAL_FAMILIES = spatial.FAMILIES
ALL_FAMILIES = FAMILIES + SPATIAL_FAMILIES


def make_scene(
    family: str,
    seed: int,
    num_links: int = 10,
    num_obstacles: int = 8,
    reach: float = 20.0,
    steps: int = 400,
    safe_distance: float = 0.7,
) -> Scenario:
    """One valid random scene of ``family`` (any of :data:`ALL_FAMILIES`), reproducible from ``seed``."""
    kind = spatial if dimension_of(family) == 3 else planar
    return kind.make_scene(family, seed, num_links, num_obstacles, reach, steps, safe_distance)


def make_family(family: str, count: int, seed: int = 0, **kwargs) -> list[Scenario]:
    """``count`` scenes of one family with seeds seed … seed+count-1 (the 3-D ones made as one batch)."""
    if dimension_of(family) == 3:
        return spatial.make_scenes(family, range(seed, seed + count), **kwargs)
    return [make_scene(family, seed + i, **kwargs) for i in range(count)]


def families(dimension: int) -> tuple[str, ...]:
    """The families of arms of ``dimension`` (2 or 3)."""
    return {2: FAMILIES, 3: SPATIAL_FAMILIES}[dimension]


def dimension_of(family: str) -> int:
    """2 for a planar family, 3 for a spatial one."""
    if family not in ALL_FAMILIES:
        raise ValueError(f"unknown family {family!r} (valid: {', '.join(ALL_FAMILIES)})")
    return 3 if family in SPATIAL_FAMILIES else 2


__all__ = [
    "FAMILIES",
    "SPATIAL_FAMILIES",
    "ALL_FAMILIES",
    "make_scene",
    "make_family",
    "families",
    "dimension_of",
    "stack_scenes",
]
