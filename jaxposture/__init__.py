"""jaxposture: Chen & Liu's on-line posture generation for redundant arms, in JAX.

The end-effector tracks a path with the pseudoinverse (Eq. 3) while the null space moves the
body toward a posture computed link by link from the end-effector back (Eqs. 4–22). In 3-D
(Eqs. 15–17, 23–25) the arm is a :class:`SpatialArm` of two-angle joints among convex polyhedra.
"""

from .compiling import compiler_options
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
from .geometry3d import (
    Polyhedron,
    prepare_polyhedron,
    segment_polyhedron_distance,
    signed_segment_polyhedron_distance,
    translate_polyhedron,
)
from .posture3d import posture_velocity as spatial_posture_velocity
from .posture3d import spatial_posture_step
from .rollout import spatial_clearance
from .scene3d import SpatialObstacles
from .spatial import SpatialArm
from .spatial import end_effector as spatial_end_effector
from .spatial import jacobian as spatial_jacobian
from .spatial import joint_positions as spatial_joint_positions

__version__ = "0.1.0"

__all__ = [
    "compiler_options", "METHODS", "StepInfo", "posture_step", "pseudoinverse", "resolve_rates",
    "closest_points_segments", "point_in_convex_polygon", "segment_polygon_distance",
    "signed_segment_polygon_distance", "PlanarArm", "absolute_angles", "end_effector",
    "jacobian", "joint_positions", "link_vectors", "DEFAULTS", "ControllerParams",
    "controller_params", "desired_rotations", "escape_angles", "posture_velocity",
    "Summary", "Trajectory", "clearance", "rollout", "Obstacles", "Scene", "no_obstacles",
    "Polyhedron", "prepare_polyhedron", "segment_polyhedron_distance",
    "signed_segment_polyhedron_distance", "translate_polyhedron", "spatial_posture_velocity",
    "spatial_posture_step", "spatial_clearance", "SpatialObstacles", "SpatialArm",
    "spatial_end_effector", "spatial_jacobian", "spatial_joint_positions",
]
