"""The scenario file's schema, its validation rules, and the validated :class:`Scenario`.

Everything a user can get wrong is checked here and in :mod:`.planar` / :mod:`.spatial`, on the
host, in NumPy, before anything is traced; a refusal is a :class:`ConfigError` whose message is
one line naming the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from typing import Any, ClassVar

import jax.numpy as jnp
import numpy as np

from .. import methods
from ..core.params import DEFAULTS, ControllerParams

# Every key a scenario file may hold, with its default (None: required). A method's own settings
# (:attr:`jaxposture.methods.Method.settings`) are further [controller] keys, valid with that method.
SCHEMA: dict[str, dict[str, Any]] = {
    "arm": {
        "dimension": 2,
        "lengths": None,
        "base": [0.0, 0.0],
        "initial_angles_deg": None,
        "link_radius": 0.0,
        "joint_limits_deg": None,
    },
    "controller": {
        "method": "posture",
        "safe_distance": DEFAULTS["safe_distance"],
        "rotation_step_deg": math.degrees(DEFAULTS["rotation_step"]),
        "null_space_gain": DEFAULTS["null_space_gain"],
        "tracking_gain": DEFAULTS["tracking_gain"],
        "damping": DEFAULTS["damping"],
        "singular_threshold": DEFAULTS["singular_threshold"],
        "max_joint_step_deg": math.degrees(DEFAULTS["max_joint_step"]),
        "safety": "none",
    },
    "path": {"waypoints": None, "steps": 800},
    "simulation": {"dt": 0.01},
    "obstacles": {"vertices": None, "velocity": [0.0, 0.0]},
}
TOP_LEVEL = {"name": "", "description": ""}

MAX_MAGNITUDE = 1e15  # beyond this, float32 squares of distances overflow
MAX_STEPS = 10_000_000


class ConfigError(ValueError):
    """A scenario that cannot be run; the message is one line naming the offending key."""

    def __init__(self, message: str):
        # One line whatever a key or path holds: line breaks (and other unprintables) escaped.
        super().__init__("".join(c if c.isprintable() else repr(c)[1:-1] for c in str(message)))


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated planar scenario, in NumPy (float64). 3-D: :class:`.spatial.SpatialScenario`."""

    dimension: ClassVar[int] = 2

    name: str
    lengths: np.ndarray  # (n,)
    base: np.ndarray  # (2,)
    initial_angles: np.ndarray  # (n,) [rad]
    link_radius: float
    controller: dict[str, Any]  # the [controller] table, resolved, in file units (degrees)
    waypoints: np.ndarray  # (W, 2)
    steps: int
    dt: float
    obstacles: tuple  # planar: Polygon entries; spatial: SpatialObstacle entries
    joint_limits: np.ndarray | None = None  # (n, 2) [rad], or None
    controller_given: frozenset = frozenset()  # the [controller] keys set in the file or by overrides

    @property
    def method_name(self) -> str:
        """The method the scenario runs: controller.method, behind its safety filter if any."""
        return methods.with_safety(self.controller["method"], self.controller["safety"])

    @property
    def reach(self) -> float:
        return float(np.sum(self.lengths))

    def targets(self) -> np.ndarray:
        """(steps+1, d) target[k] at arc length k/steps along the waypoint polyline."""
        return polyline_targets(self.waypoints, self.steps)

    def with_controller(self, **changes: Any) -> "Scenario":
        """A copy with [controller] values changed, validated like the file's. Keys never set
        take the defaults of the (possibly new) method; settings of a method left behind are dropped."""
        changes = {k: v for k, v in changes.items() if v is not None}
        given = set(self.controller_given)
        if changes.get("method", self.controller["method"]) != self.controller["method"]:
            given -= set(methods.get(self.controller["method"]).setting_names())
        table = {**{k: self.controller[k] for k in given}, **changes}
        return dataclasses.replace(
            self, controller=check_controller(table, self.dimension), controller_given=frozenset(table)
        )


def polyline_targets(waypoints: np.ndarray, steps: int) -> np.ndarray:
    """(steps+1, 2) points at equal arc-length spacing along a polyline of (W, 2) waypoints."""
    waypoints = np.asarray(waypoints, float)
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] == 0:
        return np.repeat(waypoints[:1], steps + 1, axis=0)
    s = np.linspace(0.0, cum[-1], steps + 1)
    return np.stack([np.interp(s, cum, waypoints[:, d]) for d in range(waypoints.shape[1])], axis=1)


def did_you_mean(key: str, valid) -> str:
    match = difflib.get_close_matches(key, list(valid), n=1)
    return f" (did you mean '{match[0]}'?)" if match else f" (valid: {', '.join(sorted(valid))})"


def check_keys(table: dict, valid: dict, where: str) -> None:
    for key in table:
        if key not in valid:
            raise ConfigError(f"{where}{key}: unknown key{did_you_mean(str(key), valid)}")


def number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        raise ConfigError(f"{key}: must be finite, got an integer too large for a float") from None
    if not finite:
        raise ConfigError(f"{key}: must be finite, got {value!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise ConfigError(f"{key}: {value!r} is too large (at most {MAX_MAGNITUDE:g} in magnitude; runs are float32)")
    return float(value)


def array(value: Any, key: str, shape: tuple) -> np.ndarray:
    """A nested list of numbers of the given shape (None: any length on that axis)."""

    def walk(v, depth, name):
        if depth == len(shape):
            return number(v, name)
        if not isinstance(v, list):
            raise ConfigError(f"{name}: expected a list, got {type(v).__name__} {v!r}")
        if shape[depth] is not None and len(v) != shape[depth]:
            raise ConfigError(f"{name}: expected {shape[depth]} values, got {len(v)}")
        return [walk(x, depth + 1, f"{name}[{i}]") for i, x in enumerate(v)]

    return np.asarray(walk(value, 0, key), dtype=float)


def positive(x: float, key: str, allow_zero: bool = False) -> float:
    if x < 0 or (x == 0 and not allow_zero):
        raise ConfigError(f"{key}: must be {'non-negative' if allow_zero else 'positive'}, got {x:g}")
    return x


def check_tables(data: Any) -> None:
    """Top-level keys known, [arm] and [path] present, every table a table."""
    if not isinstance(data, dict):
        raise ConfigError("scenario: expected a table")
    valid_top = {**{k: None for k in SCHEMA}, **TOP_LEVEL}
    check_keys(data, valid_top, "")
    for table in ("arm", "path"):
        if table not in data:
            raise ConfigError(f"{table}: missing table [{table}]")
    for table in ("arm", "controller", "path", "simulation"):
        if table in data and not isinstance(data[table], dict):
            raise ConfigError(f"{table}: expected a table [{table}], got {type(data[table]).__name__}")


def check_dimension(arm: dict) -> int:
    value = arm.get("dimension", 2)
    if isinstance(value, bool) or value not in (2, 3):
        raise ConfigError(f"arm.dimension: must be 2 (planar) or 3 (spatial), got {value!r}")
    return int(value)


def check_lengths(arm: dict, kind: str) -> np.ndarray:
    """arm.lengths: (n,) positive, n >= 3, with a finite sum (``kind``: "planar" / "spatial")."""
    for key in ("lengths", "initial_angles_deg"):
        if key not in arm:
            raise ConfigError(f"arm.{key}: missing (required)")
    lengths = array(arm["lengths"], "arm.lengths", (None,))
    if lengths.size < 3:
        raise ConfigError(f"arm.lengths: a redundant {kind} arm needs at least 3 links, got {lengths.size}")
    for i, l in enumerate(lengths):
        positive(l, f"arm.lengths[{i}]")
    if not np.isfinite(np.sum(lengths)):
        raise ConfigError("arm.lengths: the total length is too large for a float")
    return lengths


def check_waypoints(path: dict, point: str) -> tuple[np.ndarray, int]:
    """(W, d) path.waypoints and path.steps; ``point`` names a point ("[x, y]")."""
    check_keys(path, SCHEMA["path"], "path.")
    if "waypoints" not in path:
        raise ConfigError("path.waypoints: missing (required)")
    if not isinstance(path["waypoints"], list) or not path["waypoints"]:
        raise ConfigError(f"path.waypoints: expected a non-empty list of {point} points")
    waypoints = array(path["waypoints"], "path.waypoints", (None, point.count(",") + 1))
    steps = path.get("steps", SCHEMA["path"]["steps"])
    if isinstance(steps, bool) or not isinstance(steps, int):
        raise ConfigError(f"path.steps: expected a whole number, got {steps!r}")
    if not 1 <= steps <= MAX_STEPS:
        raise ConfigError(f"path.steps: must be between 1 and {MAX_STEPS:,}, got {steps}")
    return waypoints, steps


def check_dt(data: dict) -> float:
    """simulation.dt: positive seconds per control step."""
    simulation = data.get("simulation", {})
    check_keys(simulation, SCHEMA["simulation"], "simulation.")
    return positive(number(simulation.get("dt", 0.01), "simulation.dt"), "simulation.dt")


def obstacle_entries(data: dict):
    """(key, entry) of each [[obstacles]] table, its keys checked and its vertices present."""
    entries = data.get("obstacles", [])
    if not isinstance(entries, list):
        raise ConfigError("obstacles: expected an array of tables [[obstacles]]")
    for j, entry in enumerate(entries):
        key = f"obstacles[{j}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{key}: expected a table")
        check_keys(entry, SCHEMA["obstacles"], f"{key}.")
        if "vertices" not in entry:
            raise ConfigError(f"{key}.vertices: missing (required)")
        yield key, entry


def check_reach(waypoints: np.ndarray, base: np.ndarray, reach: float) -> None:
    """Every waypoint within the arm's reach of its base."""
    for i, w in enumerate(waypoints):
        dist = float(np.linalg.norm(w - base))
        if dist > reach:
            raise ConfigError(
                f"path.waypoints[{i}]: {w.tolist()} is {dist:.4g} from the base, beyond the arm's reach {reach:.4g}"
            )


def check_start(waypoints: np.ndarray, tip: np.ndarray, reach: float) -> None:
    """The first waypoint at the initial end-effector ``tip``, within 1e-3 of the arm's length."""
    gap = float(np.linalg.norm(waypoints[0] - tip))
    if not gap <= 1e-3 * reach:  # (also refuses a NaN gap)
        where = ", ".join(f"{x:.6g}" for x in tip)
        raise ConfigError(
            f"path.waypoints[0]: {waypoints[0].tolist()} is {gap:.4g} from the initial end-effector at "
            f"[{where}] (allowed: 1e-3 of the arm's length, {1e-3 * reach:.4g})"
        )


def check_title(data: dict, name: str) -> str:
    """The scenario's name (default ``name``, the file's stem); the description must be a string."""
    title = data.get("name", name)
    if not isinstance(title, str):
        raise ConfigError(f"name: expected a string, got {title!r}")
    if not isinstance(data.get("description", ""), str):
        raise ConfigError(f"description: expected a string, got {data['description']!r}")
    return title


def controller_defaults(method: str) -> dict[str, Any]:
    """The [controller] table's defaults for ``method``, in file units (degrees), its own settings included."""
    d = methods.defaults_for(method)
    m = methods.get(method)
    own = {} if m.settings is None else {name: getattr(m.settings, name) for name in m.setting_names()}
    return {
        "method": method,
        "safe_distance": d["safe_distance"],
        "rotation_step_deg": math.degrees(d["rotation_step"]),
        "null_space_gain": d["null_space_gain"],
        "tracking_gain": d["tracking_gain"],
        "damping": d["damping"],
        "singular_threshold": d["singular_threshold"],
        "max_joint_step_deg": math.degrees(d["max_joint_step"]),
        "safety": "none",
        **own,
    }


def check_controller(table: dict, dimension: int = 2) -> dict:
    """The [controller] table resolved: the method's defaults filled in, every value checked."""
    method = table.get("method", SCHEMA["controller"]["method"])
    valid = methods.names(dimension)
    if not isinstance(method, str) or method not in valid:
        raise ConfigError(
            f"controller.method: unknown method {method!r} for a {dimension}-D arm (valid: {', '.join(valid)})"
        )
    m = methods.get(method)
    check_keys(table, {**SCHEMA["controller"], **dict.fromkeys(m.setting_names())}, "controller.")
    out = {**controller_defaults(method), **table}
    if out["safety"] not in methods.SAFETY:
        raise ConfigError(f"controller.safety: unknown filter {out['safety']!r} (valid: {', '.join(methods.SAFETY)})")
    for key in SCHEMA["controller"]:
        if key not in ("method", "safety"):
            out[key] = number(out[key], f"controller.{key}")
    positive(out["safe_distance"], "controller.safe_distance")
    positive(out["rotation_step_deg"], "controller.rotation_step_deg")
    positive(out["null_space_gain"], "controller.null_space_gain", allow_zero=True)
    if not 0 < out["tracking_gain"] <= 2:
        raise ConfigError(
            f"controller.tracking_gain: must be in (0, 2] for a stable loop, got {out['tracking_gain']:g}"
        )
    positive(out["damping"], "controller.damping", allow_zero=True)
    positive(out["singular_threshold"], "controller.singular_threshold")
    positive(out["max_joint_step_deg"], "controller.max_joint_step_deg")
    traced = set(m.traced_setting_names())
    for name in m.setting_names():
        key = f"controller.{name}"
        if name not in traced:  # a count (static: a new value compiles anew)
            value = out[name]
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{key}: expected a whole number ≥ 1, got {value!r}")
            continue
        value = out[name] = number(out[name], key)
        low, high = m.bounds.get(name, (0.0, math.inf))
        if not low < value < high:
            raise ConfigError(f"{key}: must be in ({low:g}, {high:g}), got {value:g}")
    return out


def default_dtype():
    """float32, the fast path; pass dtype=jnp.float64 (with jax_enable_x64) for checks."""
    return jnp.float32


def build_params(scenario: Scenario, dtype=None) -> ControllerParams:
    """The scenario's [controller] table as traced :class:`ControllerParams` (degrees → rad)."""
    c = scenario.controller
    m = methods.get(c["method"])
    return methods.default_params(
        c["method"],
        dtype=dtype or default_dtype(),
        safe_distance=c["safe_distance"],
        rotation_step=math.radians(c["rotation_step_deg"]),
        null_space_gain=c["null_space_gain"],
        tracking_gain=c["tracking_gain"],
        damping=c["damping"],
        singular_threshold=c["singular_threshold"],
        max_joint_step=math.radians(c["max_joint_step_deg"]),
        **{name: c[name] for name in m.setting_names()},
    )
