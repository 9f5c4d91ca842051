"""The trajectory of the constrained transcription: the one :class:`~planner.trajectory.Trajectory`
with the transcription's curve.

Everything but the curve is the base class's: sampling, clearance (through
``space.transcription.clearance``), waypoint and end-velocity errors, summary, npz/csv
export. The curve (:func:`planner.constraint.transcription.curve`) is the flow of the
Hermite velocity from each knot's pose, so a velocity constraint holds at every t; the
nodal data keep v'' (``S_left``, ``S_right``) besides the base class's (X, V, A), and they
travel in the base class's ``chart`` slot (the transcription's per-knot extra data).
"""

from __future__ import annotations

import numpy as np

from ..trajectory import SolverInfo, Trajectory
from .conditions import multiplier_fit
from .transcription import Layout, curve


class ConstrainedTrajectory(Trajectory):
    """A trajectory of a space with a velocity constraint (see the module docstring).

    Attributes (beyond :class:`~planner.trajectory.Trajectory`'s):
        S_left, S_right: v'' at the knots (K, n), left and right limits (they differ at
            interior waypoints only).
        defect_multipliers: the SQP's multipliers of the interval defects (M, 3), or None.
        defects: the interval defects (M, 3) of the nodal data (round-off after a solve).
    """

    nodal_curve = False

    def __init__(self, problem, layout: Layout, z, info: SolverInfo | None, ev, multipliers=None):
        X, V, A, Sl, Sr = layout.unpack(np.asarray(z, float))
        ev.chart = (Sl, Sr)
        self._set(problem, layout.mesh, X, V, A, info, ev)
        self.S_left, self.S_right = Sl, Sr
        self.layout = layout
        self.z = np.asarray(z, float)
        self.defects = ev.defects
        self.defect_multipliers = multipliers
        self._lam = None

    def state(self, t):
        """Internal arrays (x, v, v', D²x) at times t (any shape), batched."""
        t = self._check_t(t)
        x, v, a = curve(self.mesh, self.X, self.V, self.A, self.S_left, self.S_right, t, 1)
        return x, v, a, a + self.space.metric.connection(v, v)

    def derivatives(self, t):
        """(v, v', v'', v''') at times t, body coordinates."""
        t = self._check_t(t)
        return curve(self.mesh, self.X, self.V, self.A, self.S_left, self.S_right, t, 3)[1:]

    def knot_data(self, knots: np.ndarray):
        """(X, V, A, S_left, S_right) of this curve at ``knots`` (inside its time range):
        poses, v, v', and v'' as limits from the left and from the right."""
        t = np.clip(np.asarray(knots, float), self.t0, self.tf)
        x, v, a, s = curve(self.mesh, self.X, self.V, self.A, self.S_left, self.S_right, t, 2)
        # v'' is continuous but at the interior waypoints (knots of both meshes): the left limit
        sl = s.copy()
        wk = self.mesh.waypoint_knots
        on = np.isin(t, self.mesh.knots[wk[1:-1]])
        if np.any(on):
            sl[on] = self.S_left[wk[1:-1]][np.searchsorted(self.mesh.knots[wk[1:-1]], t[on])]
        return x, v, a, sl, s

    def multiplier(self, t):
        """λ(t), the multiplier of the velocity constraint in E = Y λ' + S(v) λ
        (:func:`planner.constraint.conditions.multiplier_fit`); NaN on a segment where
        S(v) ≡ 0 (at rest: no information on λ)."""
        if self._lam is None:
            self._lam = multiplier_fit(self)
        return self._lam(self._check_t(t))

    def __repr__(self) -> str:
        return f"ConstrainedTrajectory({self.space!r}, {self.mesh.num_intervals} intervals, J={self.cost:.6g})"
