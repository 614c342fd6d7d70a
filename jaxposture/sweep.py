"""Parameter sweeps: a grid of controller values over one scene, as one batched program."""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from . import methods, scenarios
from .batch import batch_rollout, grid
from .scenarios import ConfigError, Scenario

# Names a sweep may vary: controller keys as written in scenario files (degrees where the file
# has degrees), mapped to ControllerParams fields and a unit conversion. A method's own traced
# settings (sweepable_names) are swept too, in their own units.
SWEEPABLE: dict[str, tuple[str, Callable[[float], float]]] = {
    "safe_distance": ("safe_distance", float),
    "rotation_step_deg": ("rotation_step", math.radians),
    "null_space_gain": ("null_space_gain", float),
    "tracking_gain": ("tracking_gain", float),
    "damping": ("damping", float),
    "singular_threshold": ("singular_threshold", float),
    "max_joint_step_deg": ("max_joint_step", math.radians),
}


def parse_range(text: str, name: str) -> np.ndarray:
    """ "START:STOP:NUM" (inclusive, like numpy.linspace) or a single value → (NUM,) values."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return np.asarray([float(parts[0])])
        if len(parts) == 3:
            start, stop, num = float(parts[0]), float(parts[1]), int(parts[2])
            if num < 1:
                raise ValueError
            return np.linspace(start, stop, num)
    except ValueError:
        pass
    raise ConfigError(
        f"--{name.replace('_', '-')}: expected START:STOP:NUM (e.g. 0.2:1.0:9) or one number, got {text!r}"
    )


def sweepable_names(method: str) -> tuple[str, ...]:
    """The names :func:`run_sweep` takes for ``method``: :data:`SWEEPABLE` and its traced settings."""
    return tuple(SWEEPABLE) + methods.get(method).traced_setting_names()


def run_sweep(
    scenario: Scenario,
    axes: dict[str, np.ndarray],
    chunk_size: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Every combination of ``axes`` (names from :func:`sweepable_names`, file units) on the scenario.

    Returns a dict of arrays, each shaped like the grid (len(axis 0), len(axis 1), …):
    ``collision_free``, ``min_clearance``, ``max_tracking_error``, ``first_contact_step``,
    plus ``axes`` (name → values) and ``tracking_ok`` (max tracking error ≤ 1e-3 of the arm).
    """
    valid = sweepable_names(scenario.controller["method"])
    for name, values in axes.items():
        if name not in valid:
            raise ConfigError(f"sweep: cannot sweep {name!r} (valid: {', '.join(valid)})")
        for value in (np.min(values), np.max(values)):
            scenario.with_controller(**{name: float(value)})  # validated as a file's value would be
    scene = scenarios.build_scene(scenario)
    params = scenarios.build_params(scenario)
    field = lambda k: SWEEPABLE[k] if k in SWEEPABLE else (k, float)  # noqa: E731
    batched = grid(params, **{field(k)[0]: [field(k)[1](v) for v in vals] for k, vals in axes.items()})
    summary, _ = batch_rollout(scene, batched, method=scenario.method_name, chunk_size=chunk_size, progress=progress)
    shape = tuple(len(v) for v in axes.values())
    first = summary.first_contact_step.reshape(shape)
    error = summary.max_tracking_error.reshape(shape)
    return {
        "axes": {k: np.asarray(v, float) for k, v in axes.items()},
        "collision_free": first < 0,
        "min_clearance": summary.min_clearance.reshape(shape),
        "max_tracking_error": error,
        "tracking_ok": error <= 1e-3 * scenario.reach,
        "first_contact_step": first,
    }
