"""Scenario files (TOML) → validated NumPy data → pytrees, planar or spatial.

:func:`load` reads and validates a file (a refusal is one :class:`ConfigError` line naming the
key), :func:`build_scene` and :func:`build_params` turn a :class:`Scenario` into the pytrees a
rollout takes. The planar/spatial choice is made here, once, from ``[arm] dimension``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..batch import stack
from ..scene import Scene
from . import planar, spatial
from .planar import Polygon, pad_polygons
from .schema import (
    MAX_MAGNITUDE,
    MAX_STEPS,
    SCHEMA,
    TOP_LEVEL,
    ConfigError,
    Scenario,
    build_params,
    check_controller,
    check_dimension,
    check_tables,
    controller_defaults,
    default_dtype,
    polyline_targets,
)
from .spatial import SpatialObstacle, SpatialScenario

_KINDS: dict[int, ModuleType] = {2: planar, 3: spatial}


def _kind(scenario: Scenario) -> ModuleType:
    return _KINDS[scenario.dimension]


def parse(data: dict, name: str = "") -> Scenario:
    """Validate a scenario given as the dict a TOML file loads into."""
    with np.errstate(all="ignore"):  # overflow is refused below, not warned about on stderr
        check_tables(data)
        return _KINDS[check_dimension(data["arm"])].parse(data, name)


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises :class:`ConfigError` on any problem."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot be read ({error.__class__.__name__}: {error})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML ({error})") from None
    return parse(data, name=path.stem)


def build_scene(
    scenario: Scenario, dtype=None, num_vertices: int | None = None, num_polygons: int | None = None, **sizes
) -> Scene:
    """The scenario as a :class:`~jaxposture.scene.Scene` pytree, obstacles padded to (at least)
    ``num_vertices`` vertices and ``num_polygons`` slots (a spatial scene also takes ``sizes``)."""
    return _kind(scenario).build_scene(scenario, dtype, num_vertices, num_polygons, **sizes)


def stack_scenes(scenarios: list[Scenario], dtype=None) -> Scene:
    """One batched :class:`~jaxposture.scene.Scene` (leading axis = scene) of equal padded shape."""
    sizes = {(s.lengths.size, s.steps, s.dimension) for s in scenarios}
    if len(sizes) != 1:
        raise ValueError(f"scenes must share the number of links, steps and dimension to batch, got {sorted(sizes)}")
    padding = _kind(scenarios[0]).padding(scenarios)
    return stack([build_scene(s, dtype or default_dtype(), **padding) for s in scenarios])


def to_toml(scenario: Scenario) -> str:
    """A scenario file that loads back to ``scenario``."""
    return _kind(scenario).to_toml(scenario)


__all__ = [
    "MAX_MAGNITUDE",
    "MAX_STEPS",
    "SCHEMA",
    "TOP_LEVEL",
    "ConfigError",
    "Polygon",
    "Scenario",
    "SpatialObstacle",
    "SpatialScenario",
    "build_params",
    "build_scene",
    "check_controller",
    "controller_defaults",
    "default_dtype",
    "load",
    "pad_polygons",
    "parse",
    "polyline_targets",
    "stack_scenes",
    "to_toml",
]
