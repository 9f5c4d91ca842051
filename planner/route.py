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
:data:`RESOLUTION` m. Only static spheres are routed round (moving spheres and forbidden
orientations are left to the push-out that follows). ``seed`` fixes OMPL's RNG per
segment (:func:`planner.seeding._ompl_seed`), so the same problem gives the same start.
"""

from __future__ import annotations

import numpy as np

from .discretisation import Mesh
from .obstacles import Sphere
from .problem import Problem
from .seeding import _along, _ompl, _ompl_seed, _query, _quiet, _quintic, _states, _warped_length

#: Motion-check resolution of the routes [m].
RESOLUTION = 0.01
#: Clearance the routes keep from the spheres [m] (halved next to a waypoint that is closer).
CLEARANCE = 0.05
#: OMPL's time budget per segment [s].
PLAN_TIME = 1.0


def _spheres(problem: Problem):
    """(centres (S, d), radii (S,)) of the problem's static spheres, or None if there are
    none (the moving ones are left to the push-out that follows)."""
    sph = [ob for ob in problem.obstacles if isinstance(ob, Sphere) and not ob.moving]
    if not sph:
        return None
    return np.array([ob.center for ob in sph], dtype=float), np.array([ob.radius for ob in sph], dtype=float)


def _clearance(p: np.ndarray, C: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Distance of points p (..., d) to the nearest sphere surface."""
    return np.min(np.linalg.norm(p[..., None, :] - C, axis=-1) - R, axis=-1)


def _polyline_clear(P: np.ndarray, C: np.ndarray, R: np.ndarray, clearance: float) -> bool:
    """True if the polyline P keeps ``clearance`` from every sphere, sampled every RESOLUTION."""
    for a, b in zip(P[:-1], P[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / RESOLUTION)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        if np.min(_clearance(a + s * (b - a), C, R)) <= clearance:
            return False
    return True


def _route(a: np.ndarray, b: np.ndarray, C: np.ndarray, R: np.ndarray, clearance: float, seed, segment: int,
           plan_time: float = PLAN_TIME):
    """A polyline from a to b keeping ``clearance`` off the spheres (OMPL RRTConnect,
    simplified), or None if none was found within ``plan_time`` [s]."""
    if _polyline_clear(np.stack([a, b]), C, R, clearance):
        return np.stack([a, b])
    _, og, ou = _ompl()
    d = a.size
    reach = max(1.0, float(np.linalg.norm(b - a))) + float(R.max())
    lo, hi = np.minimum(a, b) - reach, np.maximum(a, b) + reach

    # (plain floats: OMPL calls it for every state and motion step, where numpy's
    # per-call overhead is most of the time)
    spheres = [(tuple(float(x) for x in c), (float(r) + clearance) ** 2) for c, r in zip(C, R)]
    dims = range(d)

    def valid(state) -> bool:
        p = [state[k] for k in dims]
        for c, r2 in spheres:
            if sum((p[k] - c[k]) ** 2 for k in dims) <= r2:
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
        if _polyline_clear(P, C, R, 0.5 * clearance):
            return P
    return None


def routed_points(problem: Problem, mesh: Mesh, X: np.ndarray, seed=0, plan_time: float | None = None):
    """Points X with the position of each segment whose knots' polyline crosses a sphere
    replaced by a sampled route round the static spheres (see the module docstring; OMPL's
    budget ``plan_time`` [s] per segment, default :data:`PLAN_TIME`); None if the problem
    has no static spheres, or a segment has no route."""
    sph = _spheres(problem)
    if sph is None:
        return None
    C, R = sph
    space = problem.space
    wk = np.asarray(mesh.waypoint_knots)
    P = np.array(space.position(X), dtype=float)
    W = np.array(space.position(X[wk]), dtype=float)
    for i in range(problem.num_segments):
        k0, k1 = int(wk[i]), int(wk[i + 1])
        if _polyline_clear(P[k0:k1 + 1], C, R, 0.0):
            continue
        ends = float(min(_clearance(W[i], C, R), _clearance(W[i + 1], C, R)))
        clearance = min(CLEARANCE, 0.5 * ends)
        route = _route(W[i], W[i + 1], C, R, clearance, seed, i, PLAN_TIME if plan_time is None else float(plan_time))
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
