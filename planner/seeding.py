"""Collision-free initial guesses for robot problems, from a sampling-based planner (OMPL).

A local method is only as good as its start: in clutter the straight joint-space path
between two configurations crosses the furniture. :func:`sampled_seed` asks OMPL
(RRTConnect by default) for a collision-free path per segment (waypoint i → i+1, so the
intermediate waypoints are kept exactly), shortcuts and smooths it, times it over the
problem's segments and samples it at the mesh knots. :func:`seed_nodal_data` turns those
points into the direct method's nodal data (X, V, A) whose Hermite curve is itself
collision-free, and :func:`seeds` yields several seeds in different homotopy classes
(for ``explore``).

State space
    The joint tangent coordinates around the segment's start: ξ ∈ ℝ^nv with
    q(ξ) = pin.integrate(model, W_i, ξ). For revolute and prismatic joints this is just
    q − W_i, and the planning box is the joint limits shrunk by the JointSpace's limit
    barrier width (``space.limit_width``), so seeds never enter the barrier (widened to
    contain the waypoints when one of them lies in the barrier zone). For unbounded
    coordinates (continuous joints, free-flyer and planar bases, joints without URDF
    limits) the box is the segment's span ξ_goal = pin.difference(W_i, W_{i+1}) widened
    by a reach on both sides: :data:`REACH_ANGULAR` [rad] for rotations,
    :data:`REACH_LINEAR` [m] for translations.

Validity
    A state is valid when it is strictly inside the robot's joint limits and no geometry
    pair comes within ``margin`` [m]: the pairs and geometry of the optimiser's own
    :class:`~planner.robot_collision.RobotCollision` (robot meshes as their convex hulls,
    every moving geometry × every obstacle, the enabled self pairs), queried with one
    ``pin.computeCollisions`` call per state and coal's security margin (about 6x faster
    than the exact distances in Python; the final checks of :func:`seed_nodal_data` use
    the exact ``problem.space.collision(problem.obstacles)`` distances). If a waypoint of
    a segment is closer than 2·margin to an obstacle, that segment's margin is half that
    clearance. Motions are checked every :data:`RESOLUTION` (Euclidean norm in ξ, OMPL's
    discrete motion validator).

Simplification
    ``PathSimplifier.reduceVertices`` + ``partialShortcutPath`` (these bindings expose no
    ``shortcutPath``), then ``smoothBSpline``. Each candidate — smoothed, shortcut, raw —
    is checked again densely (every RESOLUTION along its polyline) and the first that
    passes is used.

Timing
    Along the polyline with the quintic time law w(t) = W·(10τ³ − 15τ⁴ + 6τ⁵),
    τ = (t − T_i)/(T_{i+1} − T_i) (zero velocity and acceleration at both waypoints), w a
    warped arc length (Euclidean in ξ, plus :data:`TURN_WEIGHT` × the share of the
    path's turning so far, so knots gather where the path turns); points at the segment's
    knots by linear interpolation along the polyline in ξ. The chords between consecutive
    knots (the curve the Hermite data degenerates to with zero knot derivatives) are
    checked; a chord that cuts a corner of the path and collides has its nearer knot moved
    onto that corner (the time law is warped locally), until every chord is clear; if
    that fails (too few knots for the path's corners), the next candidate path is tried.

Reproducibility
    ``seed=`` sets OMPL's RNG (``ompl.util.RNG.setSeed``, a value derived from (seed,
    segment)) before each query; every planner, sampler and simplifier is created after
    it and simplification is step-bounded (not timed), so the same seed gives the same
    points. ``seed=None`` draws fresh entropy.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import ProblemError, SolverDiagnostics, SolverError

__all__ = [
    "MIN_SEED_DISTANCE",
    "REACH_ANGULAR",
    "REACH_LINEAR",
    "RESOLUTION",
    "SegmentPath",
    "TURN_WEIGHT",
    "hermite_clearance",
    "plan_segments",
    "sampled_seed",
    "seed_nodal_data",
    "seeds",
    "time_paths",
]

#: Motion-check step [rad or m], Euclidean norm in the tangent coordinates.
RESOLUTION = 0.01
#: Unbounded rotational coordinates: the planning box is the segment's span ± this [rad].
REACH_ANGULAR = np.pi
#: Unbounded translational coordinates (free-flyer / planar bases, prismatic joints
#: without limits): the span ± this [m].
REACH_LINEAR = 1.0
#: seeds(): keep a seed only if its joint-space Hausdorff distance to every kept one
#: exceeds this [rad or m].
MIN_SEED_DISTANCE = 0.5

_LINEAR_KINDS = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
                 "JointModelTranslation")


# --------------------------------------------------------------------------- OMPL helpers
def _ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # pragma: no cover - ompl is a dependency
        raise ProblemError("seeding needs the ompl package (pip install ompl)") from exc
    return ob, og, ou


@contextlib.contextmanager
def _quiet(ou):
    """Silence OMPL's log (including setSeed's "random number generation already started"
    error, which is harmless here: every RNG user is created after the seed is set)."""
    previous = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


def _query(lo, hi, valid, start, goal, resolution: float, planner_cls, plan_time: float):
    """One OMPL query in the box [lo, hi] of ℝⁿ from ``start`` to ``goal``: states valid
    where ``valid(state)``, motions checked every ``resolution`` (in the space's units),
    ``planner_cls`` (an ompl.geometric planner) given ``plan_time`` [s]. Returns
    (SpaceInformation, ProblemDefinition, status); call it inside :func:`_quiet` after
    seeding OMPL's RNG."""
    ob = _ompl()[0]
    n = len(start)
    sp = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for k in range(n):
        bounds.setLow(k, float(lo[k]))
        bounds.setHigh(k, float(hi[k]))
    sp.setBounds(bounds)
    si = ob.SpaceInformation(sp)
    si.setStateValidityChecker(valid)
    si.setStateValidityCheckingResolution(resolution / sp.getMaximumExtent())
    si.setup()
    a, b = si.allocState(), si.allocState()
    for k in range(n):
        a[k] = float(start[k])
        b[k] = float(goal[k])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(a, b)
    pl = planner_cls(si)
    pl.setProblemDefinition(pdef)
    pl.setup()
    status = pl.solve(float(plan_time))
    return si, pdef, status


def _ompl_seed(seed, segment: int) -> int:
    """A positive 31-bit OMPL seed from (seed, segment) (OMPL ignores 0)."""
    ss = np.random.SeedSequence(None if seed is None else [int(seed), int(segment)])
    return int(ss.generate_state(1, np.uint32)[0] % (2**31 - 2)) + 1


# --------------------------------------------------------------------------- validity
def collision_geometry(problem) -> pin.GeometryModel:
    """pin.GeometryModel of the robot's collision geometry against the problem's obstacles,
    with the same pairs and geometry as the optimiser's RobotCollision (meshes replaced by
    their convex hulls, moving geometries × obstacles, the enabled self pairs), for
    pin.computeCollisions with a security margin: one C++ call per state, ~6x faster than
    RobotCollision's Python broad phase (the benchmarks' OMPL peer uses it too)."""
    import coal

    from .robot_collision import convex_hull
    from .shapes import coal_shape

    space = problem.space
    robot = space.robot
    gm = pin.GeometryModel()
    moving = []
    for gid, go in enumerate(robot.collision_model.geometryObjects):
        g = go.copy()
        if isinstance(g.geometry, coal.BVHModelBase):
            g.geometry = convex_hull(np.array(g.geometry.vertices(), dtype=float))
        gm.addGeometryObject(g)
        if int(g.parentJoint) != 0:
            moving.append(gid)
    obs = []
    for j, ob in enumerate(problem.obstacles):
        shape, M = coal_shape(ob, f"obstacles[{j}]")
        obs.append(gm.addGeometryObject(pin.GeometryObject(f"obstacle {j}", 0, 0, M, shape)))
    for g in moving:
        for o in obs:
            gm.addCollisionPair(pin.CollisionPair(int(g), int(o)))
    if space.self_collision:
        for a, b in robot.self_collision_pairs:
            gm.addCollisionPair(pin.CollisionPair(int(a), int(b)))
    return gm


def _collision_model(problem):
    """(GeometryModel, GeometryData) of :func:`collision_geometry`, cached on the problem."""
    gm = problem.derived("seeding.collision_model", collision_geometry)
    return gm, pin.GeometryData(gm)


class _Validity:
    """Validity of tangent coordinates ξ around ``origin``: strictly inside the joint limits
    and no geometry pair closer than ``margin`` (coal collision with that security margin
    on the optimiser's geometry). Callable on numpy arrays and on OMPL states."""

    def __init__(self, problem, origin: np.ndarray, margin: float):
        space = problem.space
        self.model = space.model
        self.data = self.model.createData()
        self.origin = np.asarray(origin, dtype=float)
        self.gm, self.gd = _collision_model(problem)
        self.npairs = len(self.gm.collisionPairs)
        for req in self.gd.collisionRequests:
            req.security_margin = float(margin)
        self.margin = float(margin)
        self.linear = bool(space.abelian and space.nq == space.nv)
        self.limit_q = space.limit_q
        self.lo = space.lower[space.limit_q]
        self.hi = space.upper[space.limit_q]
        self.n = space.nv
        self.checks = 0

    def q(self, xi: np.ndarray) -> np.ndarray:
        if self.linear:
            return self.origin + xi
        return pin.integrate(self.model, self.origin, xi)

    def free(self, q: np.ndarray) -> bool:
        """No pair closer than the margin at q."""
        self.checks += 1
        if self.npairs == 0:
            return True
        return not pin.computeCollisions(self.model, self.data, self.gm, self.gd, q, True)

    def valid_q(self, q: np.ndarray) -> bool:
        if self.limit_q.size:
            qb = q[self.limit_q]
            if np.any(qb <= self.lo) or np.any(qb >= self.hi):
                return False
        return self.free(q)

    def valid(self, xi: np.ndarray) -> bool:
        return self.valid_q(self.q(xi))

    def __call__(self, state) -> bool:
        """OMPL's StateValidityChecker callback. The planning box lies strictly inside
        the joint limits (see :func:`_box`), so only collisions are checked."""
        try:
            return self.free(self.q(np.array(state[0 : self.n], dtype=float)))
        except Exception:  # never let an exception cross into C++
            return False

    def segment_clear(self, a: np.ndarray, b: np.ndarray, include_start: bool = False) -> bool:
        """ξ-line a → b valid every RESOLUTION (b included, a if ``include_start``)."""
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / RESOLUTION)))
        for j in range(0 if include_start else 1, n + 1):
            if not self.valid(a + (j / n) * (b - a)):
                return False
        return True

    def polyline_clear(self, P: np.ndarray) -> bool:
        if not self.valid(P[0]):
            return False
        return all(self.segment_clear(P[j], P[j + 1]) for j in range(len(P) - 1))

    def chord_clear(self, space, qa: np.ndarray, qb: np.ndarray) -> bool:
        """The chart geodesic qa ⊕ s·(qb ⊖ qa), s ∈ (0, 1), valid every RESOLUTION."""
        d = pin.difference(self.model, qa, qb)
        n = max(1, int(np.ceil(np.linalg.norm(d) / RESOLUTION)))
        return all(self.valid_q(pin.integrate(self.model, qa, (j / n) * d)) for j in range(1, n))


def _reach(model) -> np.ndarray:
    """Per tangent coordinate: REACH_LINEAR for translations, REACH_ANGULAR otherwise."""
    r = np.full(model.nv, REACH_ANGULAR)
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        kind = j.shortname()
        s = slice(j.idx_v, j.idx_v + j.nv)
        if kind in _LINEAR_KINDS:
            r[s] = REACH_LINEAR
        elif kind == "JointModelFreeFlyer":
            r[j.idx_v : j.idx_v + 3] = REACH_LINEAR
        elif kind == "JointModelPlanar":
            r[j.idx_v : j.idx_v + 2] = REACH_LINEAR
    return r


def _box(space, qa: np.ndarray, qb: np.ndarray, goal: np.ndarray):
    """Bounds (lo, hi) in ξ around qa (see the module docstring)."""
    reach = _reach(space.model)
    lo = np.minimum(0.0, goal) - reach
    hi = np.maximum(0.0, goal) + reach
    iq, iv, w = space.limit_q, space.limit_v, space.limit_width
    if iq.size:
        lq = np.minimum(space.lower[iq] + w, np.minimum(qa[iq], qb[iq]))
        hq = np.maximum(space.upper[iq] - w, np.maximum(qa[iq], qb[iq]))
        lo[iv] = lq - qa[iq]
        hi[iv] = hq - qa[iq]
    return lo, hi


# --------------------------------------------------------------------------- planning
@dataclass
class SegmentPath:
    """A collision-free path of one segment, in tangent coordinates around its start.

    Attributes:
        segment: the segment index i (waypoints i → i+1).
        origin: waypoint i (nq,).
        candidates: polylines (m+1, nv) of ξ, best first (smoothed, shortcut, raw); each
            starts at 0 and ends at pin.difference(origin, waypoint i+1). ``points`` is
            the first.
        margin: the clearance [m] the path keeps.
        plan_time: OMPL planning time [s]; simplify_time: simplification and checks [s].
        checks: state validity checks made.
        verified: the first ``verified`` candidates were checked densely here (the others
            are checked when :func:`time_paths` falls back to them).
    """

    segment: int
    origin: np.ndarray
    candidates: list[np.ndarray]
    margin: float
    plan_time: float = 0.0
    simplify_time: float = 0.0
    checks: int = 0
    verified: int = 1
    notes: dict = field(default_factory=dict)

    @property
    def points(self) -> np.ndarray:
        return self.candidates[0]


def _check_space(problem):
    space = problem.space
    if not space.supports_world_shapes:  # a robot's collision geometry
        raise ProblemError(f"seeding: needs a robot problem (a JointSpace), got {space.name!r}")
    return space


def _states(path, n: int) -> np.ndarray:
    return np.array([[s[i] for i in range(n)] for s in path.getStates()], dtype=float)


def _plan_one(problem, i: int, seed, plan_time: float, margin: float, planner: str) -> SegmentPath:
    ob, og, ou = _ompl()
    space = problem.space
    W = problem.waypoints
    qa, qb = W[i], W[i + 1]
    n = space.nv
    goal = np.asarray(space.difference(qa, qb), dtype=float)
    rc = space.collision(problem.obstacles)
    d_end = min(float(np.min(rc.distances(q), initial=np.inf)) for q in (qa, qb))
    d_end = d_end if np.isfinite(d_end) else 1.0
    seg_margin = float(margin) if d_end > 2 * margin else 0.5 * d_end
    check = _Validity(problem, qa, seg_margin)
    for which, q in ((i, qa), (i + 1, qb)):
        if not check.valid_q(q):
            raise SolverError(
                f"no collision-free seed found for segment {i} (waypoints {i} → {i + 1}): "
                f"waypoint {which} is on a joint limit or within {seg_margin:g} m of a collision",
                SolverDiagnostics(method=f"seed/{planner}", message="invalid waypoint"),
            )
    lo, hi = _box(space, qa, qb, goal)
    t0 = time.perf_counter()
    if np.linalg.norm(goal) == 0.0 or check.segment_clear(np.zeros(n), goal):
        # the straight segment is clear: no query needed
        P = np.stack([np.zeros(n), goal])
        return SegmentPath(i, qa.copy(), [P], seg_margin, 0.0, time.perf_counter() - t0,
                           check.checks, 1, {"straight": True})
    cls = getattr(og, planner)
    with _quiet(ou):
        ou.RNG.setSeed(_ompl_seed(seed, i))
        si, pdef, status = _query(lo, hi, check, np.zeros(n), goal, RESOLUTION, cls, plan_time)
        t1 = time.perf_counter()
        if not pdef.hasExactSolution():
            raise SolverError(
                f"no collision-free seed found for segment {i} (waypoints {i} → {i + 1}) in "
                f"plan_time {plan_time:g} s ({planner}: {status}, margin {seg_margin:g} m, "
                f"{check.checks} state checks)",
                SolverDiagnostics(method=f"seed/{planner}", message=str(status)),
            )
        path = pdef.getSolutionPath()
        raw = _states(path, n)
        counts = {"plan": check.checks}
        simp = og.PathSimplifier(si)
        simp.reduceVertices(path)
        simp.partialShortcutPath(path)
        simp.reduceVertices(path)
        counts["shortcut"] = check.checks - sum(counts.values())
        short = _states(path, n)
        simp.smoothBSpline(path, 3)
        counts["smooth"] = check.checks - sum(counts.values())
        smooth = _states(path, n)
    # the ends exactly at the waypoints; the smoothed path checked densely again, the
    # others (fallbacks, which OMPL's motion validator accepted edge by edge) when used
    cands = []
    for P in (smooth, short, raw):
        P = P.copy()
        P[0], P[-1] = 0.0, goal
        cands.append(P)
    verified = 1
    if not check.polyline_clear(cands[0]):
        cands.pop(0)
        verified = 0
    counts["dense"] = check.checks - sum(counts.values())
    notes = {"status": str(status), "vertices": [len(c) for c in cands], "checks": counts}
    return SegmentPath(i, qa.copy(), cands, seg_margin, t1 - t0, time.perf_counter() - t1,
                       check.checks, verified, notes)


def plan_segments(problem, seed: int | None = 0, plan_time: float = 2.0, margin: float = 0.01,
                  planner: str = "RRTConnect") -> list[SegmentPath]:
    """One OMPL query per segment: collision-free paths (see the module docstring).

    A segment whose straight joint-space line is already clear gets that line (no query).

    Raises:
        SolverError: no solution for a segment within ``plan_time`` [s].
        ProblemError: not a robot problem, bad arguments.
    """
    _check_space(problem)
    og = _ompl()[1]
    if not isinstance(planner, str) or not isinstance(getattr(og, planner, None), type):
        raise ProblemError(
            f"planner: no OMPL geometric planner {planner!r} (e.g. 'RRTConnect', 'RRT', 'PRM')"
        )
    plan_time = float(plan_time)
    if not np.isfinite(plan_time) or plan_time <= 0:
        raise ProblemError(f"plan_time: expected a positive time [s], got {plan_time!r}")
    margin = float(margin)
    if not np.isfinite(margin) or margin < 0:
        raise ProblemError(f"margin: expected a distance >= 0 [m], got {margin!r}")
    return [_plan_one(problem, i, seed, plan_time, margin, planner)
            for i in range(problem.num_segments)]


# --------------------------------------------------------------------------- timing
def _quintic(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _along(P: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s on the polyline P (vertex arc lengths c)."""
    if c[-1] <= 0:
        return np.repeat(P[:1], len(s), axis=0)
    return np.stack([np.interp(s, c, P[:, k]) for k in range(P.shape[1])], axis=1)


#: Weight of the turning in the time law's warped length (see :func:`_warped_length`).
TURN_WEIGHT = 0.5


def _warped_length(P: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Warped length at the vertices of P: c/L + TURN_WEIGHT·(turning so far)/(total
    turning), each vertex's turning angle shared by its two edges. Knots evenly spaced in
    it (under the quintic law) gather where the path turns, so their chords follow it."""
    L = c[-1]
    if L <= 0:
        return np.zeros_like(c)
    e = np.diff(P, axis=0)
    n = np.linalg.norm(e, axis=1)
    u = e / np.maximum(n, 1e-300)[:, None]
    theta = np.zeros(len(P))
    if len(P) > 2:
        cosang = np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0)
        theta[1:-1] = np.where((n[:-1] > 0) & (n[1:] > 0), np.arccos(cosang), 0.0)
    edge_turn = 0.5 * (theta[:-1] + theta[1:])
    total = float(edge_turn.sum())
    inc = n / L
    if total > 1e-9:
        inc = inc + TURN_WEIGHT * edge_turn / total
    return np.concatenate([[0.0], np.cumsum(inc)])


def _time_segment(problem, mesh, sp: SegmentPath, P: np.ndarray, check: _Validity):
    """Points (knots of the segment, nq) along P with the quintic law, knots moved onto the
    corners their chords cut; None if no such placement clears every chord."""
    space = problem.space
    i = sp.segment
    a, b = int(mesh.waypoint_knots[i]), int(mesh.waypoint_knots[i + 1])
    T0, T1 = problem.times[i], problem.times[i + 1]
    tau = np.clip((mesh.knots[a : b + 1] - T0) / (T1 - T0), 0.0, 1.0)
    c = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    L = c[-1]
    w = _warped_length(P, c)
    s = np.interp(w[-1] * _quintic(tau), w, c) if w[-1] > 0 else np.zeros_like(tau)
    s[0], s[-1] = 0.0, L
    n_int = b - a
    linear = bool(space.abelian and space.nq == space.nv)
    inner = c[1:-1]
    tol = 1e-12 * max(L, 1.0)

    def points(sv):
        xi = _along(P, c, np.atleast_1d(sv))
        return space.integrate(np.broadcast_to(sp.origin, (len(xi), space.nq)), xi)

    Q = points(s)
    Q[0] = problem.waypoints[i]
    Q[-1] = problem.waypoints[i + 1]
    pending = list(range(n_int))
    budget = 4 * n_int + 16
    while pending:
        budget -= 1
        if budget < 0:
            return None
        k = pending.pop(0)
        inside = np.flatnonzero((inner > s[k] + tol) & (inner < s[k + 1] - tol)) + 1
        if linear and inside.size == 0:
            continue  # the chord is a piece of a checked edge
        if check.chord_clear(space, Q[k], Q[k + 1]):
            continue
        if inside.size == 0 or n_int < 2:
            return None
        # the corner farthest from the chord
        xa, xb = _along(P, c, s[k : k + 2])
        u = xb - xa
        uu = max(float(u @ u), 1e-300)
        dev = [np.linalg.norm((P[j] - xa) - ((P[j] - xa) @ u / uu) * u) for j in inside]
        j = int(inside[int(np.argmax(dev))])
        move_end = (c[j] - s[k] > s[k + 1] - c[j] and k + 1 < n_int) or k == 0
        m = k + 1 if move_end else k
        s[m] = c[j]
        Q[m] = points(s[m])[0]
        for kk in (m - 1, m):
            if 0 <= kk < n_int and kk not in pending:
                pending.append(kk)
        pending.sort()
    return Q


def time_paths(problem, mesh, paths: list[SegmentPath], margin: float | None = None) -> np.ndarray:
    """Points X (K, nq) at the mesh knots along the segment paths (see the module
    docstring, Timing); X[mesh.waypoint_knots] = waypoints exactly.

    Raises:
        SolverError: no candidate path of a segment can be placed on this mesh with clear
            chords (the mesh is too coarse for the path's corners).
    """
    space = _check_space(problem)
    K = mesh.knots.size
    X = np.empty((K, space.nq))
    for sp in paths:
        check = _Validity(problem, sp.origin, sp.margin if margin is None else margin)
        Q = None
        for c, P in enumerate(sp.candidates):
            if c >= sp.verified and not check.polyline_clear(P):
                continue
            Q = _time_segment(problem, mesh, sp, P, check)
            if Q is not None:
                break
        if Q is None:
            i = sp.segment
            raise SolverError(
                f"no collision-free seed found for segment {i} (waypoints {i} → {i + 1}): the "
                f"mesh's {mesh.waypoint_knots[i + 1] - mesh.waypoint_knots[i]} intervals cannot "
                "follow the planned path's corners",
                SolverDiagnostics(method="seed", message="mesh too coarse"),
            )
        a, b = mesh.waypoint_knots[sp.segment], mesh.waypoint_knots[sp.segment + 1]
        X[a : b + 1] = Q
    X[mesh.waypoint_knots] = problem.waypoints
    return X


def sampled_seed(problem, mesh, seed: int | None = 0, plan_time: float = 2.0, margin: float = 0.01,
                 planner: str = "RRTConnect") -> np.ndarray:
    """Collision-free points X (K, nq) at the mesh knots for a JointSpace problem, from OMPL.

    One query per segment (:func:`plan_segments`), timed and sampled by
    :func:`time_paths`. Every knot keeps a clearance > ``margin`` [m] (less near a
    waypoint closer than 2·margin to an obstacle) and every chord between consecutive
    knots is clear; X[mesh.waypoint_knots] = problem.waypoints exactly.

    Args:
        problem: a :class:`~planner.Problem` on a :class:`~planner.JointSpace`.
        mesh: the :class:`~planner.discretisation.Mesh` of the solve.
        seed: OMPL's RNG seed (same seed → same X); None for fresh entropy.
        plan_time: OMPL time budget [s] of each segment's query.
        margin: clearance [m] every seed state keeps from obstacles and self pairs.
        planner: an ``ompl.geometric`` planner name (RRTConnect, RRT, PRM, ...).

    Raises:
        SolverError: "no collision-free seed found for segment i (waypoints i → i+1) in
            plan_time s ...".
    """
    return time_paths(problem, mesh, plan_segments(problem, seed, plan_time, margin, planner))


# --------------------------------------------------------------------------- exploring
def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial.distance import directed_hausdorff

    return max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])


def _tangent_curves(problem, mesh, X: np.ndarray) -> list[np.ndarray]:
    """Per segment, the knots' tangent coordinates around the segment's start."""
    space = problem.space
    wk = mesh.waypoint_knots
    return [np.asarray(space.difference(problem.waypoints[i], X[wk[i] : wk[i + 1] + 1]))
            for i in range(problem.num_segments)]


def seeds(problem, mesh, count: int, seed: int | None = 0, plan_time: float = 2.0,
          margin: float = 0.01, planner: str = "RRTConnect",
          min_distance: float = MIN_SEED_DISTANCE, attempts: int | None = None,
          max_failures: int = 2) -> Iterator[np.ndarray]:
    """Up to ``count`` different seeds X (K, nq), for ``explore``.

    Attempt j is ``sampled_seed(problem, mesh, seed + j, ...)`` (fresh entropy if seed is
    None); a seed is kept only if, on some segment, the joint-space Hausdorff distance
    between its knots and those of every kept seed exceeds ``min_distance`` [rad or m]
    (knots in tangent coordinates around the segment's start). At most ``attempts``
    (default 3·count) attempts; the search stops after ``max_failures`` attempts that
    raised SolverError (each may cost a whole plan_time), and the first of those errors is
    re-raised if no seed at all was found.
    """
    count = int(count)
    attempts = 3 * count if attempts is None else int(attempts)
    kept: list[list[np.ndarray]] = []
    error = None
    failures = 0
    for j in range(attempts):
        if len(kept) >= count or failures >= max_failures:
            break
        s = None if seed is None else int(seed) + j
        try:
            X = sampled_seed(problem, mesh, s, plan_time, margin, planner)
        except SolverError as exc:
            error = error or exc
            failures += 1
            continue
        curves = _tangent_curves(problem, mesh, X)
        if any(max(_hausdorff(c, o) for c, o in zip(curves, other)) <= min_distance
               for other in kept):
            continue
        kept.append(curves)
        yield X
    if not kept and error is not None:
        raise error


# --------------------------------------------------------------------------- nodal data
_SAMPLES = 8


def _hermite_points(space, mesh, X, V, A, intervals: np.ndarray, samples: int) -> np.ndarray:
    """Points (len(intervals), samples + 1, nq) of the Hermite curve of (X, V, A) on the
    given intervals, at τ = 0, 1/samples, ..., 1 (as JointTranscription evaluates it)."""
    from .interpolation import chart_end_data

    k = np.asarray(intervals, dtype=int)
    tau = np.linspace(0.0, 1.0, samples + 1)
    xih, d1, s1 = chart_end_data(space, X[k], X[k + 1], V[k + 1], A[k + 1])
    B0 = mesh.basis(tau, order=0)[0][k]  # (m, Q, 6)
    data = np.stack([np.zeros_like(xih), V[k], A[k], xih, d1, s1], axis=1)  # (m, 6, n)
    return space.integrate(X[k][:, None, :], B0 @ data)


#: seed_nodal_data's repair keeps the Hermite curve this far [m] from every pair (the
#: final check asks for > 0).
_HERMITE_MARGIN = 1e-4


def _bad_intervals(problem, mesh, X, V, A, intervals, samples: int) -> np.ndarray:
    """The intervals whose fine-grid points leave the joint limits or come within
    _HERMITE_MARGIN of an obstacle or a self pair."""
    space = problem.space
    if len(intervals) == 0:
        return np.zeros(0, dtype=int)
    check = _Validity(problem, problem.waypoints[0], _HERMITE_MARGIN)
    x = _hermite_points(space, mesh, X, V, A, intervals, samples)
    bad = [k for r, k in enumerate(intervals) if not all(check.valid_q(q) for q in x[r])]
    return np.array(bad, dtype=int)


def hermite_clearance(problem, mesh, X, V, A, samples: int = _SAMPLES) -> dict:
    """The checks the solver makes, on a grid ``samples`` times finer than the knots:
    {"obstacles": transcription.clearance per obstacle (m), "self": the smallest
    self_clearance (m, inf without pairs), "limits": the smallest joint-limit margin}."""
    space = problem.space
    clr = space.transcription.clearance(problem, mesh, X, V, A, samples)
    x = _hermite_points(space, mesh, X, V, A, np.arange(mesh.num_intervals), samples)
    x = x.reshape(-1, space.nq)
    selfc = float(np.min(space.self_clearance(x))) if space.self_collision else np.inf
    lim = float(np.min(space.limit_margins(x))) if space.limit_q.size else np.inf
    return {"obstacles": np.asarray(clr), "self": selfc, "limits": lim}


def seed_nodal_data(problem, mesh, X, samples: int = _SAMPLES, verify: bool = True):
    """Nodal data (X, V, A) for the direct method from seed points X (K, nq), with a
    collision-free Hermite curve.

    V, A from :func:`planner.discretisation.nodal_from_points` (second-order finite differences),
    V = v0, vT and A = 0 at the ends. The Hermite curve is checked on a grid ``samples``
    times finer than the knots (joint limits, world and self pairs: the solver's
    ``transcription.clearance`` and ``self_clearance``); on an interval that fails, the
    derivatives at its interior knots are halved, then zeroed (the curve there becomes the
    chord between the knots, which :func:`sampled_seed` has checked), and the curve
    re-checked. The repair uses coal collision queries on the solver's geometry (a
    security margin of 0.1 mm); with ``verify`` (default) the result is then confirmed
    with the solver's own exact distances (:func:`hermite_clearance`: obstacle clearance
    and self clearance > 0, joint-limit margins > 0). The solver, which makes that check
    itself, may pass ``verify=False``.

    Raises:
        SolverError: the curve still collides (e.g. v0 or vT pushes the end intervals into
            an obstacle).
    """
    from .discretisation import nodal_from_points

    space = _check_space(problem)
    X = np.array(X, dtype=float)
    K = mesh.knots.size
    if X.shape != (K, space.nq):
        raise ProblemError(f"X: expected shape ({K}, {space.nq}), got {X.shape}")
    V0, A0 = nodal_from_points(space, mesh.knots, X)
    scale = np.ones(K)

    def data():
        V = V0 * scale[:, None]
        A = A0 * scale[:, None]
        V[0], V[-1] = problem.v0, problem.vT
        A[0] = A[-1] = 0.0
        return V, A

    V, A = data()
    todo = np.arange(mesh.num_intervals)
    clear = False
    for _ in range(8):  # scales 1, 1/2, 1/4, 0 and the neighbours they disturb
        bad = _bad_intervals(problem, mesh, X, V, A, todo, samples)
        if bad.size == 0:
            clear = True
            break
        knots = np.unique(np.concatenate([bad, bad + 1]))
        knots = knots[(knots > 0) & (knots < K - 1)]
        knots = knots[scale[knots] > 0]
        if knots.size == 0:
            break
        scale[knots] = np.where(scale[knots] > 0.3, 0.5 * scale[knots], 0.0)
        V, A = data()
        todo = np.unique(np.concatenate([knots - 1, knots]))
        todo = todo[(todo >= 0) & (todo < mesh.num_intervals)]
        todo = np.union1d(todo, bad)
    if verify:
        check = hermite_clearance(problem, mesh, X, V, A, samples)
        ok = bool(np.all(check["obstacles"] > 0) and check["self"] > 0 and check["limits"] > 0)
    else:
        check = {"obstacles": np.zeros(0), "self": np.nan, "limits": np.nan}
        ok = clear
    if not ok:
        raise SolverError(
            "seed: the Hermite curve through the seed points collides "
            f"(obstacle clearance {np.min(check['obstacles'], initial=np.inf):.3g} m, self "
            f"{check['self']:.3g} m, limit margin {check['limits']:.3g})",
            SolverDiagnostics(method="seed", message="hermite check"),
        )
    return X, V, A
