"""Spatial arms of two-angle joints among convex polyhedra: the paper's 3-D form (Eqs. 15–17, 23–25).

The arm interface, shared name for name with :mod:`jaxposture.planar`: ``Arm``, ``Obstacles``,
``joint_positions``, ``end_effector``, ``jacobian``, ``clearance`` and the z functions of the
built-in methods, each ``z(arm, theta, obstacles, active, end_effector_motion, params)``, and
``damper_rows`` (the velocity dampers, for the damper and the safety filter).
"""

from .baselines import maciejewski_klein_velocity, potential_field_velocity
from .damper import damper_rows, velocity_damper_velocity
from .kinematics import SpatialArm, end_effector, jacobian, joint_positions
from .obstacles import SpatialObstacles, clearance
from .posture import posture_velocity

DIMENSION = 3
Arm = SpatialArm
Obstacles = SpatialObstacles

__all__ = [
    "DIMENSION",
    "Arm",
    "SpatialArm",
    "Obstacles",
    "SpatialObstacles",
    "joint_positions",
    "end_effector",
    "jacobian",
    "clearance",
    "posture_velocity",
    "potential_field_velocity",
    "maciejewski_klein_velocity",
    "velocity_damper_velocity",
    "damper_rows",
]
