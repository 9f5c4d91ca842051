"""The unicycle (knife edge) on SE(2): sub-Riemannian dynamic interpolation (Problem 3).

One module per job:

* :mod:`~planner.unicycle.space`: :class:`Unicycle` (SE(2), metric diag(m, m, J), the
  distribution vy = 0), problem validation, the ``planner.solve`` dispatch;
* :mod:`~planner.unicycle.residual`: the constrained necessary condition E = λ'Y + λS(v)
  (Theorem 4.1 / Corollary 4.4) and the certificate :func:`unicycle_residual`;
* :mod:`~planner.unicycle.quadrature`: θ = ∫ω exactly, p = ∫u e(θ) and the cost by Gauss;
* :mod:`~planner.unicycle.guess`: unwrapped targets, tangent-curve guesses, warm starts;
* :mod:`~planner.unicycle.trajectory`: :class:`UnicycleTrajectory` and the direct methods'
  curve;
* :mod:`~planner.unicycle.banded`, :mod:`~planner.unicycle.direct`: the direct method (the
  default): knot poses + Hermite (u, ω), per-interval defects, banded SQP;
* :mod:`~planner.unicycle.direct_dense`: the older dense formulation of the same discrete
  problem, kept as an independent cross-check;
* :mod:`~planner.unicycle.shooting`: multiple shooting on the normal extremals.

Why velocities as unknowns rather than knot poses plus multipliers: the constraint then
holds identically in t on the returned curve (not only at knots or quadrature points), and
the trajectory's derivatives are exact derivatives of one C² curve.
"""

from .banded import BandedLayout
from .direct import BandedUnicycleTrajectory, banded_kkt_step, banded_sqp, solve_unicycle_direct
from .direct_dense import UnicycleDiscretisation, kkt_step, solve_unicycle_direct_dense, sqp
from .guess import COARSE_DT, unicycle_targets
from .quadrature import GAUSS_NODES, GTAU, GW, integrated_basis, wrap
from .residual import (
    body_potential_gradient,
    body_residual,
    covariant_derivatives,
    multiplier_least_squares,
    potential_gradient_world,
    unicycle_residual,
    world_residual,
)
from .shooting import solve_unicycle_shooting
from .space import VY_TOL, Unicycle, check_unicycle_problem
from .trajectory import DirectUnicycleTrajectory, UnicycleSolverInfo, UnicycleTrajectory

__all__ = [
    "COARSE_DT",
    "GAUSS_NODES",
    "GTAU",
    "GW",
    "VY_TOL",
    "BandedLayout",
    "BandedUnicycleTrajectory",
    "DirectUnicycleTrajectory",
    "Unicycle",
    "UnicycleDiscretisation",
    "UnicycleSolverInfo",
    "UnicycleTrajectory",
    "banded_kkt_step",
    "banded_sqp",
    "body_potential_gradient",
    "body_residual",
    "check_unicycle_problem",
    "covariant_derivatives",
    "integrated_basis",
    "kkt_step",
    "multiplier_least_squares",
    "potential_gradient_world",
    "solve_unicycle_direct",
    "solve_unicycle_direct_dense",
    "solve_unicycle_shooting",
    "sqp",
    "unicycle_residual",
    "unicycle_targets",
    "world_residual",
    "wrap",
]
