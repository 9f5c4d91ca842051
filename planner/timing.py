"""Optimal waypoint times: minimise J over the interior waypoint times T_1 … T_{N−1}.

The first and last times are fixed and the order is kept with a minimum segment
duration. J(T) is the optimal value of the direct method's discrete problem with a fixed
number of knot intervals per segment (the intervals stretch with their segment, so J is a
smooth function of T). Its derivative is taken by central finite differences of the
solved J (step ``fd_step`` × the total duration), each inner solve warm-started from the
nearest solved trajectory reparametrised to the new times (:func:`retimed_guess`):
on segment i, t_old = T°_i + (t − T_i)/r_i with r_i = (T°_{i+1} − T°_i)/(T_{i+1} − T_i), so
x(t) = x°(t_old), v = r_i v°, v' = r_i² v°' (averaged over the two sides at an interior
waypoint). The outer minimisation is SLSQP with the linear constraints
T_{i+1} − T_i ≥ d_min.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .direct import solve_direct
from .discretisation import Mesh
from .errors import ProblemError, SolverError
from .problem import Problem
from .trajectory import Trajectory


def retimed_guess(traj: Trajectory, problem: Problem, steps: np.ndarray) -> Trajectory:
    """``traj`` reparametrised piecewise linearly onto ``problem.times`` (same waypoints),
    as a trajectory on the mesh with ``steps`` intervals per segment."""
    old, new = traj.problem.times, problem.times
    mesh = Mesh.from_steps(new, steps)
    seg = np.clip(np.searchsorted(new, mesh.knots, side="right") - 1, 0, new.size - 2)
    r = np.diff(old) / np.diff(new)
    t_old = old[seg] + (mesh.knots - new[seg]) * r[seg]
    x, v, a, _ = traj.state(np.clip(t_old, old[0], old[-1]))
    scale = r[seg].copy()
    interior = mesh.waypoint_knots[1:-1]
    scale[interior] = 0.5 * (r[:-1] + r[1:])
    v = v * scale[:, None]
    a = a * (scale**2)[:, None]
    x[mesh.waypoint_knots] = problem.waypoints
    v[0], v[-1] = problem.v0, problem.vT
    return Trajectory(problem, mesh, x, v, a)


def optimize_waypoint_times(
    problem: Problem,
    dt: float = 0.01,
    min_duration: float | None = None,
    fd_step: float = 1e-5,
    max_iter: int = 50,
    tol: float = 1e-9,
    **options,
) -> Trajectory:
    """The direct method's solution at the interior waypoint times that minimise J.

    Args:
        dt: knot spacing [s] at the initial times (the number of intervals per segment is
            then kept).
        min_duration: shortest segment [s] (default max(2 dt, 5 % of the mean segment)).
        fd_step: finite-difference step relative to the total duration.
        max_iter: SLSQP iterations.
        tol: SLSQP's tolerance on J (relative to J at the initial times).
        **options: passed to the direct method (``tol``, ``max_iter``, ...).

    Returns:
        The trajectory at the optimal times: ``traj.waypoint_times`` holds them and
        ``traj.info.notes["timing"]`` the initial and final J and the number of solves.
    """
    times = problem.times
    N = problem.num_segments
    if N < 2:
        raise ProblemError("optimize_times: needs at least one interior waypoint (3 waypoints)")
    total = times[-1] - times[0]
    dmin = float(min_duration) if min_duration is not None else max(2 * dt, 0.05 * total / N)
    if dmin * N >= total:
        raise ProblemError(f"optimize_times: min_duration {dmin} s leaves no room in {total} s for {N} segments")
    steps = np.maximum(np.round(np.diff(times) / dt).astype(int), 2)
    inner = {"tol": 1e-11, "max_iter": 100, **{k: v for k, v in options.items() if k not in ("guess",)}}
    solved: dict[tuple, Trajectory] = {}
    first = solve_direct(problem, dt=dt, steps=steps, **inner)
    solved[tuple(times)] = first
    count = {"solves": 1}

    def solve_at(interior: np.ndarray) -> Trajectory:
        key = tuple(np.concatenate([[times[0]], interior, [times[-1]]]))
        hit = solved.get(key)
        if hit is not None:
            return hit
        pb = problem.with_times(np.array(key))
        near = min(solved.values(), key=lambda tr: float(np.sum((tr.problem.times - pb.times) ** 2)))
        traj = solve_direct(pb, dt=dt, steps=steps, guess=retimed_guess(near, pb, steps), **inner)
        count["solves"] += 1
        solved[key] = traj
        return traj

    scale = abs(first.cost) + 1e-300

    unconverged: dict[tuple, float] = {}

    def J(z):
        key = tuple(np.round(z, 15))
        if key in unconverged:
            return unconverged[key] / scale
        try:
            return solve_at(z).cost / scale
        except SolverError as exc:
            # a probe of SLSQP's line search far from the optimum (e.g. segments squeezed to
            # min_duration) whose inner solve ran out of iterations: the cost of its last
            # iterate, a feasible curve at those times, bounds the minimum J there from
            # above, and is far above the current J, so the line search backs off; the
            # returned optimum itself must converge (solve_at(res.x) below raises otherwise)
            history = exc.diagnostics.cost_history if exc.diagnostics is not None else []
            if not history or not np.isfinite(history[-1]):
                raise
            unconverged[key] = float(history[-1])
            return unconverged[key] / scale

    def dJ(z):
        h = fd_step * total
        g = np.empty(z.size)
        for i in range(z.size):
            e = np.zeros(z.size)
            e[i] = h
            g[i] = (J(z + e) - J(z - e)) / (2 * h)
        return g

    # T_{i+1} − T_i − d_min ≥ 0 for every segment, as A z + b ≥ 0
    A = np.zeros((N, N - 1))
    b = np.full(N, -dmin)
    for i in range(N):
        if i < N - 1:
            A[i, i] += 1.0
        else:
            b[i] += times[-1]
        if i > 0:
            A[i, i - 1] -= 1.0
        else:
            b[i] -= times[0]
    cons = {"type": "ineq", "fun": lambda z: A @ z + b, "jac": lambda z: A}
    try:
        res = minimize(J, times[1:-1].copy(), jac=dJ, method="SLSQP", constraints=[cons],
                       options={"maxiter": max_iter, "ftol": tol})
    except SolverError as exc:
        raise SolverError(f"optimize_times: an inner solve failed: {exc}", exc.diagnostics) from exc
    try:
        best = solve_at(res.x)
    except SolverError as exc:
        raise SolverError(f"optimize_times: the solve at the optimised times {res.x.tolist()} did not "
                          f"converge: {exc}", exc.diagnostics) from exc
    best.info.notes["timing"] = {
        "initial_times": times.tolist(),
        "initial_cost": first.cost,
        "cost": best.cost,
        "solves": count["solves"],
        "unconverged_probes": len(unconverged),
        "iterations": int(res.nit),
        "converged": bool(res.success),
        "message": str(res.message),
    }
    return best
