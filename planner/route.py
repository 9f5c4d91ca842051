"""Sampled routes round spheres: the fallback start for free bodies (issue 17).

Where pushing the obstacle-free curve out of the obstacles fails (:mod:`planner.push_out`:
a waypoint in a pocket between obstacles, or a chain of them across the path, where the
growing margin pushes knots out of one obstacle into the next), :func:`routed_points`
asks OMPL (RRTConnect) for a path of the body's position per segment (waypoint i → i+1,
so the waypoints are kept exactly) that stays ``clearance`` [m] off every sphere,
shortcuts and smooths it, and places the segment's knots along it with the quintic time
law of :mod:`planner.seeding` (zero speed at the waypoints, knots gathered where the path
turns). The orientation (SE(2), SE(3)) is kept from the given curve. Segments whose
knots' polyline is already clear of the spheres keep their points.

The state space is the position (ℝ², ℝ³, or the point itself on ℝⁿ), bounded by the
segment's box widened by max(1 m, the segment's length) plus the largest radius; a state
is valid when |p − c_j| > ρ_j + clearance for every sphere j, and motions are checked every
:data:`RESOLUTION` m. A moving sphere is replaced, for each segment, by the capsule its
ball sweeps during the segment's time window (a conservative static proxy, as the
robots' moving-sphere seed does: :meth:`planner.joint_space.JointSpace._moving_guess`);
forbidden orientations are left to the push-out that follows. ``seed`` fixes OMPL's RNG per
segment (:func:`planner.seeding._ompl_seed`), so the same problem gives the same start.
"""

from __future__ import annotations

import numpy as np

from .discretisation import Mesh
from .obstacles import Sphere, segment_distance
from .problem import Problem
from .seeding import _along, _ompl, _ompl_seed, _query, _quiet, _quintic, _states, _warped_length

#: Motion-check resolution of the routes [m].
RESOLUTION = 0.01
#: Clearance the routes keep from the spheres [m] (halved next to a waypoint that is closer).
CLEARANCE = 0.05
#: OMPL's time budget per segment [s].
PLAN_TIME = 1.0


def _capsules(problem: Problem, t0: float, t1: float):
    """The problem's spheres over the time window [t0, t1] [s since T_0] as capsules
    (C0 (S, d), C1 (S, d), radii (S,)): a static sphere's two ends coincide, a moving one is
    the capsule its ball sweeps in the window (a conservative static proxy: a route round it
    is clear of the sphere at every time of the window); None if there are no spheres."""
    sph = [ob for ob in problem.obstacles if isinstance(ob, Sphere)]
    if not sph:
        return None
    C0 = np.array([ob.center_at(t0) for ob in sph], dtype=float)
    C1 = np.array([ob.center_at(t1) for ob in sph], dtype=float)
    return C0, C1, np.array([ob.radius for ob in sph], dtype=float)


def _clearance(p: np.ndarray, S) -> np.ndarray:
    """Distance of points p (..., d) to the nearest capsule surface (S: :func:`_capsules`)."""
    C0, C1, R = S
    return np.min(segment_distance(p[..., None, :], C0, C1 - C0) - R, axis=-1)


def _polyline_clear(P: np.ndarray, S, clearance: float) -> bool:
    """True if the polyline P keeps ``clearance`` from every capsule S, sampled every RESOLUTION."""
    for a, b in zip(P[:-1], P[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / RESOLUTION)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        if np.min(_clearance(a + s * (b - a), S)) <= clearance:
            return False
    return True


def _route(a: np.ndarray, b: np.ndarray, S, clearance: float, seed, segment: int, plan_time: float = PLAN_TIME):
    """A polyline from a to b keeping ``clearance`` off the capsules S (OMPL RRTConnect,
    simplified), or None if none was found within ``plan_time`` [s]."""
    C0, C1, R = S
    if _polyline_clear(np.stack([a, b]), S, clearance):
        return np.stack([a, b])
    _, og, ou = _ompl()
    d = a.size
    reach = max(1.0, float(np.linalg.norm(b - a))) + float(R.max())
    lo, hi = np.minimum(a, b) - reach, np.maximum(a, b) + reach

    # (plain floats: OMPL calls it for every state and motion step, where numpy's
    # per-call overhead is most of the time)
    caps = []
    for c0, c1, r in zip(C0, C1, R):
        u = c1 - c0
        caps.append((tuple(float(x) for x in c0), tuple(float(x) for x in u), max(float(u @ u), 1e-300),
                     (float(r) + clearance) ** 2))
    dims = range(d)

    def valid(state) -> bool:
        p = [state[k] for k in dims]
        for c, u, uu, r2 in caps:
            s = min(1.0, max(0.0, sum((p[k] - c[k]) * u[k] for k in dims) / uu))
            if sum((p[k] - c[k] - s * u[k]) ** 2 for k in dims) <= r2:
                return False
        return True

    with _quiet(ou):
        ou.RNG.setSeed(_ompl_seed(seed, segment))
        si, pdef, _ = _query(lo, hi, valid, a, b, RESOLUTION, og.RRTConnect, plan_time)
        if not pdef.hasExactSolution():
            return None
        path = pdef.getSolutionPath()
        raw = _states(path, d)
        simp = og.PathSimplifier(si)
        simp.reduceVertices(path)
        simp.partialShortcutPath(path)
        simp.reduceVertices(path)
        short = _states(path, d)
        simp.smoothBSpline(path, 3)
        smooth = _states(path, d)
    for P in (smooth, short, raw):
        P = P.copy()
        P[0], P[-1] = a, b
        if _polyline_clear(P, S, 0.5 * clearance):
            return P
    return None


def routed_points(problem: Problem, mesh: Mesh, X: np.ndarray, seed=0, plan_time: float | None = None):
    """Points X with the position of each segment whose knots' polyline crosses a sphere
    (or a moving sphere's sweep over the segment) replaced by a sampled route round them
    (see the module docstring; OMPL's budget ``plan_time`` [s] per segment, default
    :data:`PLAN_TIME`); None if the problem has no spheres, or a segment has no route."""
    if _capsules(problem, 0.0, 0.0) is None:
        return None
    space = problem.space
    wk = np.asarray(mesh.waypoint_knots)
    P = np.array(space.position(X), dtype=float)
    W = np.array(space.position(X[wk]), dtype=float)
    for i in range(problem.num_segments):
        k0, k1 = int(wk[i]), int(wk[i + 1])
        S = _capsules(problem, problem.times[i] - problem.times[0], problem.times[i + 1] - problem.times[0])
        if _polyline_clear(P[k0:k1 + 1], S, 0.0):
            continue
        ends = float(min(_clearance(W[i], S), _clearance(W[i + 1], S)))
        if ends <= 0:
            return None  # a moving sphere's sweep covers a waypoint: no static route
        clearance = min(CLEARANCE, 0.5 * ends)
        route = _route(W[i], W[i + 1], S, clearance, seed, i, PLAN_TIME if plan_time is None else float(plan_time))
        if route is None:
            return None
        c = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
        w = _warped_length(route, c)
        t = mesh.knots[k0:k1 + 1]
        tau = (t - t[0]) / (t[-1] - t[0])
        # knots at the warped lengths of the quintic law, mapped back to arc lengths
        s = np.interp(_quintic(tau) * w[-1], w, c)
        P[k0:k1 + 1] = _along(route, c, s)
        P[k0], P[k1] = W[i], W[i + 1]
    return space.with_position(X.copy(), P)
