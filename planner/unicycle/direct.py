"""The unicycle's direct method (the default): banded SQP, time linear in the knots.

The discrete problem is that of :mod:`planner.unicycle.banded` (knot poses and Hermite
(u, ω) data, one defect x_{k+1} = x_k ∘ ∫(u, 0, ω) per knot interval): minimise J(z)
subject to c(z) = 0, the waypoint poses and the end velocities fixed. SQP
(:func:`banded_sqp`): each step solves the KKT system [H Gᵀ; G 0](d, μ) = −(∇J, c), with H the
exact Hessian of the Lagrangian J + μᵀc when the step has positive curvature dᵀHd > 0 and
descends the ℓ1 merit function J + ρ|c|₁, else the Gauss–Newton Hessian of J; the line
search rejects any step putting a quadrature point inside a disk. With the multipliers
interleaved between the knots the KKT matrix is banded and is solved by LAPACK's banded
LU (:func:`_banded_kkt_solve`): time linear in the knots (paper example: 0.2 s at
dt = 0.01, 1.4 s at dt = 0.001). Below dt = 0.04 s the solve is two-level: a coarse solve,
then Newton on the fine mesh from the coarse curve and its defect multipliers (costates,
independent of the mesh). The returned curve integrates from the left knot's pose, so its
velocity is (u, 0, ω) at every t (vy ≡ 0) and the defects are at round-off (~1e-15).
"""

from __future__ import annotations

import time

import numpy as np
from scipy import sparse

from ..discretisation import Mesh
from ..errors import SolverDiagnostics, SolverError
from ..problem import Problem
from .banded import _LDR, _LDU, BandedLayout, _banded_evaluate
from .guess import (
    COARSE_DT,
    _banded_from_trajectory,
    _knot_guess,
    _winding_targets,
    first_feasible_guess,
    targets_from_guess,
)
from .quadrature import wrap
from .space import check_unicycle_problem
from .linesearch import merit_line_search
from .trajectory import DirectUnicycleTrajectory, UnicycleSolverInfo, check_clearance


def _kkt_order(lay: BandedLayout) -> np.ndarray:
    """Permutation of the KKT unknowns (free variables, then the 3M defect multipliers)
    that interleaves each interval's multipliers between its two knots: the KKT matrix is
    then banded with half-bandwidths ≈ 2 knot blocks."""
    if getattr(lay, "_kkt_perm", None) is None:
        knot = np.repeat(np.arange(lay.K), np.diff(np.append(lay.start, lay.nz)))[lay.free].astype(float)
        defect = np.repeat(np.arange(lay.M), 3) + 0.5
        lay._kkt_perm = np.argsort(np.concatenate([knot, defect]), kind="stable")
    return lay._kkt_perm


def banded_kkt_step(Hs, Gs, gs, cs, perm=None):
    """:func:`_banded_kkt_solve`; if the KKT matrix is singular (the defect Jacobian loses
    rank at rest: a nonholonomic system cannot move sideways to first order), again with
    −1e-12·I in the multiplier block (a least-squares-like multiplier)."""
    try:
        return _banded_kkt_solve(Hs, Gs, gs, cs, perm)
    except (RuntimeError, np.linalg.LinAlgError):
        return _banded_kkt_solve(Hs, Gs, gs, cs, perm, delta=1e-12)


def _banded_kkt_solve(Hs, Gs, gs, cs, perm=None, delta=0.0):
    """Solve [Hs Gsᵀ; Gs 0] (d, ν) = (−gs, −cs). With ``perm`` (:func:`_kkt_order`) the
    permuted matrix is banded and is solved by LAPACK's banded LU with partial pivoting
    (gbsv: O(knots · bandwidth²)); otherwise by sparse LU (SuperLU)."""
    n = Hs.shape[0]
    Kkt = sparse.bmat([[Hs, Gs.T], [Gs, -delta * sparse.identity(Gs.shape[0]) if delta else None]], format="csr")
    rhs = np.concatenate([-gs, -cs])
    if perm is None:
        from scipy.sparse.linalg import splu

        sol = splu(Kkt.tocsc()).solve(rhs)
    else:
        from scipy.linalg import solve_banded

        C = Kkt[perm][:, perm].tocoo()
        lo = int(np.max(C.row - C.col))
        up = int(np.max(C.col - C.row))
        ab = np.zeros((lo + up + 1, C.shape[0]))
        np.add.at(ab, (up + C.row - C.col, C.col), C.data)
        sol = np.empty_like(rhs)
        sol[perm] = solve_banded((lo, up), ab, rhs[perm], overwrite_ab=True, check_finite=False)
    return sol[:n], sol[n:]


def banded_sqp(lay: BandedLayout, z, tol=1e-9, max_iter=100, verbose=False, mu0=None):
    """SQP on the banded discrete problem (same strategy as :func:`sqp`): Newton–KKT steps
    with the exact Hessian of the Lagrangian when the step has positive curvature and descends
    the merit function (see the module docstring), else the Gauss–Newton Hessian; ℓ1 merit;
    line search rejecting quadrature points inside a disk. Returns (z, info, μ)."""
    fr = lay.free
    mu = mu0
    ev = _banded_evaluate(lay, z, derivatives=True, mu=mu)
    if not ev.feasible:
        raise SolverError(
            "unicycle direct: the initial guess enters an obstacle",
            SolverDiagnostics(method="unicycle direct", message="infeasible start"),
        )
    pose = np.zeros(lay.nz, bool)
    pose[lay.slots["p"].reshape(-1)] = True
    pose = pose[fr]
    perm = _kkt_order(lay)
    prev_step = np.inf
    rho = 1.0
    history = [ev.cost]
    step = kkt = np.inf
    it = 0
    converged = False
    newton_steps = 0
    ctol = 1e-12
    for it in range(1, max_iter + 1):
        dg = ev.hess_gn.diagonal()
        sc = np.where(pose | (dg <= 0), 1.0, 1.0 / np.sqrt(np.where(dg > 0, dg, 1.0)))
        S = sparse.diags(sc)
        Gs = ev.jac @ S
        rn = np.sqrt(np.asarray(Gs.multiply(Gs).sum(axis=1)).reshape(-1))
        rn = np.where(rn > 0, rn, 1.0)
        Rn = sparse.diags(1.0 / rn)
        Gs = (Rn @ Gs).tocsc()
        cs = ev.cons / rn
        gs = sc * ev.grad
        exact = False
        if mu is not None:
            # exact Newton step when the Lagrangian curves upwards along it (the tangential
            # part; a cheap stand-in for positive definiteness on the null space — a
            # Cholesky test of Hs + c·GsᵀGs would need c ~ ‖H‖·(knots per segment)²) and it
            # descends the ℓ1 merit function; otherwise Gauss–Newton
            Hs = (S @ ev.hess_exact @ S).tocsc()
            try:
                ds, nus = banded_kkt_step(Hs, Gs, gs, cs, perm)
                exact = bool(np.all(np.isfinite(ds))) and float(ds @ (Hs @ ds)) > 0 \
                    and float(ev.grad @ (sc * ds)) - max(rho, 2.0 * float(np.max(np.abs(nus / rn)))) \
                    * float(np.sum(np.abs(ev.cons))) < 0
            except (RuntimeError, np.linalg.LinAlgError):  # singular KKT matrix
                exact = False
        if not exact:
            Hs = (S @ ev.hess_gn @ S + 1e-12 * sparse.identity(lay.nf)).tocsc()
            ds, nus = banded_kkt_step(Hs, Gs, gs, cs, perm)
        newton_steps += exact
        d = sc * ds
        mu_new = nus / rn
        kkt = float(np.max(np.abs(ev.grad + ev.jac.T @ mu_new)))
        rho = max(rho, 2.0 * float(np.max(np.abs(mu_new), initial=0.0)))
        accepted, alpha, zt = merit_line_search(lambda zt: _banded_evaluate(lay, zt), z, fr, d, ev, rho)
        if not accepted:
            step = float(np.max(np.abs(d) / (1 + np.abs(z[fr]))))
            break
        z = zt
        mu = mu_new
        step = float(np.max(np.abs(alpha * d) / (1 + np.abs(z[fr]))))
        ev = _banded_evaluate(lay, z, derivatives=True, mu=mu)
        history.append(ev.cost)
        cmax = float(np.max(np.abs(ev.cons)))
        if verbose:
            print(f"[unicycle direct] it {it:3d} J = {ev.cost:.12g} |c| = {cmax:.2e} "
                  f"kkt = {kkt:.2e} step = {step:.2e} alpha = {alpha:g} {'newton' if exact else 'gauss-newton'}")
        # converged: step below tol, or (Newton) steps no longer contracting below 1e-6 —
        # the round-off floor of the step, ~1e-8 at dt = 0.001
        floor = exact and step < 1e-6 and step > 0.25 * prev_step
        if (step < tol or floor) and cmax < ctol:
            converged = True
            break
        prev_step = step
    cmax = float(np.max(np.abs(ev.cons)))
    if not converged and step < 1e-7 and cmax < ctol:
        converged = True
    info = UnicycleSolverInfo("unicycle direct", it, kkt, history, converged=converged)
    info.notes.update(constraint_violation=cmax, step=step, newton_steps=newton_steps, unknowns=lay.nf,
                      defects=3 * lay.M)
    return z, info, (np.zeros(3 * lay.M) if mu is None else mu)


def solve_unicycle_direct(problem: Problem, dt: float = 0.01, tol: float = 1e-9, max_iter: int = 100,
                          verbose: bool = False, guess=None, windings=None) -> DirectUnicycleTrajectory:
    """The direct method for the unicycle, banded formulation (time linear in the knots).

    Unknowns per knot: the pose (x, y, θ) and the Hermite data (value, first and second
    derivative) of the forward speed u and the yaw rate ω (the second derivatives doubled at
    interior waypoints). Per knot interval a defect constraint x_{k+1} = x_k ∘ ∫ (u, 0, ω):
    θ_{k+1} = θ_k + ∫ω (exact), p_{k+1} = p_k + ∫ u e(θ) (8-point Gauss, the same rule as
    :func:`solve_unicycle_direct_dense`, in the interval's local frame). The cost, the
    obstacle terms at the quadrature points and the defects each couple two neighbouring
    knots, so the KKT system is block banded and is factorised by sparse LU; the
    discrete problem is the dense formulation's (same minimiser), solved with the same
    SQP strategy. The returned curve is evaluated from the left knot's pose, so its
    velocity is (u, 0, ω) at every t (vy ≡ 0) and the defects are at round-off.

    Args:
        dt: knot spacing [s] (each segment gets round(T_i/dt) ≥ 2 steps). Below 0.04 s the
            solve is two-level (coarse solve at dt = 0.04, then Newton on the fine mesh).
        tol: relative step tolerance.
        guess: optional UnicycleTrajectory to start from (its headings fix the windings).
        windings: per segment, extra 2π turns of the heading (integers; default 0: each
            segment turns the short way).

    Raises:
        ProblemError: not a Unicycle problem, bad dt, bad windings.
        SolverError: no collision-free start, no convergence, clearance lost.
    """
    t0 = time.perf_counter()
    check_unicycle_problem(problem)
    mesh = Mesh.build(problem.times, dt)
    targets = _winding_targets(problem, windings)
    lay = BandedLayout(problem, mesh)
    mu0 = None
    coarse = None
    if guess is not None:
        targets = targets_from_guess(problem, targets, guess)
        z = _banded_from_trajectory(lay, guess, targets)
    elif dt < COARSE_DT and min(np.diff(problem.times)) >= 2 * COARSE_DT:
        # two levels: solve on a coarse mesh, then Newton on the fine one, started from the
        # coarse curve and its defect multipliers (costates: independent of the mesh)
        coarse = solve_unicycle_direct(problem, dt=COARSE_DT, tol=tol, max_iter=max_iter, verbose=verbose,
                                       windings=windings)
        z = _banded_from_trajectory(lay, coarse, targets)
        tm = mesh.knots[:-1] + 0.5 * mesh.h
        kc, _ = coarse.mesh.locate(tm)
        mu0 = coarse.info.notes["defect_multipliers"].reshape(-1, 3)[kc].reshape(-1)
    else:
        z = first_feasible_guess(lambda scale: _knot_guess(problem, lay, targets, scale),
                                 lambda zc: _banded_evaluate(lay, zc).feasible)
    z, info, mu = banded_sqp(lay, z, tol=tol, max_iter=max_iter, verbose=verbose, mu0=mu0)
    if coarse is not None:
        info.notes["coarse_level"] = {"dt": COARSE_DT, "iterations": coarse.info.iterations,
                                      "solve_time": coarse.info.solve_time}
    info.solve_time = time.perf_counter() - t0
    diag = SolverDiagnostics("unicycle direct", info.iterations, info.residual, info.cost_history)
    if not info.converged:
        diag.message = "not converged"
        raise SolverError(
            f"unicycle direct method did not converge (defect {info.notes['constraint_violation']:.2e}, "
            f"last step {info.notes['step']:.2e})", diag)
    info.notes["defect_multipliers"] = mu
    info.notes["windings"] = np.round((targets[1:, 2] - targets[:-1, 2]
                                       - wrap(problem.waypoints[1:, 2] - problem.waypoints[:-1, 2])) / (2 * np.pi)
                                      ).astype(int).tolist()
    traj = BandedUnicycleTrajectory(problem, lay, z, targets, info)
    check_clearance(traj, diag)
    return traj


class BandedUnicycleTrajectory(DirectUnicycleTrajectory):
    """The banded direct method's curve: piecewise quintic Hermite (u, ω); on [t_k, t],
    θ = θ_k + ∫ω exactly and p = p_k + ∫ u e(θ) by Gauss quadrature from the knot pose."""

    def __init__(self, problem, lay: BandedLayout, z, targets, info):
        z = np.asarray(z, float)
        L = lay.local(z)
        P = z[lay.slots["p"]]
        ev = _banded_evaluate(lay, z)
        super().__init__(problem, lay.mesh, z, targets, info, L[:, _LDU], L[:, _LDR], P[:, :2], P[:, 2], ev)
        self.layout = lay
        self.defects = ev.cons
