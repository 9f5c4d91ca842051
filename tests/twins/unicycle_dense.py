"""Dense twin of the constrained transcription (the unicycle's former dense formulation, kept
as an independent cross-check): the unknowns are only the Hermite data of (u, ω) — the second
derivatives doubled at interior waypoints —, θ = θ0 + ∫ω and p = p0 + ∫u e(θ) are running
integrals from t = 0 (8-point Gauss per knot interval), the waypoints are equality constraints
(3 per waypoint), solved by SQP with dense linear algebra. The same discrete problem as the
banded transcription (same minimiser), by another route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from planner.discretisation import Mesh
from planner.errors import SolverDiagnostics, SolverError
from planner.interpolation import hermite_basis
from planner.problem import Problem
from planner.trajectory import SolverInfo

from .unicycle_numpy import GAUSS_NODES, GTAU, GW, gauss_cost_terms, gauss_integration_matrix, integrated_basis


class UnicycleDiscretisation:
    """Index maps and linear operators of the piecewise quintic Hermite (u, ω)."""

    def __init__(self, problem: Problem, mesh: Mesh):
        self.problem = problem
        self.mesh = mesh
        M = mesh.num_intervals
        K = M + 1
        self.M = M
        # slots: knot k -> u, u', u''(left limit), ω, ω', ω''(left limit); then extra
        # right-limit second derivatives at interior waypoints
        base = 6 * np.arange(K)
        iu, iu1, iu2 = base, base + 1, base + 2
        ir, ir1, ir2 = base + 3, base + 4, base + 5
        iu2r, ir2r = iu2.copy(), ir2.copy()
        nz = 6 * K
        for k in mesh.waypoint_knots[1:-1]:
            iu2r[k] = nz
            ir2r[k] = nz + 1
            nz += 2
        self.nz = nz
        ks = np.arange(M)
        self.idx_u = np.stack([iu[ks], iu1[ks], iu2r[ks], iu[ks + 1], iu1[ks + 1], iu2[ks + 1]], -1)
        self.idx_r = np.stack([ir[ks], ir1[ks], ir2r[ks], ir[ks + 1], ir1[ks + 1], ir2[ks + 1]], -1)
        self.slots = dict(u=iu, u1=iu1, u2=iu2, r=ir, r1=ir1, r2=ir2, u2r=iu2r, r2r=ir2r)
        free = np.ones(nz, dtype=bool)
        free[[iu[0], ir[0], iu[-1], ir[-1]]] = False
        self.free = free
        h = mesh.h
        B = hermite_basis(GTAU[None, :], h[:, None], order=1)  # (2, M, G, 6)
        self.B0, self.B1 = B[0], B[1]
        self.IB = integrated_basis(GTAU[None, :], h[:, None])  # (M, G, 6)
        self.IB1 = integrated_basis(np.ones(1)[None, :], h[:, None])[:, 0]  # (M, 6)
        self.A = gauss_integration_matrix()
        self.wq = h[:, None] * GW[None, :]  # (M, G)
        # dense linear operators on the full z
        G = GAUSS_NODES

        def scatter(Bm, idx):
            out = np.zeros((M, G, nz))
            for j in range(6):
                out[np.arange(M)[:, None], np.arange(G)[None, :], idx[:, j][:, None]] += Bm[..., j]
            return out

        self.U = scatter(self.B0, self.idx_u)
        self.U1 = scatter(self.B1, self.idx_u)
        self.R = scatter(self.B0, self.idx_r)
        self.R1 = scatter(self.B1, self.idx_r)
        inc = np.zeros((M, nz))
        for j in range(6):
            inc[np.arange(M), self.idx_r[:, j]] += self.IB1[:, j]
        self.ThK = np.concatenate([np.zeros((1, nz)), np.cumsum(inc, axis=0)], axis=0)  # (K, nz)
        self.Th = self.ThK[:-1, None, :] + scatter(self.IB, self.idx_r)
        Q = M * G
        self.sparse = {
            k: sparse.csr_matrix(getattr(self, k).reshape(Q, nz)[:, self.free]) for k in ("U", "U1", "R", "R1")
        }

    # ---- the position integral and its adjoint ---------------------------------------------
    def pmul(self, X: np.ndarray):
        """Nodes and knots of ∫ X: X (M, G, ...) -> (nodes (M, G, ...), knots (M+1, ...))."""
        h = self.mesh.h.reshape((-1,) + (1,) * (X.ndim - 2))
        full = h * np.einsum("g,mg...->m...", GW, X)
        cum = np.concatenate([np.zeros((1,) + full.shape[1:]), np.cumsum(full, axis=0)], axis=0)
        loc = h[:, None] * np.einsum("ag,mg...->ma...", self.A, X)
        return cum[:-1, None] + loc, cum

    def ptmul(self, bn: np.ndarray, bk: np.ndarray) -> np.ndarray:
        """Adjoint of :meth:`pmul`."""
        h = self.mesh.h.reshape((-1,) + (1,) * (bn.ndim - 2))
        loc = h[:, None] * np.einsum("ag,ma...->mg...", self.A, bn)
        per = np.sum(bn, axis=1)  # (M, ...)
        # s[m] = Σ_{m' > m} per[m'] + Σ_{k > m} bk[k]
        tail_n = np.cumsum(per[::-1], axis=0)[::-1]
        tail_n = np.concatenate([tail_n[1:], np.zeros((1,) + per.shape[1:])], axis=0)
        tail_k = np.cumsum(bk[::-1], axis=0)[::-1][1:]
        s = tail_n + tail_k
        return loc + h[:, None] * GW[None, :].reshape((1, -1) + (1,) * (bn.ndim - 2)) * s[:, None]


@dataclass
class _Eval:
    cost: float
    terms: dict
    feasible: bool
    cons: np.ndarray
    grad: np.ndarray | None = None
    jac: np.ndarray | None = None
    hess_exact: np.ndarray | None = None
    hess_diag: np.ndarray | None = None
    gn: object = None  # callable: the Gauss–Newton Hessian (computed on demand)


def _evaluate(disc: UnicycleDiscretisation, z, targets, derivatives=False, mu=None) -> _Eval:
    """Cost, waypoint constraints and (optionally) gradient, Gauss–Newton Hessian, the
    Hessian of the Lagrangian J + μᵀc (in ``ev.hess_exact``) and the constraint Jacobian."""
    problem = disc.problem
    sp = problem.space
    m, J, sig = sp.mass, sp.inertia_scalar, problem.sigma
    wq = disc.wq
    u = disc.U @ z
    u1 = disc.U1 @ z
    r = disc.R @ z
    r1 = disc.R1 @ z
    th0, p0 = problem.waypoints[0, 2], problem.waypoints[0, :2]
    th = th0 + disc.Th @ z
    thK = th0 + disc.ThK @ z
    c, s = np.cos(th), np.sin(th)
    X = np.stack([u * c, u * s], -1)
    pn, pk = disc.pmul(X)
    pn = pn + p0
    pk = pk + p0
    cost, terms, feasible, fs = gauss_cost_terms(problem, wq, u, u1, r, r1, pn)
    wk = disc.mesh.waypoint_knots[1:]
    cons = np.concatenate([thK[wk] - targets[1:, 2], (pk[wk] - targets[1:, :2]).reshape(-1)])
    ev = _Eval(cost, terms, feasible, cons)
    if not derivatives or not feasible:
        return ev
    fr = disc.free
    nf = int(fr.sum())
    Q = wq.size
    U, U1, R, R1 = (disc.sparse[k] for k in ("U", "U1", "R", "R1"))
    Th = disc.Th[..., fr].reshape(Q, nf)
    uq, rq, wf = u.reshape(-1), r.reshape(-1), wq.reshape(-1)
    diag = lambda x: sparse.diags(x.reshape(-1))  # noqa: E731
    sw = np.sqrt(wf)
    Jr = sparse.vstack(
        [diag(np.sqrt(m) * sw) @ U1, diag(np.sqrt(m) * sw) @ (diag(rq) @ U + diag(uq) @ R), diag(np.sqrt(J) * sw) @ R1]
        + ([diag(np.sqrt(sig * m) * sw) @ U, diag(np.sqrt(sig * J) * sw) @ R] if sig > 0 else [])
    ).tocsr()
    rr = np.concatenate(
        [np.sqrt(m) * sw * u1.reshape(-1), np.sqrt(m) * sw * rq * uq, np.sqrt(J) * sw * r1.reshape(-1)]
        + ([np.sqrt(sig * m) * sw * uq, np.sqrt(sig * J) * sw * rq] if sig > 0 else [])
    )
    grad = Jr.T @ rr
    H_loc = (Jr.T @ Jr).toarray()
    cf, sf = c.reshape(-1), s.reshape(-1)
    # dX/dz (dense through θ)
    dXx = (U.multiply(cf[:, None])).toarray() - (uq * sf)[:, None] * Th
    dXy = (U.multiply(sf[:, None])).toarray() + (uq * cf)[:, None] * Th
    M_, G_ = wq.shape
    dpx, dpkx = disc.pmul(dXx.reshape(M_, G_, nf))
    dpy, dpky = disc.pmul(dXy.reshape(M_, G_, nf))
    dpx, dpy = dpx.reshape(Q, nf), dpy.reshape(Q, nf)
    a = np.zeros(pn.shape)
    # potentials: Σ_r ½wτ/f; ∂²/∂p² = Σ ½w(2τ/f³ ∇f∇fᵀ − τ/f² ∇²f), ∇f = 2d, ∇²f = 2I
    Axx, Axy, Ayy, Nn = (np.zeros(Q) for _ in range(4))
    if problem.obstacles:
        for ob, (d, f) in zip(problem.obstacles, fs):
            a += (0.5 * wq * (-ob.tau / f**2))[..., None] * 2 * d
            dd, ff = d.reshape(-1, 2), f.reshape(-1)
            wgt = 4 * wf * ob.tau / ff**3
            Axx += wgt * dd[:, 0] ** 2
            Axy += wgt * dd[:, 0] * dd[:, 1]
            Ayy += wgt * dd[:, 1] ** 2
            Nn += wf * ob.tau / ff**2
        bz = disc.ptmul(a, np.zeros((disc.M + 1, 2))).reshape(Q, 2)
        grad = grad + dXx.T @ bz[:, 0] + dXy.T @ bz[:, 1]
        Pxy = dpx.T @ (Axy[:, None] * dpy)
    jc = np.concatenate(
        [disc.ThK[wk][:, fr], np.stack([dpkx[wk], dpky[wk]], axis=1).reshape(-1, nf)], axis=0
    )
    ev.grad, ev.jac = grad, jc
    ev.hess_diag = np.diag(H_loc) + Axx @ dpx**2 + 2 * Axy @ (dpx * dpy) + Ayy @ dpy**2

    def gauss_newton():
        if not problem.obstacles:
            return H_loc
        return H_loc + dpx.T @ (Axx[:, None] * dpx) + Pxy + Pxy.T + dpy.T @ (Ayy[:, None] * dpy)

    ev.gn = gauss_newton
    if mu is None:
        return ev
    # Hessian of the Lagrangian J + μᵀc: curvature of ωu, of the potentials, of z -> p
    Nw = wk.size
    bk = np.zeros((disc.M + 1, 2))
    bk[wk] = np.asarray(mu)[Nw:].reshape(Nw, 2)
    b = disc.ptmul(a, bk).reshape(Q, 2)
    beta = -b[:, 0] * sf + b[:, 1] * cf
    gamma = uq * (b[:, 0] * cf + b[:, 1] * sf)
    UtB = U.T @ (beta[:, None] * Th)
    cu = (U.T @ diag(m * wf * rq * uq) @ R).toarray()
    H = H_loc + UtB + UtB.T - Th.T @ (gamma[:, None] * Th) + cu + cu.T
    if problem.obstacles:
        H += dpx.T @ ((Axx - Nn)[:, None] * dpx) + Pxy + Pxy.T + dpy.T @ ((Ayy - Nn)[:, None] * dpy)
    ev.hess_exact = H
    return ev


def kkt_step(H, G, grad, cons, c: float = 1e3):
    """Solve H d + Gᵀμ = −grad, G d = −cons through the augmented matrix H + c·GᵀG
    (G's rows normalised). Its Cholesky factorisation exists iff H is positive definite on
    the null space of G (for c large enough), so a LinAlgError means "not a descent
    model". Rank-deficient G (LICQ fails at rest for a nonholonomic system) is handled by
    least squares on the small multiplier system. Returns (d, μ)."""
    from scipy.linalg import cho_factor, cho_solve

    rn = np.linalg.norm(G, axis=1)
    rn = np.where(rn > 0, rn, 1.0)
    Gn = G / rn[:, None]
    gn = cons / rn
    Hc = H + c * (Gn.T @ Gn)
    L = cho_factor(Hc, lower=True, check_finite=False)
    b = -grad - c * (Gn.T @ gn)
    y = cho_solve(L, b, check_finite=False)
    Z = cho_solve(L, Gn.T, check_finite=False)
    S = Gn @ Z
    mun = np.linalg.lstsq(S, Gn @ y + gn, rcond=1e-13)[0]
    d = y - Z @ mun
    return d, mun / rn


def sqp(disc: UnicycleDiscretisation, z, targets, tol=1e-9, max_iter=100, verbose=False, mu0=None):
    """SQP on the discrete problem: Newton–KKT steps with the exact Hessian of the
    Lagrangian when it is positive definite on the constraints' null space (else the
    Gauss–Newton Hessian), an ℓ1 merit function and an obstacle-respecting line search.
    Returns (z, info, mu)."""
    fr = disc.free
    nf = int(fr.sum())
    mu = mu0
    ev = _evaluate(disc, z, targets, derivatives=True, mu=mu)
    if not ev.feasible:
        raise SolverError(
            "unicycle direct: the initial guess enters an obstacle",
            SolverDiagnostics(method="unicycle direct", message="infeasible start"),
        )
    nc = ev.cons.size
    rho = 1.0
    history = [ev.cost]
    step = np.inf
    kkt = np.inf
    it = 0
    converged = False
    newton_steps = 0
    for it in range(1, max_iter + 1):
        dg = np.sqrt(np.maximum(np.abs(ev.hess_diag), 1e-300))
        sc = 1.0 / dg
        Gs = ev.jac * sc[None, :]
        # Newton step on the exact Lagrangian Hessian when it curves upwards along the
        # step (a cheap stand-in for positive definiteness on the null space); otherwise
        # the Gauss–Newton step
        near = mu is not None
        exact = False
        if near:
            try:
                Hs = ev.hess_exact * sc[:, None] * sc[None, :]
                ds, mu_s = kkt_step(Hs, Gs, sc * ev.grad, ev.cons)
                exact = True
            except np.linalg.LinAlgError:
                pass
        if not exact:
            Hs = ev.gn() * sc[:, None] * sc[None, :] + 1e-12 * np.eye(nf)
            ds, mu_s = kkt_step(Hs, Gs, sc * ev.grad, ev.cons)
        newton_steps += exact
        d = sc * ds
        mu_new = mu_s
        kkt = float(np.max(np.abs(ev.grad + ev.jac.T @ mu_new)))
        rho = max(rho, 2.0 * float(np.max(np.abs(mu_new), initial=0.0)))
        accepted, alpha, zt = merit_line_search(lambda zt: _evaluate(disc, zt, targets), z, fr, d, ev, rho)
        if not accepted:
            step = float(np.max(np.abs(d) / (1 + np.abs(z[fr]))))
            break
        z = zt
        mu = mu_new
        step = float(np.max(np.abs(alpha * d) / (1 + np.abs(z[fr]))))
        ev = _evaluate(disc, z, targets, derivatives=True, mu=mu)
        history.append(ev.cost)
        if verbose:
            print(f"[unicycle direct] it {it:3d} J = {ev.cost:.12g} |c| = {np.max(np.abs(ev.cons)):.2e} "
                  f"kkt = {kkt:.2e} step = {step:.2e} alpha = {alpha:g} {'newton' if exact else 'gauss-newton'}")
        if step < tol and np.max(np.abs(ev.cons)) < 1e-11:
            converged = True
            break
    cmax = float(np.max(np.abs(ev.cons)))
    if not converged and step < 1e-7 and cmax < 1e-10:
        converged = True
    info = SolverInfo("unicycle direct", it, kkt, history, converged=converged)
    info.notes.update(constraint_violation=cmax, step=step, newton_steps=newton_steps)
    return z, info, (np.zeros(nc) if mu is None else mu)




def merit_line_search(evaluate, z: np.ndarray, free: np.ndarray, d: np.ndarray, ev, rho: float,
                      min_alpha: float = 1e-12):
    """Largest α = 1, ½, ¼, … ≥ min_alpha with z + α d (on the free unknowns) feasible and
    φ(z + αd) ≤ φ(z) + 10⁻⁴ α φ'(z; d) (+ a 1e-12 relative rounding slack), where
    φ'(z; d) = ∇J·d − ρ Σ|c| (d solves the linearised constraints).

    Args:
        evaluate: z ↦ evaluation with ``feasible``, ``cost`` and ``cons``.
        ev: the evaluation at z, with its gradient ``grad``.

    Returns:
        (accepted, alpha, z_trial).
    """
    gl1 = float(np.sum(np.abs(ev.cons)))
    phi = ev.cost + rho * gl1
    dphi = float(ev.grad @ d) - rho * gl1
    alpha = 1.0
    zt = z
    while alpha > min_alpha:
        zt = z.copy()
        zt[free] += alpha * d
        et = evaluate(zt)
        if et.feasible:
            phit = et.cost + rho * float(np.sum(np.abs(et.cons)))
            if phit <= phi + 1e-4 * alpha * dphi + 1e-12 * abs(phi):
                return True, alpha, zt
        alpha *= 0.5
    return False, alpha, zt


def unicycle_targets(problem: Problem) -> np.ndarray:
    """Waypoints with unwrapped headings: each segment turns the short way."""
    W = problem.waypoints.copy()
    th = W[:, 2].copy()
    for i in range(1, th.size):
        th[i] = th[i - 1] + (W[i, 2] - th[i - 1] + np.pi) % (2 * np.pi) - np.pi
    W[:, 2] = th
    return W


def z_from_nodal(disc: UnicycleDiscretisation, V, A, S_left, S_right) -> np.ndarray:
    """The dense unknowns (u, ω data) from nodal data (K, 3) (v = (u, 0, ω))."""
    z = np.zeros(disc.nz)
    sl = disc.slots
    for name, i in (("u", 0), ("r", 2)):
        z[sl[name]], z[sl[name + "1"]], z[sl[name + "2"]] = V[:, i], A[:, i], S_left[:, i]
        z[sl[name + "2r"]] = np.where(sl[name + "2r"] != sl[name + "2"], S_right[:, i], z[sl[name + "2r"]])
    return z


def knot_poses(disc: UnicycleDiscretisation, z) -> np.ndarray:
    """The knot poses (K, 3) of the unknowns z (the running integrals)."""
    problem = disc.problem
    th0, p0 = problem.waypoints[0, 2], problem.waypoints[0, :2]
    thK = th0 + disc.ThK @ z
    u = disc.U @ z
    th = th0 + disc.Th @ z
    _, pk = disc.pmul(np.stack([u * np.cos(th), u * np.sin(th)], -1))
    return np.concatenate([pk + p0, thK[:, None]], axis=1)


def solve_dense(problem: Problem, dt: float, z0: np.ndarray, targets=None, tol: float = 1e-10, max_iter: int = 100):
    """SQP from the unknowns z0. Returns (z, cost, knot poses, info, disc)."""
    mesh = Mesh.build(problem.times, dt)
    disc = UnicycleDiscretisation(problem, mesh)
    targets = unicycle_targets(problem) if targets is None else targets
    z, info, _ = sqp(disc, z0, targets, tol=tol, max_iter=max_iter)
    return z, _evaluate(disc, z, targets).cost, knot_poses(disc, z), info, disc
