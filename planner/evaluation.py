"""The discrete curve evaluated at the quadrature points: what every transcription returns.

A transcription (the Lie groups' chart-Hermite one in :mod:`planner.discretisation` and
:mod:`planner.compiled`, a robot's in :mod:`planner.joint_transcription`) evaluates nodal
data into a :class:`CurveEvaluation`; the direct solver only reads these fields.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

@dataclass
class CurveEvaluation:
    """The discrete curve at the quadrature points and its energy (and derivatives)."""

    cost: float
    cost_terms: dict
    feasible: bool
    x: np.ndarray
    v: np.ndarray
    w2: np.ndarray
    gradient: np.ndarray | None = None  # (M, 6n) local, per interval
    hessian: np.ndarray | None = None  # (M, 6n, 6n) local, per interval
    # builds the Gauss–Newton matrix later (the solver reuses a matrix across iterations)
    matrix_builder: Callable[[], np.ndarray] | None = None
    #: which matrix ``hessian`` / ``matrix_builder`` give: "newton" (the second variation's
    #: symmetric part, :func:`planner.discretisation.newton_point_matrices`; what
    #: ``hessian=True`` asks the built-in transcriptions for) or "gauss-newton" (residual
    #: Jacobians plus the potentials' PSD Hessians; ``hessian="gauss-newton"``)
    matrix_kind: str = "gauss-newton"
    chart: tuple | None = None  # far-end chart data (ξ_h, ξ'(h), ξ''(h)) per interval
    #: with a Newton ``hessian``: the Gauss–Newton matrix at the same point (the Newton
    #: matrix less its correction, kept by the evaluation: the solver's fallback where the
    #: Newton matrix is not positive definite costs no second evaluation); valid while
    #: ``hessian`` is (the next matrix evaluation reuses both buffers)
    gauss_newton: Callable[[], np.ndarray] | None = None
