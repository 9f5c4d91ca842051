"""Collision-free starts by pushing a curve out of the obstacles (issue 17).

Where the obstacle-free solution (or a level's resampled curve) crosses an obstacle,
:func:`collision_free_guess` moves the knots inside each inflated obstacle onto an arc
round it, rebuilds the velocities from the points (:func:`planner.discretisation.
nodal_from_points`) and repeats with a margin ×1.5 larger until the curve is clear at its
quadrature points and on a grid 8 times finer than the knots.

The arc (:func:`_arc_offsets`): a point keeps its coordinate along the path (clipped to
±0.95 of the radius) and goes across it, to the side of the pass's summed offset. A
sphere is inflated to √(ρ_m² + s²/4) at a knot whose longer chord is s (ρ_m = ρ(1 +
margin)), so that an obstacle between two knots is caught and the chord between the
pushed knots clears it. A forbidden orientation Q (the cone |Log(QᵀR)| < ρ) is the ball
|φ| < ρ in the chart φ = Log(QᵀR), where the path's tangent is dφ/dt = J_r(φ)⁻¹ω.

Fallbacks where the rounds fail: (1) the same rounds with each pass through a cluster of
spheres whose inflated balls overlap sent round the whole cluster on one side
(:func:`_cluster_sides`; alone, the passes through a chain of obstacles across the path
go to alternate sides and are pushed from one obstacle into the next); (2) a sampled
route round the spheres for each crossing segment (:mod:`planner.route`, OMPL), from
which the rounds start again (a waypoint in a pocket between obstacles). The fallbacks
act only where the rounds fail, so every start the rounds build is unchanged.
Figures: benchmarks/results/stress.md.
"""

from __future__ import annotations

import numpy as np

from .discretisation import Mesh, evaluate_curve, fine_clearance, nodal_from_points
from .errors import SolverDiagnostics, SolverError
from .groups import so3_exp, so3_log, so3_right_jacobian_inv
from .obstacles import ForbiddenOrientation, Sphere
from .problem import Problem
from .route import routed_points


def _push_out(problem: Problem, X: np.ndarray, margin: float, tangent: np.ndarray, sides=None, t=None,
              clusters: bool = False):
    """Move points out of (inflated) obstacles.

    Sphere: positions inside are moved onto the inflated sphere, sideways to the path
    (the component of p − c across the path tangent, :func:`_arc_offsets`; each run of
    consecutive knots inside, one pass of the path, to one side); ``sides[j] =
    −1`` mirrors the detour around obstacle j to the other side. ForbiddenOrientation: the
    same in the chart φ = Log(QᵀR) at Q, where the cone is the ball |φ| < ρ and the path's
    tangent is dφ/dt = J_r(φ)⁻¹ω (a push along the geodesic away from Q instead sent the
    knots of a path passing near Q to opposite sides: no collision-free start on some
    random problems).
    """
    space = problem.space
    sides = sides or {}
    X = X.copy()
    moved = np.zeros(X.shape[0], dtype=bool)
    cluster_side = _cluster_sides(problem, X, margin, tangent) if clusters else {}
    for j, ob in enumerate(problem.obstacles):
        if isinstance(ob, Sphere):
            # the centre at each knot's time t (a moving sphere is avoided where it is then)
            c = np.broadcast_to(ob.center_at(t), X.shape[:1] + ob.center.shape)
            d = space.position(X) - c
            # the inflated ball, grown to each knot's spacing s (the longer of its two chords):
            # a chord of length s passes within ρ of c only if an end is within √(ρ² + s²/4),
            # and ends on a ball of that radius, ±s/2 along the path, leave it ρ clear (an
            # obstacle smaller than the knot spacing, between two knots, is not missed)
            chord = np.linalg.norm(np.diff(d, axis=0), axis=-1)  # (in a moving sphere's frame)
            spacing = np.maximum(np.append(chord, 0.0), np.insert(chord, 0, 0.0))
            rads = np.hypot(ob.radius * (1 + margin), 0.5 * spacing)
            inside = np.nonzero(np.linalg.norm(d, axis=-1) < rads)[0]
            if inside.size == 0:
                continue
            # the path's tangent relative to the sphere (a moving one is passed around in its
            # own frame, where the centre is fixed and the path moves with p' − c')
            T = np.einsum("...ij,...j->...i", space.position_jacobian(X), tangent)[inside] - ob.velocity
            # (a moving sphere: one side for every knot, the relative path crosses the centre's line)
            newp = np.empty_like(d[inside])
            for r in _runs(inside):  # each pass of the path through the ball: one side
                side = cluster_side.get(j)
                side = None if side is None or not np.all(np.isfinite(side[inside[r][0]])) else side[inside[r][0]]
                newp[r] = c[inside[r]] + _arc_offsets(d[inside[r]], T[r], rads[inside[r]], ob.radius, ob.moving,
                                                      sides.get(j, 1) < 0, side)
            X[inside] = space.with_position(X[inside], newp)
            moved[inside] = True
        elif isinstance(ob, ForbiddenOrientation):
            R = space.rotation(X)
            phi = so3_log(np.einsum("ji,...jk->...ik", ob.Q, R))
            ang = np.linalg.norm(phi, axis=-1)
            lim = ob.radius + margin * max(ob.radius, 0.3)
            inside = np.nonzero(ang < lim)[0]
            if inside.size == 0:
                continue
            T = _chart_velocity(space, phi[inside], tangent[inside])
            newphi = np.empty_like(T)
            for r in _runs(inside):
                newphi[r] = _arc_offsets(phi[inside[r]], T[r], lim, max(ob.radius, 0.3), False, sides.get(j, 1) < 0)
            X[inside] = space.with_rotation(X[inside], ob.Q @ so3_exp(newphi))
            moved[inside] = True
    return X, moved


def _cluster_sides(problem: Problem, X: np.ndarray, margin: float, tangent: np.ndarray) -> dict:
    """Static spheres whose inflated balls overlap (radius ρ(1 + margin)) form a cluster; a
    pass of the path through a cluster (a run of consecutive knots inside any of its
    balls) goes round all of them on one side: {sphere index: (K, m) array, the side for
    the knots of each pass (the summed offset across the path from the cluster's centre),
    NaN elsewhere}."""
    space = problem.space
    js = [j for j, ob in enumerate(problem.obstacles) if isinstance(ob, Sphere) and not ob.moving]
    if len(js) < 2:
        return {}
    C = np.array([problem.obstacles[j].center for j in js])
    R = np.array([problem.obstacles[j].radius for j in js]) * (1 + margin)
    parent = list(range(len(js)))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    D = np.linalg.norm(C[:, None] - C[None], axis=-1)
    for a in range(len(js)):
        for b in range(a):
            if D[a, b] < R[a] + R[b]:
                parent[root(a)] = root(b)
    groups: dict = {}
    for a in range(len(js)):
        groups.setdefault(root(a), []).append(a)
    p = space.position(X)
    T = np.einsum("...ij,...j->...i", space.position_jacobian(X), tangent)
    Tn = T / np.maximum(np.linalg.norm(T, axis=-1, keepdims=True), 1e-12)
    out = {}
    for members in groups.values():
        if len(members) < 2:
            continue
        chord = np.linalg.norm(np.diff(p, axis=0), axis=-1)
        spacing = np.maximum(np.append(chord, 0.0), np.insert(chord, 0, 0.0))
        inside = np.zeros(X.shape[0], dtype=bool)
        for a in members:
            inside |= np.linalg.norm(p - C[a], axis=-1) < np.hypot(R[a], 0.5 * spacing)
        idx = np.nonzero(inside)[0]
        if idx.size == 0:
            continue
        centre = np.average(C[members], axis=0, weights=R[members] ** 2)
        side = np.full(p.shape, np.nan)
        for r in _runs(idx):
            k = idx[r]
            d = p[k] - centre
            dperp = d - np.sum(d * Tn[k], axis=-1, keepdims=True) * Tn[k]
            side[k] = np.sum(dperp, axis=0)
        for a in members:
            out[js[a]] = side
    return out


def _runs(inside: np.ndarray) -> list[np.ndarray]:
    """Positions in ``inside`` (sorted knot indices) of its runs of consecutive knots: the
    separate passes of the path through one obstacle."""
    return np.split(np.arange(inside.size), np.nonzero(np.diff(inside) > 1)[0] + 1)


def _chart_velocity(space, phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """dφ/dt = J_r(φ)⁻¹ω of φ = Log(QᵀR) along a curve with body velocity v (its angular part
    ω, the space's ``rotation_slice``; R' = Rω̂), batched."""
    return np.einsum("...ij,...j->...i", so3_right_jacobian_inv(phi), v[..., space.rotation_slice])


def _arc_offsets(d: np.ndarray, T: np.ndarray, rad: float | np.ndarray, scale: float, one_side: bool,
                 flip: bool, side: np.ndarray | None = None) -> np.ndarray:
    """Offsets (k, m) from a ball's centre, on its surface of radius ``rad`` (one, or one per
    point), for points at offsets ``d`` inside it that a path crosses with tangents ``T``
    (k, m): the same coordinate along the path (clipped to ±0.95 rad: an arc over the
    ball), across it in the direction of each point's perpendicular offset, mirrored onto
    the side of their sum where it points away from it (one pass of the path: one detour on
    one side; a direction across the mean tangent where the path runs through the centre;
    the summed direction for every point if ``one_side``), all mirrored if ``flip``.
    ``scale``: the length below which an offset counts as zero (times 1e-6)."""
    Tn = T / np.maximum(np.linalg.norm(T, axis=-1, keepdims=True), 1e-12)
    along = np.sum(d * Tn, axis=-1, keepdims=True)
    dperp = d - along * Tn
    ref = np.sum(dperp, axis=0) if side is None else side
    if np.linalg.norm(ref) < 1e-6 * scale * d.shape[0]:
        # the path runs through the centre: a direction across the mean tangent
        t = np.sum(Tn, axis=0)
        ref = _across(t / max(np.linalg.norm(t), 1e-12))
    ref = ref / np.linalg.norm(ref)
    u = np.where(np.linalg.norm(dperp, axis=-1, keepdims=True) > 1e-6 * scale, dperp, ref)
    # one side for the run: a point whose own offset points away from the summed one (a path
    # that crosses near the centre while it turns) is mirrored onto that side
    away = (u @ ref) < 0
    u[away] -= 2 * (u[away] @ ref)[:, None] * ref
    if one_side:
        u = np.broadcast_to(ref, dperp.shape)
    if flip:
        u = u - 2 * (u @ ref)[:, None] * ref
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    # across each point's own tangent (ref, or the mirror, need not be where the tangents
    # turn), so that along·Tn + √(rad² − along²)·u lies on the ball
    u = u - np.sum(u * Tn, axis=-1, keepdims=True) * Tn
    short = np.linalg.norm(u, axis=-1) < 1e-6
    if np.any(short):  # u along the tangent: any direction across it
        u[short] = _across(Tn[short])
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    rad = np.asarray(rad, dtype=float)[..., None] if np.ndim(rad) else rad
    along = np.clip(along, -0.95 * rad, 0.95 * rad)
    return along * Tn + np.sqrt(rad**2 - along**2) * u


def _across(t: np.ndarray) -> np.ndarray:
    """A direction perpendicular to each unit vector t (..., m): the coordinate axis least
    aligned with it, less its component along t (nonzero: that axis is at most 1/√m along t)."""
    e = np.eye(t.shape[-1])[np.argmin(np.abs(t), axis=-1)]
    return e - np.sum(e * t, axis=-1, keepdims=True) * t


def _point_velocities(problem: Problem, mesh: Mesh, X, A):
    """(V, A) at the knots from the points X (:func:`nodal_from_points`), with the problem's
    end velocities and A's end values."""
    V, Af = nodal_from_points(problem.space, mesh.knots, X)
    V[0], V[-1] = problem.v0, problem.vT
    Af[0], Af[-1] = A[0], A[-1]
    return V, Af


def _pushed(problem: Problem, mesh: Mesh, X, V, A, max_rounds: int, sides, clusters: bool = False):
    """The push-out rounds of :func:`collision_free_guess` (``clusters``: passes through
    overlapping inflated spheres go round them on one side): (X, V, A) clear, or None."""
    wk = mesh.waypoint_knots
    X = X.copy()
    margin = 0.25
    for rounds in range(max_rounds):
        ev = evaluate_curve(problem, mesh, X, V, A)
        clear = fine_clearance(problem, mesh, X, V, A, 8)
        if ev.feasible and np.all(clear > 0):
            return X, V, A
        # the side choice mirrors the first detour only; later rounds keep that side
        Xp, _ = _push_out(problem, X, margin, V, sides if rounds == 0 else None, mesh.knots - problem.times[0],
                          clusters)
        Xp[wk] = X[wk]  # the waypoints stay
        X = Xp
        V, A = _point_velocities(problem, mesh, X, A)
        margin *= 1.5
    return None


def collision_free_guess(problem: Problem, mesh: Mesh, X, V, A, max_rounds: int = 8, sides=None, seed=0,
                         plan_time=None, **_):
    """Repair nodal data whose curve crosses an obstacle: push the offending knots out of
    the inflated obstacles (:func:`_push_out`) and rebuild the velocities from the points,
    in rounds with a margin ×1.5 larger each. Where that fails (a chain of obstacles
    across the path, whose passes go to alternate sides and are pushed from one obstacle
    into the next), the rounds start again with the passes through overlapping inflated
    spheres sent round them on one side (:func:`_cluster_sides`); where that fails too (a
    waypoint in a pocket between obstacles), the segments that cross get a sampled route
    round the spheres (:func:`planner.route.routed_points`, OMPL; ``seed`` fixes it,
    ``plan_time`` bounds each query) and
    the rounds start again from there. Returns nodal data whose curve is clear at every
    quadrature point and on a grid 8 times finer than the knots.
    ``sides``: {obstacle index: ±1}, −1 mirrors the detour around that obstacle (see
    :func:`_push_out`; not for the fallbacks)."""
    out = _pushed(problem, mesh, X, V, A, max_rounds, sides)
    if out is None:
        out = _pushed(problem, mesh, X, V, A, max_rounds, None, clusters=True)
    if out is None:
        Xr = routed_points(problem, mesh, X, seed, plan_time)
        if Xr is not None:
            out = _pushed(problem, mesh, Xr, *_point_velocities(problem, mesh, Xr, A), max_rounds, None, clusters=True)
    if out is not None:
        return out
    raise SolverError(
        "could not build a collision-free initial guess; give one with guess=",
        SolverDiagnostics(method="direct", message="guess repair failed"),
    )
