"""The paper's numerical method, as a baseline: single shooting with symplectic Euler.

Bloch, Camarinha & Colombo simulate the boundary-value problem with "a shooting method and
a symplectic Euler discretization with h = 0.01". Here: the same first-order system as
:mod:`planner.integrators` (state x, v, w₂ = D²x, w₃ = D³x), stepped by
:func:`~planner.integrators.symplectic_euler_step` (first order) on the knots of
``Mesh.build(times, dt)``, from x(T_0) = x_0, v(T_0) = v0 and unknown w₂(T_0), w₃(T_0). At
each interior waypoint the integration continues with x, v, w₂ (continuity) and a new
unknown w₃(T_i⁺) (w₃ may jump there). The n(N+1) unknowns are fitted to the n(N+1)
conditions x(T_i) = x_i (i = 1..N) and v(T_N) = vT by damped Newton with a central-
difference Jacobian (all perturbations integrated at once).

The initial unknowns come from a coarse direct solution (``init="direct"``, default), are
zero (``init="zero"``) or are read from a given Trajectory. Observed: on the paper's SE(3)
example both inits converge (3-7 iterations) and the result is first-order accurate
(max point gap to the shooting extremal 0.068 at dt = 0.02, 0.033 at dt = 0.01,
0.016 at dt = 0.005); on the SO(3) forbidden-orientation example
(``models/so3_forbidden.toml``, 3 s, clearance 0.009 rad) it does not
converge from any of these inits (zero: the flow blows up; direct: Newton stalls at end
errors 0.9-6), where multiple shooting converges in 2 iterations.
"""

from __future__ import annotations

import time

import numpy as np

from .direct import internal_waypoints, solve_direct
from .discretisation import Mesh
from .errors import ProblemError, SolverDiagnostics, SolverError
from .integrators import body_acceleration, symplectic_euler_step
from .problem import Problem
from .progress import report
from .trajectory import SolverInfo, Trajectory


def _shoot(problem: Problem, mesh: Mesh, W: np.ndarray, U: np.ndarray, keep: bool = False):
    """Integrate from the unknowns U (B, N+1, n): U[:, 0] = w₂(0), U[:, 1+i] = w₃ at the
    start of segment i. Returns the conditions F (B, N+1, n) and, if keep, the states."""
    space = problem.space
    n = space.dim
    B = U.shape[0]
    N = problem.num_segments
    wk = mesh.waypoint_knots
    moving = any(ob.moving for ob in problem.obstacles)
    x = np.broadcast_to(W[0], (B,) + space.point_shape).copy()
    z = np.zeros((B, 3, n))
    z[:, 0] = problem.v0
    z[:, 1] = U[:, 0]
    F = np.zeros((B, N + 1, n))
    Xs, Zs = ([x], [z.copy()]) if keep else (None, None)
    for i in range(N):
        z[:, 2] = U[:, 1 + i]
        if keep:
            Zs[-1] = z.copy()
        for k in range(wk[i], wk[i + 1]):
            x, z = symplectic_euler_step(problem, x, z, mesh.h[k], mesh.knots[k] - problem.times[0] if moving else None)
            if keep:
                Xs.append(x)
                Zs.append(z.copy())
        F[:, i] = space.difference(np.broadcast_to(W[i + 1], x.shape), x)
    F[:, N] = z[:, 0] - problem.vT
    if keep:
        return F, np.stack(Xs, axis=1), np.stack(Zs, axis=1)
    return F, None, None


def _initial_unknowns(problem: Problem, mesh: Mesh, init, dt: float):
    n = problem.space.dim
    N = problem.num_segments
    if isinstance(init, str) and init == "zero":
        return np.zeros((N + 1, n))
    if isinstance(init, Trajectory):
        guess = init
    elif isinstance(init, str) and init == "direct":
        guess = solve_direct(problem, dt=max(dt, float(np.min(np.diff(problem.times))) / 8))
    else:
        raise ProblemError(f"init: expected 'direct', 'zero' or a Trajectory, got {init!r}")
    from .shooting import third_derivative

    T = problem.times
    side = np.ones(N)
    w2 = guess.state(T[:1])[3][0]
    w3 = third_derivative(problem, guess, T[:-1], side)
    return np.concatenate([w2[None], w3], axis=0)


def solve_paper(
    problem: Problem,
    dt: float = 0.01,
    max_iter: int = 50,
    verbose: bool = False,
    tol: float = 1e-10,
    init="direct",
    fd_step: float = 1e-7,
    **_,
) -> Trajectory:
    """Solve ``problem`` by the paper's method (single shooting, symplectic Euler, step dt).

    Args:
        dt: step [s] (each segment gets round(T_i/dt) ≥ 2 equal steps).
        max_iter: Newton iteration limit.
        verbose: print one line per iteration (:func:`planner.progress.report`).
        tol: convergence when max |end conditions| ≤ tol.
        init: "direct" (coarse direct solution), "zero", or a Trajectory.
        fd_step: central-difference step for the Jacobian.

    Raises:
        SolverError: Newton does not converge (diagnostics: iterations, residual).
    """
    t_start = time.perf_counter()
    space = problem.space
    n = space.dim
    N = problem.num_segments
    mesh = Mesh.build(problem.times, dt)
    W = internal_waypoints(problem)
    U = _initial_unknowns(problem, mesh, init, dt)
    p = U.size
    with np.errstate(all="ignore"):
        F = _shoot(problem, mesh, W, U[None])[0][0]
    res = float(np.max(np.abs(F)))
    hist = [res]
    it = 0
    converged = res <= tol
    with np.errstate(all="ignore"):
        for it in range(1, max_iter + 1):
            if converged or not np.isfinite(res):
                it -= 1
                break
            E = np.eye(p).reshape(p, N + 1, n) * fd_step * (1 + np.abs(U))[None]
            Ub = np.concatenate([U[None] + E, U[None] - E])
            Fb, _, _ = _shoot(problem, mesh, W, Ub)
            Jac = ((Fb[:p] - Fb[p:]).reshape(p, -1) / (2 * fd_step * (1 + np.abs(U)).reshape(-1))[:, None]).T
            if not np.all(np.isfinite(Jac)):
                break
            try:
                step = np.linalg.solve(Jac, -F.reshape(-1)).reshape(U.shape)
            except np.linalg.LinAlgError:
                step = np.linalg.lstsq(Jac, -F.reshape(-1), rcond=None)[0].reshape(U.shape)
            alpha, accepted = 1.0, False
            while alpha >= 1e-4:
                Un = U + alpha * step
                Fn = _shoot(problem, mesh, W, Un[None])[0][0]
                rn = float(np.max(np.abs(Fn)))
                if np.isfinite(rn) and rn < res:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                break
            U, F, res = Un, Fn, rn
            hist.append(res)
            report("paper", it, f"[paper] it {it:3d}  max end error = {res:.3e}  alpha = {alpha:g}",
                   residual=res, alpha=alpha, verbose=verbose)
            converged = res <= tol
        else:
            it = max_iter
    diag = SolverDiagnostics("paper", it, res, [], "")
    if not converged:
        diag.message = "not converged"
        raise SolverError(
            f"paper method (single shooting, symplectic Euler) did not converge: max end error "
            f"{res:.3e} after {it} iterations (history {['%.1e' % r for r in hist[-5:]]})",
            diag,
        )
    _, Xs, Zs = _shoot(problem, mesh, W, U[None], keep=True)
    X, Z = Xs[0], Zs[0]
    A = body_acceleration(problem, Z)
    info = SolverInfo(
        method="paper",
        iterations=it,
        residual=res,
        cost_history=[],
        solve_time=time.perf_counter() - t_start,
        converged=True,
        notes={"init": init if isinstance(init, str) else "given", "residual_history": hist,
               "scheme": "symplectic Euler (first order)", "unknowns": int(p)},
    )
    traj = Trajectory(problem, mesh, X, Z[:, 0], A, info)
    info.cost_history = [traj.cost]
    return traj
