"""Peer: OMPL RRTConnect + path simplification + a quintic time law (what a MoveIt/OMPL
user gets), on a planner robot Problem (a JointSpace with world shapes).

Geometry and validity
    The robot's collision geometry exactly as planner's RobotCollision builds it (every
    mesh replaced by its convex hull — ``planner.robot_collision.convex_hull`` — the
    finger boxes as boxes, every moving geometry × every obstacle, the SRDF-enabled self
    pairs), obstacles from ``planner.shapes.coal_shape``. A state is valid when it lies
    inside the joint limits and ``pin.computeCollisions`` with coal's security margin
    ``margin`` (default 1 cm, halved to half the end clearance when a query's start or
    goal is closer than 2·margin) finds no pair. Motions are checked every
    ``resolution`` rad (OMPL's discrete motion validator).

Planning
    ``og.RRTConnect`` in ``RealVectorStateSpace(nq)`` bounded by the joint limits,
    ``ompl.util.RNG.setSeed(seed)`` first (reproducible), a time budget ``plan_time``.

Simplification
    ``PathSimplifier``: reduceVertices, partialShortcutPath (this binding's shortcut; no
    ``shortcutPath`` is exposed), reduceVertices, smoothBSpline(path, 3) — each step keeps
    only valid modifications (OMPL checks them with the motion validator).

Time parametrisation
    The simplified path's vertices are interpolated by a C² cubic spline in the chord
    length u (scipy ``CubicSpline``, not-a-knot), and u(t) = L·(10τ³ − 15τ⁴ + 6τ⁵),
    τ = t/T (zero velocity and acceleration at both ends) over the query's duration T.
    Positions and analytic derivatives q̇ = q'u̇, q̈ = q''u̇² + q'ü,
    q⃛ = q'''u̇³ + 3q''u̇ü + q'u⃛. The spline departs slightly from the checked polyline
    between vertices; it is *not* re-checked here (MoveIt does not either) — the harness
    checks every method's curve at 1 kHz with the same geometry.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from planner.seeding import collision_geometry  # the optimiser's geometry and pairs

__all__ = ["OmplResult", "collision_geometry", "solve_ompl"]


class _Checker:
    def __init__(self, model, gm, margin, lower, upper):
        self.model, self.data = model, model.createData()
        self.gm, self.gd = gm, pin.GeometryData(gm)
        for req in self.gd.collisionRequests:
            req.security_margin = float(margin)
        self.lower, self.upper = lower, upper
        self.n = model.nq
        self.checks = 0

    def valid_q(self, q) -> bool:
        self.checks += 1
        if np.any(q <= self.lower) or np.any(q >= self.upper):
            return False
        return not pin.computeCollisions(self.model, self.data, self.gm, self.gd, q, True)

    def __call__(self, state) -> bool:
        try:
            return self.valid_q(np.array([state[i] for i in range(self.n)], dtype=float))
        except Exception:  # never let an exception cross into C++
            return False


@contextlib.contextmanager
def _quiet(ou):
    prev = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        yield
    finally:
        ou.setLogLevel(prev)


def _states(path, n):
    return np.array([[s[i] for i in range(n)] for s in path.getStates()], dtype=float)


@dataclass
class OmplResult:
    success: bool  # RRTConnect found a path (the timed curve is checked by the harness)
    T: float
    raw: np.ndarray | None = None
    simplified: np.ndarray | None = None
    time_plan: float = 0.0
    time_simplify: float = 0.0
    time_param: float = 0.0
    time_build: float = 0.0
    margin: float = 0.0
    checks: int = 0
    message: str = ""
    spline: object = None
    length_u: float = 0.0
    notes: dict = field(default_factory=dict)

    @property
    def time_total(self) -> float:
        return self.time_build + self.time_plan + self.time_simplify + self.time_param

    def sample(self, rate: float = 1000.0) -> dict:
        """t, q, v, dv, jerk at ``rate`` [Hz] (analytic derivatives of spline ∘ time law)."""
        n = int(np.floor(self.T * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        tau = np.clip(t / self.T, 0.0, 1.0)
        L, T = self.length_u, self.T
        u = L * tau**3 * (10 - 15 * tau + 6 * tau**2)
        du = L * 30 * tau**2 * (1 - tau) ** 2 / T
        ddu = L * 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        dddu = L * 60 * (1 - 6 * tau + 6 * tau**2) / T**3
        s = self.spline
        q1, q2, q3 = s(u, 1), s(u, 2), s(u, 3)
        return {
            "t": t,
            "q": s(u),
            "v": q1 * du[:, None],
            "dv": q2 * du[:, None] ** 2 + q1 * ddu[:, None],
            "jerk": q3 * du[:, None] ** 3 + 3 * q2 * (du * ddu)[:, None] + q1 * dddu[:, None],
        }


def solve_ompl(problem, q_start=None, q_goal=None, T=None, seed: int = 0, plan_time: float = 2.0,
               margin: float = 0.01, resolution: float = 0.01, bspline_steps: int = 3,
               gm=None) -> OmplResult:
    """RRTConnect q_start → q_goal (default the problem's first and last waypoints) with the
    module's validity, simplification and time law over T (default the problem's span)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou
    from scipy.interpolate import CubicSpline

    space = problem.space
    model = space.robot.model
    q0 = np.array(problem.waypoints[0] if q_start is None else q_start, dtype=float)
    q1 = np.array(problem.waypoints[-1] if q_goal is None else q_goal, dtype=float)
    T = float(problem.times[-1] - problem.times[0]) if T is None else float(T)
    n = model.nq
    lower = np.array(space.robot.lower, dtype=float)
    upper = np.array(space.robot.upper, dtype=float)

    tb = time.perf_counter()
    gm = collision_geometry(problem) if gm is None else gm
    # end clearance (exact distances of the same geometry) → the query's margin
    probe = _Checker(model, gm, 0.0, lower, upper)
    gd = pin.GeometryData(gm)
    for req in gd.distanceRequests:
        req.enable_signed_distance = True
    d_end = np.inf
    for q in (q0, q1):
        pin.computeDistances(model, probe.data, gm, gd, q)
        d_end = min(d_end, min((r.min_distance for r in gd.distanceResults), default=np.inf))
    m = float(margin) if d_end > 2 * margin else 0.5 * float(d_end)
    check = _Checker(model, gm, m, lower, upper)
    res = OmplResult(False, T, margin=m)
    res.time_build = time.perf_counter() - tb
    if not (check.valid_q(q0) and check.valid_q(q1)):
        res.message = f"start or goal invalid at margin {m:g} m"
        return res

    with _quiet(ou):
        ou.RNG.setSeed(int(seed) + 1)
        sp = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for k in range(n):
            bounds.setLow(k, float(lower[k]))
            bounds.setHigh(k, float(upper[k]))
        sp.setBounds(bounds)
        si = ob.SpaceInformation(sp)
        si.setStateValidityChecker(check)
        si.setStateValidityCheckingResolution(resolution / sp.getMaximumExtent())
        si.setup()
        a, b = si.allocState(), si.allocState()
        for k in range(n):
            a[k], b[k] = float(q0[k]), float(q1[k])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(a, b)
        pl = og.RRTConnect(si)
        pl.setProblemDefinition(pdef)
        pl.setup()
        t0 = time.perf_counter()
        status = pl.solve(float(plan_time))
        t1 = time.perf_counter()
        res.time_plan = t1 - t0
        if not pdef.hasExactSolution():
            res.message = f"RRTConnect: {status} in {plan_time:g} s"
            res.checks = check.checks
            return res
        path = pdef.getSolutionPath()
        res.raw = _states(path, n)
        simp = og.PathSimplifier(si)
        simp.reduceVertices(path)
        simp.partialShortcutPath(path)
        simp.reduceVertices(path)
        if bspline_steps:
            simp.smoothBSpline(path, int(bspline_steps))
        P = _states(path, n)
        t2 = time.perf_counter()
        res.time_simplify = t2 - t1
    P[0], P[-1] = q0, q1
    # drop repeated vertices (zero chord) before the chord-length spline
    keep = np.r_[True, np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-12]
    P = P[keep]
    if len(P) < 2:
        P = np.stack([q0, q1])
    c = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    if len(P) == 2:
        spline = CubicSpline(c, P, bc_type=((1, (P[1] - P[0]) / c[-1]), (1, (P[1] - P[0]) / c[-1])))
    else:
        spline = CubicSpline(c, P, axis=0)
    res.time_param = time.perf_counter() - t2
    res.simplified = P
    res.spline = spline
    res.length_u = float(c[-1])
    res.success = True
    res.checks = check.checks
    res.message = str(status)
    res.notes = {"raw_vertices": len(res.raw), "simplified_vertices": len(P),
                 "polyline_length": float(c[-1])}
    return res
