"""The discrete curve evaluated at the quadrature points: what every transcription returns.

A transcription (the Lie groups' chart-Hermite one in :mod:`planner.discretisation` and
:mod:`planner.compiled`, a robot's in :mod:`planner.joint_transcription`) evaluates nodal
data into a :class:`CurveEvaluation`; the direct solver only reads these fields.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: the matrix the solver factors by default: "newton" (the symmetric part of the second
#: variation, :func:`newton_point_matrices`) or "gauss-newton" (residual Jacobians plus
#: the potentials' PSD Hessians). ``hessian="gauss-newton"`` asks for the latter per call
MATRIX = "newton"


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
    #: symmetric part) or "gauss-newton"
    matrix_kind: str = "gauss-newton"
    chart: tuple | None = None  # far-end chart data (ξ_h, ξ'(h), ξ''(h)) per interval
