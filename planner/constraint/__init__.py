"""Velocity constraints (the paper's Problem 3) and the direct method that handles them.

A space declares ``velocity_constraint``: a :class:`VelocityConstraint`, the body-velocity
components that must vanish (C v = 0 with C the coordinate covectors of ``indices``; the
unicycle's knife edge is e^y, vy = 0). Those velocities form the distribution v = B w
(B the remaining coordinate axes). The direct solver (:func:`planner.direct.solve_direct`)
then uses the constrained transcription of :mod:`planner.constraint.transcription` and the
SQP of :mod:`planner.constraint.sqp`; :mod:`planner.constraint.conditions` gives the
constrained necessary condition E = Y λ' + S(v) λ and :mod:`planner.constraint.shooting`
the multiple shooting on its normal extremals.

The same declaration serves any nonholonomic body whose constraint is a set of body-velocity
coordinates (a differential-drive base under an arm: its planar joint's vy).

Why the knife edge is eliminated (v = B w: the constrained components' nodal data are pinned
at 0) rather than imposed at collocation points: the velocity is the interpolant and the
curve its flow, so the constraint holds at every t of the returned curve (a polynomial in
exponential coordinates cannot be tangent to a non-integrable distribution); the flow makes
the poses unknowns with one defect per knot interval, and the problem an SQP.

Shared with the Riemannian direct method: the mesh and the coarse-to-fine ladder, waypoint
unwrapping and windings, the whole relaxed start (geodesic, obstacle-free solve, push-out
repair with ``sides``, Gauss–Newton, refinement), the nodal data (X, V, A) and the
:class:`~planner.trajectory.Trajectory` type (sampling, clearance, errors, summary, export),
:class:`~planner.trajectory.SolverInfo`, the result guard of :func:`planner.solve`, explore's
windings and sides, the Hermite basis. Not shared, and why: the transcription's kernel (other
unknowns — poses and velocity data — and defects), the linear algebra (an indefinite KKT
matrix needs a banded LU; the Riemannian solver's banded Cholesky needs the SPD Gauss–Newton
matrix), the SQP loop's merit (the cost alone cannot rank points that violate the defects),
and the shooting method (the multiplier λ is part of its state).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ProblemError

#: velocity tolerance below which a boundary velocity's constrained component is taken as 0
VELOCITY_TOL = 1e-12


class VelocityConstraint:
    """C v = 0 on the body velocity v, C the coordinate covectors e^i, i ∈ ``indices``.

    With the metric 𝕀 of the space (``metric``: :class:`~planner.metric.LeftInvariantMetric`):

    * ``field()`` Y = 𝕀⁻¹Cᵀ (n, k): ⟨Y_j, v⟩ = (C v)_j;
    * ``tensor(v)`` S(v) = −𝕀⁻¹ ad_vᵀ Cᵀ (..., n, k): ⟨S_j(u), z⟩ = −(C[u, z])_j, the
      curvature of the distribution;
    * ``basis()`` B (n, n − k): the free axes, v = B w.

    Args:
        indices: constrained body-velocity components (e.g. (1,): vy on SE(2)).
        names: their names in messages (e.g. ("vy",)).
        label: the constraint's name in messages (e.g. "knife-edge constraint").
    """

    def __init__(self, indices: Sequence[int], names: Sequence[str] | None = None,
                 label: str = "velocity constraint"):
        self.indices = tuple(int(i) for i in indices)
        self.names = tuple(names) if names is not None else tuple(f"v[{i}]" for i in self.indices)
        self.label = label

    def covectors(self, n: int) -> np.ndarray:
        """C (k, n)."""
        return np.eye(n)[list(self.indices)]

    def basis(self, n: int) -> np.ndarray:
        """B (n, n − k): the unconstrained axes."""
        return np.eye(n)[:, [i for i in range(n) if i not in self.indices]]

    def field(self, metric) -> np.ndarray:
        """Y = 𝕀⁻¹Cᵀ (n, k)."""
        return metric.inertia_inv @ self.covectors(metric.dim).T

    def tensor(self, metric, v: np.ndarray) -> np.ndarray:
        """S(v) = −𝕀⁻¹ ad_vᵀ Cᵀ, (..., n, k), batched (complex-safe)."""
        v = np.asarray(v)
        ad = np.einsum("...i,ijk->...kj", v, metric.structure)  # ad_v[k, j] = Σ_i v_i c_ij^k
        C = self.covectors(metric.dim)
        cov = -np.einsum("...ji,kj->...ik", ad, C)  # −ad_vᵀ Cᵀ
        return np.einsum("ab,...bk->...ak", metric.inertia_inv, cov)

    def violation(self, v: np.ndarray) -> np.ndarray:
        """|C v|, the largest constrained component, batched."""
        return np.max(np.abs(np.asarray(v)[..., list(self.indices)]), axis=-1)

    def check_velocity(self, v: np.ndarray, name: str) -> np.ndarray:
        """v with its constrained components set to exactly 0, or ProblemError naming
        ``name`` if one is not (within :data:`VELOCITY_TOL`)."""
        arr = np.array(v, dtype=float)
        for i, nm in zip(self.indices, self.names):
            if abs(arr[i]) > VELOCITY_TOL * (1.0 + np.max(np.abs(arr))):
                raise ProblemError(
                    f"{name}: lateral velocity {nm} = {arr[i]:g} violates the {self.label} {nm} = 0")
            arr[i] = 0.0
        return arr

    def __repr__(self) -> str:
        return "VelocityConstraint(" + ", ".join(f"{nm} = 0" for nm in self.names) + ")"
