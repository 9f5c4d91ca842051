"""The unicycle (knife edge) on SE(2): the space, its constraint geometry, validation.

:class:`Unicycle` is :class:`~planner.groups.SE2` (points (x, y, θ), θ unwrapped; body
velocities (vx, vy, ω); metric 𝕀 = diag(m, m, J)) whose velocities are restricted to the
distribution vy = 0: the one-form is ω_c = e^y (the body lateral velocity), so
⟨Y, v⟩ = vy with Y = 𝕀⁻¹e^y = (0, 1/m, 0). The distribution's curvature enters the
necessary conditions through S(v) = −𝕀⁻¹ ad_vᵀ e^y, ⟨S(u), z⟩ = −e^y([u, z]) = dω_c(u, z)
(:mod:`planner.unicycle.residual`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ProblemError
from ..groups import SE2
from ..obstacles import Sphere
from ..problem import Problem

#: velocity tolerance below which a boundary vy is taken as 0 (and set to exactly 0)
VY_TOL = 1e-12


class Unicycle(SE2):
    """The unicycle / knife edge: SE(2) with metric diag(m, m, J) and the nonholonomic
    constraint vy = 0 on the body velocity (vx, vy, ω).

    Points are (x [m], y [m], θ [rad]) with θ unwrapped; velocities (vx [m/s], vy = 0,
    ω [rad/s]). ``planner.solve`` dispatches to :meth:`solve_methods` (``"direct"`` and
    ``"shooting"``).

    Args:
        mass: m [kg] > 0.
        inertia: J [kg m²] > 0, about the vertical axis.
    """

    name = "Unicycle"
    #: the constrained body-velocity component (the one-form e^y)
    constraint_index = 1
    methods = ("direct", "shooting")

    def parse_velocity(self, v, name):
        arr = super().parse_velocity(v, name)
        vy = arr[1]
        if abs(vy) > VY_TOL * (1.0 + np.max(np.abs(arr))):
            raise ProblemError(
                f"{name}: lateral velocity vy = {vy:g} violates the knife-edge constraint vy = 0 "
                f"(a unicycle velocity is (vx, 0, omega))"
            )
        arr = arr.copy()
        arr[1] = 0.0
        return arr

    # ---- constraint geometry (body coordinates) ------------------------------------------
    def constraint_covector(self) -> np.ndarray:
        """e^y: the constraint is e^y · v = vy = 0."""
        return np.array([0.0, 1.0, 0.0])

    def constraint_field(self) -> np.ndarray:
        """Y = 𝕀⁻¹ e^y, with ⟨Y, v⟩ = vy."""
        return self.metric.sharp(self.constraint_covector())

    def constraint_tensor(self, v: np.ndarray) -> np.ndarray:
        """S(v) = −𝕀⁻¹ ad_vᵀ e^y (so ⟨S(v), z⟩ = −e^y([v, z]) = dω(v, z)), batched."""
        ad = self.metric.ad_matrix(np.asarray(v, float))
        cov = -np.einsum("...ji,j->...i", ad, self.constraint_covector())
        return self.metric.sharp(cov)

    def own_certificate(self, problem, trajectory):
        """The constrained necessary condition E = λ'Y + λS(v) (:class:`UnicycleCertificate`)."""
        from ..certificate import UnicycleCertificate
        from .residual import unicycle_residual

        cost, terms = trajectory.energy()
        return UnicycleCertificate(trajectory.info.method, unicycle_residual(problem, trajectory),
                                   trajectory.clearance(), cost, terms)

    def solver_for(self, method: str):
        """The unicycle's own solvers (the knife-edge constraint)."""
        if method == "direct":
            from .direct import solve_unicycle_direct

            return solve_unicycle_direct
        if method == "shooting":
            from .shooting import solve_unicycle_shooting

            return solve_unicycle_shooting
        raise ProblemError(
            f"method: {method!r} is not available for the Unicycle (knife-edge constraint); "
            f"valid methods: {', '.join(self.methods)}"
        )

    def __repr__(self):
        return f"Unicycle(mass={self.mass}, inertia={self.inertia_scalar})"


def check_unicycle_problem(problem: Problem) -> None:
    """Raise ProblemError unless ``problem`` is a Unicycle problem with disk obstacles."""
    if not isinstance(problem, Problem):
        raise ProblemError(f"problem: expected a planner.Problem, got {type(problem).__name__}")
    if not isinstance(problem.space, Unicycle):
        raise ProblemError(f"problem.space: expected a planner.Unicycle, got {problem.space!r}")
    for j, ob in enumerate(problem.obstacles):
        if not isinstance(ob, Sphere):
            raise ProblemError(f"obstacles[{j}]: the unicycle solvers support Sphere (disk) obstacles only, got {ob!r}")
    for label, v in (("v0", problem.v0), ("vT", problem.vT)):
        if v[1] != 0.0:  # problems built with another space then re-tagged
            raise ProblemError(f"{label}: lateral velocity vy = {v[1]:g} violates the knife-edge constraint vy = 0")
