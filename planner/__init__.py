"""planner: dynamic interpolation with obstacle avoidance on Lie groups.

Minimise J = ∫ ½(‖D²x/dt²‖² + σ‖dx/dt‖² + Σ V_r(x)) dt through waypoints at given
times with given end velocities, on Rⁿ, SO(3), SE(2) and SE(3) with the left-invariant
metric of a body's inertia (Bloch, Camarinha & Colombo, "Dynamic interpolation for
obstacle avoidance on Riemannian manifolds").
"""

from ._version import __version__
from .errors import PlannerError, ProblemError, SolverError
from .groups import SE2, SE3, SO3, Euclidean, LieGroup
from .joint_space import JointSpace
from .robots import Robot
from .space import Space
from .obstacles import ForbiddenOrientation, Obstacle, Sphere
from .shapes import Box, Cylinder
from .frame_pose import FramePose
from .problem import Problem
from .certificate import Certificate, certify
from .solve import solve
from .trajectory import Trajectory
from .unicycle import Unicycle, UnicycleTrajectory, unicycle_residual
from .scenario import Scenario, bundled, load_scenario
from .batch import BatchResult, solve_many

__all__ = [
    "__version__",
    "Euclidean",
    "SO3",
    "SE2",
    "Unicycle",
    "UnicycleTrajectory",
    "unicycle_residual",
    "SE3",
    "LieGroup",
    "Space",
    "JointSpace",
    "Robot",
    "Sphere",
    "Box",
    "Cylinder",
    "FramePose",
    "ForbiddenOrientation",
    "Obstacle",
    "Problem",
    "solve",
    "Trajectory",
    "certify",
    "Certificate",
    "PlannerError",
    "ProblemError",
    "SolverError",
    "load_scenario",
    "bundled",
    "Scenario",
    "BatchResult",
    "solve_many",
]
