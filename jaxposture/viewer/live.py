"""The live viewer's state, without the browser: the on-line controller stepped one dt at a time.

:class:`Live` holds what the page shows and changes: the arm's angles, the step along the path,
the target (the path's, or one the user dragged), where each obstacle is, the controller's
parameters and method, and an optional second ("ghost") method stepped beside the first in the
same world. Every step is one call of :func:`live_step`, the package's
:func:`~jaxposture.step.posture_step` under ``jax.jit`` with the method static and everything
else traced: a slider or a dragged obstacle changes arrays, never the program.

Time follows :func:`jaxposture.rollout.rollout`: step k sees the obstacles at time k·dt and the
readouts of θ_{k+1} are measured against the obstacles at (k+1)·dt, so a live episode that
nobody touches is the rollout of the scene file, step for step.
"""

from __future__ import annotations

import collections
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import arms, methods, scenarios
from ..core import compiling
from ..core.numerics import safe_norm
from ..core.params import ControllerParams
from ..core.pytree import replace
from ..scenarios import ConfigError, Scenario
from ..step import posture_step

# The sliders: [controller] key (file units) → (label, low, high, step). Δω and the joint-step
# bound are in degrees, as in a scenario file.
SLIDERS: dict[str, tuple[str, float, float, float]] = {
    "safe_distance": ("d_s", 0.0, 3.0, 0.01),
    "rotation_step_deg": ("Δω [deg]", 0.0, 30.0, 0.5),
    "null_space_gain": ("null-space gain", 0.0, 3.0, 0.05),
    "tracking_gain": ("tracking gain", 0.0, 1.5, 0.05),
    "max_joint_step_deg": ("joint-step bound [deg]", 0.1, 10.0, 0.1),
}
_RADIANS = {"rotation_step_deg": "rotation_step", "max_joint_step_deg": "max_joint_step"}
REACH_MARGIN = 0.999  # a dragged target is kept this share of the reach from the base


class StepResult(NamedTuple):
    """One live step: θ_{k+1}, its joints, and its readouts (all arrays)."""

    theta: jax.Array  # (n,) or (n, 2) [rad]
    joints: jax.Array  # (n+1, d)
    clearance: jax.Array  # () against the obstacles after the step [length]; inf without obstacles
    tracking_error: jax.Array  # () ‖x_e - next_target‖ [length]
    z_norm: jax.Array  # () ‖z‖ of the step [rad/step]


def _placed(obstacles: Any, offset: jax.Array) -> Any:
    """The obstacles translated by (P, d) ``offset`` from their positions at time 0."""
    return replace(obstacles, velocity=offset).at(jnp.ones((), offset.dtype))


def _live_step(arm, obstacles, offset_now, offset_next, theta, target, next_target, params, method) -> StepResult:
    """One control step with the obstacles at ``offset_now``, measured at ``offset_next``."""
    theta_next, info = posture_step(
        arm, _placed(obstacles, offset_now), obstacles.active, theta, target, next_target, params, method
    )
    clearance = arms.clearance(arm, theta_next, _placed(obstacles, offset_next), obstacles.active)
    error = safe_norm(arms.end_effector(arm, theta_next) - next_target)
    joints = arms.joint_positions(arm, theta_next)
    return StepResult(theta_next, joints, clearance, error, safe_norm(info.z.reshape(-1)))


live_step = compiling.jit(_live_step, static_argnames=("method",))


@jax.jit
def _measure(arm, obstacles, offset, theta, target):
    clearance = arms.clearance(arm, theta, _placed(obstacles, offset), obstacles.active)
    return arms.joint_positions(arm, theta), clearance, safe_norm(arms.end_effector(arm, theta) - target)


class Arm:
    """One method's arm in the live world: its method, parameters, angles and last readouts."""

    def __init__(self, scenario: Scenario, method: str, dtype):
        self.name = method
        self.scenario = scenario.with_controller(method=method)
        self.method = methods.get(self.scenario.method_name)
        self.params: ControllerParams = scenarios.build_params(self.scenario, dtype)
        self.values = {key: float(self.scenario.controller[key]) for key in SLIDERS}
        self.theta = self.joints = None
        self.clearance = self.tracking_error = self.z_norm = math.nan

    def set_value(self, key: str, value: float) -> float:
        """Set a slider's [controller] value (file units), clamped to its range; returns it."""
        _, low, high, _ = SLIDERS[key]
        value = float(value)
        if not math.isfinite(value):
            return self.values[key]
        value = min(max(value, low), high)
        self.values[key] = value
        field = _RADIANS.get(key, key)
        internal = math.radians(value) if key in _RADIANS else value
        old = getattr(self.params, field)
        new = jax.device_put(np.full(np.shape(old), internal, old.dtype))  # same shape and dtype: no recompile
        self.params = replace(self.params, **{field: new})
        return value


class Live:
    """The live world of one scenario: the arm (and a ghost), the path, the obstacles, the clock.

    Args:
      scenario: a validated scenario (planar or spatial).
      method: the method to run (default: the file's controller.method).
      ghost: a second method stepped beside it, or None.
      history_s: seconds of clearance the plot keeps.
    """

    def __init__(self, scenario: Scenario, method: str | None = None, ghost: str | None = None, history_s: float = 5):
        self.scenario = scenario
        dimension = scenario.dimension
        for name, key in ((method, "--method"), (ghost, "--ghost")):
            if name is not None and name not in methods.names(dimension):
                raise ConfigError(
                    f"{key}: no method {name!r} for {dimension}-D arms (valid: {', '.join(methods.names(dimension))})"
                )
        self.scene = scenarios.build_scene(scenario)
        self.dtype = self.scene.theta0.dtype
        self.dt = float(scenario.dt)
        self.targets = np.asarray(self.scene.targets, np.float64)
        self.base = np.asarray(scenario.base, np.float64)
        self.reach = scenario.reach
        self.velocity = np.asarray(self.scene.obstacles.velocity, np.float64)  # (P, d), the file's
        self.active = np.asarray(self.scene.obstacles.active)
        # (P', d) at time 0, one per obstacle of the file (the scene may add padding slots)
        self.centroids = np.array([np.mean(o.vertices, axis=0) for o in scenario.obstacles]).reshape(-1, dimension)
        self.history = collections.deque(maxlen=max(2, int(round(history_s / self.dt))))
        self.arm = Arm(scenario, method or scenario.controller["method"], self.dtype)
        self.ghost: Arm | None = None
        self._ghost_name = ghost
        self.reset()

    # ------------------------------------------------------------------ the clock and stepping

    def reset(self) -> None:
        """Back to the file's start: θ0, step 0, the path's target, obstacles where the file puts them."""
        self.k = 0
        self.time = 0.0
        self.override: np.ndarray | None = None
        self.dragged: set[int] = set()
        self.anchor = np.zeros_like(self.velocity)  # offset of each obstacle at anchor_time
        self.anchor_time = np.zeros(len(self.velocity))
        self.drag_velocity = np.zeros_like(self.velocity)
        self._last_drag = {}
        self.history.clear()
        self._start(self.arm, self.scene.theta0)
        self.ghost = None
        if self._ghost_name is not None:
            self.ghost = Arm(self.scenario, self._ghost_name, self.dtype)
            self._start(self.ghost, self.scene.theta0)
        self.history.append((self.time, self.arm.clearance))

    def _start(self, arm: Arm, theta) -> None:
        arm.theta = jnp.asarray(theta, self.dtype)
        joints, clearance, error = _measure(
            self.scene.arm,
            self.scene.obstacles,
            self._offset_array(self.time),
            arm.theta,
            jnp.asarray(self.target, self.dtype),
        )
        arm.joints, arm.clearance, arm.tracking_error = np.asarray(joints), float(clearance), float(error)
        arm.z_norm = 0.0

    def offsets(self, time: float) -> np.ndarray:
        """(P, d) each obstacle's offset from its file position at ``time`` [s]: a dragged one stays
        where the drag holds it, the others move at the file's velocity from where they were dropped."""
        out = self.anchor + (time - self.anchor_time)[:, None] * self.velocity
        for j in self.dragged:
            out[j] = self.anchor[j]
        return out

    def _offset_array(self, time: float) -> jax.Array:
        return jnp.asarray(self.offsets(time), self.dtype)

    @property
    def path_done(self) -> bool:
        return self.k >= len(self.targets) - 1

    @property
    def target(self) -> np.ndarray:
        """(d,) where the end-effector is sent now: the dragged target, or the path's."""
        if self.override is not None:
            return self.override
        return self.targets[min(self.k, len(self.targets) - 1)]

    def _next_target(self) -> np.ndarray:
        if self.override is not None or self.path_done:
            return self.target
        return self.targets[self.k + 1]

    def step(self) -> None:
        """One control step of dt for the arm (and the ghost); the path advances unless a dragged
        target holds it, and stops at its end, where the arm holds the last target."""
        target, next_target = self.target, self._next_target()
        now, after = self._offset_array(self.time), self._offset_array(self.time + self.dt)
        for arm in (self.arm, self.ghost):
            if arm is not None:
                self._advance(arm, now, after, target, next_target)
        if self.override is None and not self.path_done:
            self.k += 1
        self.time += self.dt
        self.history.append((self.time, self.arm.clearance))

    def _call(self, arm: Arm, now, after, target, next_target) -> StepResult:
        return live_step(
            self.scene.arm,
            self.scene.obstacles,
            now,
            after,
            arm.theta,
            jnp.asarray(target, self.dtype),
            jnp.asarray(next_target, self.dtype),
            arm.params,
            method=arm.method,
        )

    def warm_up(self) -> None:
        """Compile the step for the arm's (and the ghost's) method now, without stepping."""
        now = self._offset_array(self.time)
        for arm in (self.arm, self.ghost):
            if arm is not None:
                jax.block_until_ready(self._call(arm, now, now, self.target, self.target))

    def _advance(self, arm: Arm, now, after, target, next_target) -> None:
        result = self._call(arm, now, after, target, next_target)
        theta = np.asarray(result.theta)
        if not np.all(np.isfinite(theta)):  # never expected; the arm then holds still rather than vanish
            return
        arm.theta = result.theta
        arm.joints = np.asarray(result.joints)
        arm.clearance, arm.tracking_error = float(result.clearance), float(result.tracking_error)
        arm.z_norm = float(result.z_norm)

    # ------------------------------------------------------------------ what the user changes

    def set_value(self, key: str, value: float) -> float:
        """A slider moved: the arm's [controller] value ``key`` (file units), from the next step."""
        return self.arm.set_value(key, value)

    def set_method(self, name: str) -> None:
        """Run ``name`` from the arm's angles now, with that method's values for the sliders."""
        if name not in methods.names(self.scenario.dimension):
            raise ConfigError(f"method: no method {name!r} for {self.scenario.dimension}-D arms")
        theta = self.arm.theta
        self.arm = Arm(self.scenario, name, self.dtype)
        self._start(self.arm, theta)

    def set_ghost(self, name: str | None) -> None:
        """Step ``name`` beside the arm, from the arm's angles now; None removes the ghost."""
        if name is not None and name not in methods.names(self.scenario.dimension):
            raise ConfigError(f"ghost: no method {name!r} for {self.scenario.dimension}-D arms")
        self._ghost_name = name
        self.ghost = None if name is None else Arm(self.scenario, name, self.dtype)
        if self.ghost is not None:
            self._start(self.ghost, self.arm.theta)

    def drag_target(self, point) -> np.ndarray:
        """The user moved the target to ``point``: it takes over from the path (which waits) until
        :meth:`follow_path`. A point out of reach is pulled onto the reach; returns the target."""
        point = np.asarray(point, np.float64)[: self.base.size]
        if not np.all(np.isfinite(point)):
            return self.target
        offset = point - self.base
        distance = float(np.linalg.norm(offset))
        limit = REACH_MARGIN * self.reach
        if distance > limit:
            point = self.base + offset * (limit / distance)
        self.override = point
        return point

    def follow_path(self) -> None:
        """Back to the path, from the step where it waited."""
        self.override = None

    def grab_obstacle(self, j: int) -> None:
        """The user took hold of obstacle ``j``: it stops moving on its own."""
        if 0 <= j < len(self.scenario.obstacles):
            self.anchor[j] = self.offsets(self.time)[j]
            self.dragged.add(j)
            self._last_drag[j] = (self.time, self.anchor[j].copy())
            self.drag_velocity[j] = 0.0

    def drag_obstacle(self, j: int, centre) -> None:
        """Obstacle ``j``'s centroid is at ``centre`` now; the controller sees it there from the next
        step. Its velocity is the drag's (the motion since the last drag event, over the time passed)."""
        if not 0 <= j < len(self.scenario.obstacles):
            return
        centre = np.asarray(centre, np.float64)[: self.base.size]
        if not np.all(np.isfinite(centre)):
            return
        if j not in self.dragged:
            self.grab_obstacle(j)
        offset = centre - self.centroids[j]
        then, before = self._last_drag[j]
        if self.time > then:
            self.drag_velocity[j] = (offset - before) / (self.time - then)
            self._last_drag[j] = (self.time, offset.copy())
        self.anchor[j] = offset

    def release_obstacle(self, j: int) -> None:
        """The user let go of obstacle ``j``: it moves on at the file's velocity from where it was dropped."""
        if j in self.dragged:
            self.dragged.discard(j)
            self.anchor_time[j] = self.time
            self.drag_velocity[j] = 0.0

    # ------------------------------------------------------------------ what the page shows

    def obstacle_centres(self) -> np.ndarray:
        """(P', d) centroid of each real obstacle now."""
        return self.centroids + self.offsets(self.time)[: len(self.centroids)]

    def obstacle_velocities(self) -> np.ndarray:
        """(P', d) each real obstacle's velocity now: the drag's while dragged, else the file's."""
        count = len(self.centroids)
        dragged = np.isin(np.arange(count), list(self.dragged))[:, None]
        return np.where(dragged, self.drag_velocity[:count], self.velocity[:count])

    def end_effector(self) -> np.ndarray:
        return np.asarray(self.arm.joints[-1], np.float64)

    def readout(self) -> dict[str, Any]:
        """The numbers the page shows, for the arm (and ``ghost_*`` for the ghost)."""
        out = {
            "time": self.time,
            "step": self.k,
            "path_steps": len(self.targets) - 1,
            "following_path": self.override is None,
            "method": self.arm.name,
            "clearance": self.arm.clearance,
            "safe_distance": self.arm.values["safe_distance"],
            "tracking_error": self.arm.tracking_error,
            "z_norm": self.arm.z_norm,
            "contact": self.arm.clearance <= 0,
        }
        if self.ghost is not None:
            out.update(
                ghost=self.ghost.name, ghost_clearance=self.ghost.clearance, ghost_contact=self.ghost.clearance <= 0
            )
        return out

    def clearance_history(self) -> tuple[np.ndarray, np.ndarray]:
        """(times [s], clearance [length]) over the last ``history_s`` seconds; inf shown as nan."""
        if not self.history:
            return np.zeros(0), np.zeros(0)
        times, values = (np.asarray(x, np.float64) for x in zip(*self.history))
        return times, np.where(np.isfinite(values), values, np.nan)
