"""The unicycle (knife edge) on SE(2): sub-Riemannian dynamic interpolation (Problem 3).

:class:`Unicycle` is :class:`~planner.groups.SE2` (points (x, y, θ), θ unwrapped; body
velocities (vx, vy, ω); metric 𝕀 = diag(m, m, J)) plus the velocity constraint vy = 0
(:class:`~planner.constraint.VelocityConstraint` on e^y, the body lateral velocity):
⟨Y, v⟩ = vy with Y = 𝕀⁻¹e^y = (0, 1/m, 0), and the distribution's curvature
S(v) = −𝕀⁻¹ ad_vᵀ e^y = (−ω/m, 0, u/J) for v = (u, 0, ω) enters the necessary conditions
E = Y λ' + S(v) λ (:mod:`planner.constraint.conditions`).

Everything else is declared, not re-implemented: the direct method is the shared one
(:func:`planner.direct.solve_direct`) on the constrained transcription
(:mod:`planner.constraint`), started from the free planar body's solution (``relaxed()``);
``method="shooting"`` is the multiple shooting on the normal extremals
(:mod:`planner.constraint.shooting`); :func:`planner.certify` gives the constrained
certificate.
"""

from __future__ import annotations

import numpy as np

from .certificate import UnicycleCertificate
from .constraint import VelocityConstraint
from .constraint.conditions import residual_data
from .constraint.shooting import solve_constrained_shooting
from .constraint.solve import ConstrainedHermite
from .constraint.trajectory import ConstrainedTrajectory
from .errors import ProblemError
from .groups import SE2

#: the unicycle's trajectories are the constrained transcription's (one Trajectory type)
UnicycleTrajectory = ConstrainedTrajectory


class Unicycle(SE2):
    """The unicycle / knife edge: SE(2) with metric diag(m, m, J) and the nonholonomic
    constraint vy = 0 on the body velocity (vx, vy, ω).

    Points are (x [m], y [m], θ [rad]) with θ unwrapped; velocities (vx [m/s], vy = 0,
    ω [rad/s]). Methods: ``"direct"`` and ``"shooting"``.

    Args:
        mass: m [kg] > 0.
        inertia: J [kg m²] > 0, about the vertical axis.
    """

    name = "Unicycle"
    velocity_constraint = VelocityConstraint((1,), ("vy",), "knife-edge constraint")
    transcription = ConstrainedHermite()
    #: the constrained body-velocity component (the one-form e^y)
    constraint_index = 1
    methods = ("direct", "shooting")

    def relaxed(self) -> SE2:
        """The free planar body with the same mass and inertia (no velocity constraint)."""
        return SE2(self.mass, self.inertia_scalar)

    def parse_velocity(self, v, name):
        return self.velocity_constraint.check_velocity(super().parse_velocity(v, name), name)

    # ---- constraint geometry (body coordinates) ------------------------------------------
    def constraint_covector(self) -> np.ndarray:
        """e^y: the constraint is e^y · v = vy = 0."""
        return self.velocity_constraint.covectors(3)[0]

    def constraint_field(self) -> np.ndarray:
        """Y = 𝕀⁻¹ e^y, with ⟨Y, v⟩ = vy."""
        return self.velocity_constraint.field(self.metric)[:, 0]

    def constraint_tensor(self, v: np.ndarray) -> np.ndarray:
        """S(v) = −𝕀⁻¹ ad_vᵀ e^y (so ⟨S(v), z⟩ = −e^y([v, z]) = dω(v, z)), batched."""
        return self.velocity_constraint.tensor(self.metric, v)[..., 0]

    # ---- capabilities ------------------------------------------------------------------------
    def own_certificate(self, problem, trajectory):
        """The constrained necessary condition E = λ'Y + λS(v) (:class:`UnicycleCertificate`)."""
        return UnicycleCertificate(trajectory.info.method, unicycle_residual(problem, trajectory),
                                   trajectory.clearance(16), trajectory.cost, dict(trajectory.cost_terms))

    def solver_for(self, method: str):
        """``"shooting"``: the normal extremals' multiple shooting; ``"direct"``: the shared
        solver (None); others are not available (the knife-edge constraint)."""
        if method == "direct":
            return None
        if method == "shooting":
            return solve_constrained_shooting
        raise ProblemError(
            f"method: {method!r} is not available for the Unicycle (knife-edge constraint); "
            f"valid methods: {', '.join(self.methods)}"
        )

    def __repr__(self):
        return f"Unicycle(mass={self.mass}, inertia={self.inertia_scalar})"


def unicycle_residual(problem, traj, per_interval: int = 4) -> dict:
    """Residual of the constrained necessary condition E = λ'Y + λS(v) on each segment of a
    unicycle trajectory, from its derivatives only
    (:func:`planner.constraint.conditions.residual_data`)."""
    return residual_data(problem, traj, per_interval)
