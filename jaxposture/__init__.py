"""jaxposture: Chen & Liu's on-line posture generation for redundant arms, in JAX.

The end-effector tracks a path with the pseudoinverse (Eq. 3) while the null space moves the
body toward a posture computed link by link from the end-effector back (Eqs. 4–22).
"""

from .control import METHODS, StepInfo, posture_step, pseudoinverse, resolve_rates
from .geometry import (
    closest_points_segments,
    point_in_convex_polygon,
    segment_polygon_distance,
    signed_segment_polygon_distance,
)
from .kinematics import PlanarArm, absolute_angles, end_effector, jacobian, joint_positions, link_vectors
from .params import DEFAULTS, ControllerParams, controller_params
from .posture import desired_rotations, escape_angles, posture_velocity
from .rollout import Summary, Trajectory, clearance, rollout
from .scene import Obstacles, Scene, no_obstacles

__version__ = "0.1.0"

__all__ = [
    "METHODS", "StepInfo", "posture_step", "pseudoinverse", "resolve_rates",
    "closest_points_segments", "point_in_convex_polygon", "segment_polygon_distance",
    "signed_segment_polygon_distance", "PlanarArm", "absolute_angles", "end_effector",
    "jacobian", "joint_positions", "link_vectors", "DEFAULTS", "ControllerParams",
    "controller_params", "desired_rotations", "escape_angles", "posture_velocity",
    "Summary", "Trajectory", "clearance", "rollout", "Obstacles", "Scene", "no_obstacles",
]
