"""Planar arms among convex polygons: the paper's own setting (Sects. 3–5, Eqs. 1–14, 18–22).

The arm interface, shared name for name with :mod:`jaxposture.spatial`: ``Arm``, ``Obstacles``,
``joint_positions``, ``end_effector``, ``jacobian``, ``clearance`` and the z functions of the
built-in methods, each ``z(arm, theta, obstacles, active, end_effector_motion, params)``, and
``damper_rows`` (the velocity dampers, for the damper and the safety filter).
"""

from .baselines import maciejewski_klein_velocity, potential_field_velocity
from .damper import damper_rows, velocity_damper_velocity
from .kinematics import PlanarArm, end_effector, jacobian, joint_positions
from .obstacles import Obstacles, clearance
from .posture import posture_velocity

DIMENSION = 2
Arm = PlanarArm

__all__ = [
    "DIMENSION",
    "Arm",
    "PlanarArm",
    "Obstacles",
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
