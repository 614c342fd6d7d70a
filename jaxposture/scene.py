"""An episode's data as one pytree: the arm, its obstacles, the end-effector path and the clock."""

from __future__ import annotations

from typing import Any

import jax

from .core.pytree import pytree_dataclass


@pytree_dataclass
class Scene:
    """One episode's data, planar or spatial (the arm's type says which, :mod:`jaxposture.arms`).

    Attributes:
      arm: the arm, a :class:`~jaxposture.planar.kinematics.PlanarArm` or a
        :class:`~jaxposture.spatial.kinematics.SpatialArm`.
      obstacles: :class:`~jaxposture.planar.obstacles.Obstacles` or
        :class:`~jaxposture.spatial.obstacles.SpatialObstacles`; either has ``.at(time)`` and ``.active``.
      targets: (T+1, d) end-effector target at each step, d = 2 or 3; targets[0] is the start.
      theta0: (n,) initial relative joint angles [rad] ((n, 2) in 3-D).
      dt: () seconds per control step (obstacles move by dt · velocity per step).
    """

    arm: Any
    obstacles: Any
    targets: jax.Array
    theta0: jax.Array
    dt: jax.Array

    @property
    def num_steps(self) -> int:
        return self.targets.shape[-2] - 1
