"""One interface for planar and spatial arms; the 2-D/3-D choice is made here, once, by the arm's type.

Every function takes the arm first and answers for either kind, so the step, the rollout, the
batch and tuning are written once. The Jacobian's columns follow ``theta.reshape(-1)``.
"""

from __future__ import annotations

from types import ModuleType

import jax

from . import planar, spatial

_KINDS: dict[type, ModuleType] = {planar.Arm: planar, spatial.Arm: spatial}


def kind(arm) -> ModuleType:
    """The subpackage (:mod:`jaxposture.planar` or :mod:`jaxposture.spatial`) that ``arm`` belongs to."""
    for cls, module in _KINDS.items():
        if isinstance(arm, cls):
            return module
    raise TypeError(f"not an arm: {type(arm).__name__} (expected PlanarArm or SpatialArm)")


def dimension(arm) -> int:
    """2 for a planar arm, 3 for a spatial one."""
    return kind(arm).DIMENSION


def joint_positions(arm, theta: jax.Array) -> jax.Array:
    """H: (n+1, d) positions H_1 … H_{n+1} (H_{n+1} the end-effector) for θ: (n,) or (n, 2) [rad]."""
    return kind(arm).joint_positions(arm, theta)


def end_effector(arm, theta: jax.Array) -> jax.Array:
    """x_e: (d,) end-effector position f(θ) (Eq. 1)."""
    return kind(arm).end_effector(arm, theta)


def jacobian(arm, theta: jax.Array) -> jax.Array:
    """J: (d, k) end-effector Jacobian (Eq. 2), k = theta.size joint coordinates."""
    return kind(arm).jacobian(arm, theta)


def clearance(arm, theta: jax.Array, obstacles, active: jax.Array) -> jax.Array:
    """() smallest signed link–obstacle distance minus the link radius, for the obstacles now
    (planar (P, V, 2) vertices, or a Polyhedron of (P, ...) leaves) and active: (P,) bool."""
    return kind(arm).clearance(arm, theta, obstacles, active)
