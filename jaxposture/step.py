"""One on-line control step for any arm and any registered method: z, then Eq. 3.

The paper is continuous-time. A discrete controller that works needs three additions, each a
parameter of :class:`~jaxposture.core.params.ControllerParams`: closed-loop tracking (the
end-effector motion is aimed at the next target from where the end-effector is, so error does
not pile up), a gain on z, and a bound on the joint step (:func:`~jaxposture.core.linalg.resolve_rates`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import arms, methods
from .core.linalg import rate_terms
from .core.params import ControllerParams


class StepInfo(NamedTuple):
    """Diagnostics of one control step.

    Attributes:
      z: the null-space velocity z before the gain, shaped like theta [rad/step].
      joint_step: the joint step Δθ taken, shaped like theta [rad].
      end_effector_motion: (d,) ẋ_e commanded this step [length].
      null_space_share: () s, the share of the null-space motion the joint-step bound left (1: all) [1].
    """

    z: jax.Array
    joint_step: jax.Array
    end_effector_motion: jax.Array
    null_space_share: jax.Array


def posture_step(
    arm,
    obstacles,
    active: jax.Array,
    theta: jax.Array,
    target: jax.Array,
    next_target: jax.Array,
    params: ControllerParams,
    method: str | methods.Method = "posture",
) -> tuple[jax.Array, StepInfo]:
    """One on-line control step θ_k → θ_{k+1}, planar or spatial (the arm's type says which).

    Args:
      arm: a PlanarArm or a SpatialArm.
      obstacles: the obstacles now: (P, V, 2) polygon vertices, or a Polyhedron of (P, ...) leaves.
      active: (P,) bool; padding slots never act.
      theta: (n,) relative joint angles now [rad] ((n, 2) in 3-D).
      target: (d,) where the end-effector should be now; next_target: (d,) at the next step.
      params: controller parameters.
      method: static; a registered name (:data:`jaxposture.methods.METHODS`) or a Method.

    Returns:
      θ_{k+1} shaped like theta, and the step's :class:`StepInfo`.

    ẋ_e = (next_target - target) + k_t (target - x_e): feed-forward plus feedback; with
    k_t = 1 it is next_target - x_e, so tracking error does not pile up.
    """
    z_fn = methods.get(method).z_function(arms.dimension(arm))
    x_e = arms.end_effector(arm, theta)
    motion = (next_target - target) + params.tracking_gain * (target - x_e)
    z = z_fn(arm, theta, obstacles, active, motion, params)
    track, null, share = rate_terms(arms.jacobian(arm, theta), motion, z.reshape(-1), params)
    step = (track + share * null).reshape(theta.shape)  # Eq. 3, as resolve_rates
    if arm.joint_limits is not None:
        # No joint ever leaves its range: the step is cut at the limit (the end-effector then
        # lags, and the closed loop recovers it once the posture allows).
        limits = arm.joint_limits
        step = jnp.clip(theta + step, limits[..., 0], limits[..., 1]) - theta
    return theta + step, StepInfo(z=z, joint_step=step, end_effector_motion=motion, null_space_share=share)
