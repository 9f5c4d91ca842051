"""The paper's examples as ready-made problems.

Twists in the paper are written (angular a, linear b); planner uses Pinocchio's
(linear, angular) order, so the paper's (a, b) becomes Motion(b, a).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .groups import SE3
from .obstacles import Sphere
from .problem import Problem


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the y axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def paper_se3_problem(inertia=None) -> Problem:
    """The paper's SE(3) example (section 3): two spheres, waypoints at 0.74 s and 1.43 s.

    σ = 0.5, τ₁ = 1.7 (unit sphere at the origin), τ₂ = 1.1 (radius √2 at (2, 2, 2)).
    The printed rotations are R_0 = I, R_1 = R_y(−π/6), R_2 = R_y(−2π/3), R_T = R_y(−π/8)
    (the printed matrices, checked orthonormal); positions r_0 = (−1, 1, 0),
    r_1 = (−1, 2, 1), r_2 = (−3/2, 11/2, 1/2), r_T = (−5/2, 19/4, 3/2); body velocities
    (a, b): (0, 0, 0 | 0, 0, 2) at t = 0 and (−1, −1, 4 | 5, −4, −2) at t = 1.87.

    Args:
        inertia: a ``pin.Inertia`` for the body; None = the paper's J = M = I.
    """
    s = np.sqrt
    R0 = np.eye(3)
    RT = np.array([[s(2 + s(2)) / 2, 0, -s(2 - s(2)) / 2], [0, 1, 0], [s(2 - s(2)) / 2, 0, s(2 + s(2)) / 2]])
    R1 = np.array([[s(3) / 2, 0, -0.5], [0, 1, 0], [0.5, 0, s(3) / 2]])
    R2 = np.array([[-0.5, 0, -s(3) / 2], [0, 1, 0], [s(3) / 2, 0, -0.5]])
    waypoints = [
        pin.SE3(R0, np.array([-1.0, 1.0, 0.0])),
        pin.SE3(R1, np.array([-1.0, 2.0, 1.0])),
        pin.SE3(R2, np.array([-1.5, 5.5, 0.5])),
        pin.SE3(RT, np.array([-2.5, 4.75, 1.5])),
    ]
    v0 = pin.Motion(np.array([0.0, 0.0, 2.0]), np.zeros(3))
    vT = pin.Motion(np.array([5.0, -4.0, -2.0]), np.array([-1.0, -1.0, 4.0]))
    obstacles = [Sphere([0, 0, 0], 1.0, 1.7), Sphere([2, 2, 2], np.sqrt(2), 1.1)]
    return Problem(SE3(inertia), [0.0, 0.74, 1.43, 1.87], waypoints, v0, vT, sigma=0.5, obstacles=obstacles)


def hector_inertia() -> pin.Inertia:
    """The hector quadrotor's base-link inertia, read through Pinocchio from
    example-robot-data's URDF (m = 1.477 kg)."""
    from .models import load_example_robot_urdf

    model = load_example_robot_urdf("hector_description", "quadrotor_base.urdf")
    # the free-flyer body: inertia of joint 1 (root joint) expressed in the body frame
    return model.inertias[1].copy()
