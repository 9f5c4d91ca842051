"""An SO(3) attitude problem with a non-symmetric inertia and a forbidden orientation.

The body's rotational inertia is diag(1, 2, 3) plus off-diagonal terms (not a multiple of
the identity, not diagonal), so the metric is not bi-invariant and the connection and
curvature are the general ones. Waypoints at t = 0, 1, 2, 3 s:

    R_0 = I, R_1 = Exp(0.6, −0.3, 0.4), R_2 = Exp(1.0, 0.8, −0.2), R_3 = Exp(0.3, 1.5, 0.6),

body angular velocities ω(0) = (0.5, 0, 0.2), ω(3) = (0, 0.3, −0.2) [rad/s], σ = 0.3.

The forbidden orientation was placed from the obstacle-free solution (direct, dt = 0.01,
J = 21.0214): its attitude at t = 1.5 s is Exp(0.861831524355, 0.17216653149,
0.106936743419); Q is that attitude turned by 0.12 rad about its body z axis, with an
exclusion cone of radius ρ = 0.25 rad and τ = 0.02. The free path passes 0.175 rad inside
the cone; with the obstacle the optimal path is deflected by up to 0.207 rad (geodesic
distance of the bi-invariant metric), J = 23.3396 (acceleration 21.82, velocity 1.14,
obstacle 0.375) and the clearance is 0.009 rad.
"""

from __future__ import annotations

import numpy as np

from .groups import SO3, so3_exp
from .obstacles import ForbiddenOrientation
from .problem import Problem

#: the non-symmetric rotational inertia [kg m²]
SO3_INERTIA = np.diag([1.0, 2.0, 3.0]) + np.array(
    [[0.0, 0.2, -0.1], [0.2, 0.0, 0.15], [-0.1, 0.15, 0.0]]
)
_TIMES = [0.0, 1.0, 2.0, 3.0]
_LOGS = [(0.0, 0.0, 0.0), (0.6, -0.3, 0.4), (1.0, 0.8, -0.2), (0.3, 1.5, 0.6)]
_V0 = [0.5, 0.0, 0.2]
_VT = [0.0, 0.3, -0.2]
_SIGMA = 0.3
#: the free path's attitude at t = 1.5 s (rotation vector) and the offset giving Q
_FREE_PATH_LOG_AT_1_5 = (0.861831524355, 0.17216653149, 0.106936743419)
_Q_OFFSET = (0.0, 0.0, 0.12)


def forbidden_orientation() -> np.ndarray:
    """Q = Exp(free path at 1.5 s)·Exp(0.12 e_z)."""
    return so3_exp(np.array(_FREE_PATH_LOG_AT_1_5)) @ so3_exp(np.array(_Q_OFFSET))


def so3_free_problem(inertia=None) -> Problem:
    """The obstacle-free version (inertia: default :data:`SO3_INERTIA`)."""
    space = SO3(SO3_INERTIA if inertia is None else inertia)
    W = [so3_exp(np.array(w)) for w in _LOGS]
    return Problem(space, _TIMES, W, _V0, _VT, sigma=_SIGMA)


def so3_forbidden_problem(tau: float = 0.02, radius: float = 0.25) -> Problem:
    """The problem with the forbidden orientation Q (cone radius ``radius`` [rad])."""
    space = SO3(SO3_INERTIA)
    W = [so3_exp(np.array(w)) for w in _LOGS]
    ob = ForbiddenOrientation(forbidden_orientation(), tau=tau, radius=radius)
    return Problem(space, _TIMES, W, _V0, _VT, sigma=_SIGMA, obstacles=[ob])
