"""CasADi + IPOPT (MUMPS, exact Hessian) on a fourth-order transcription of an SE(3) problem.

Hermite–Simpson collocation (fourth-order accurate states and Simpson quadrature of the
cost) on the planner's knot mesh. Per knot: position p, unit quaternion q (x, y, z, w),
body twist v = (ν, ω) and its derivative a = v' (the control, also at interval midpoints).
Dynamics ṗ = R(q) ν, q̇ = ½ q ⊗ (ω, 0), v̇ = a. Integrand: ½|a + ∇_v v|²_𝕀 + ½σ|v|²_𝕀 +
½ Σ τ/(|p − c|² − ρ²) with the planner's connection tensor (so the same J). Constraints:
collocation defects, |q_k|² = 1, waypoints exactly (p and q at the waypoint knots), v at
both ends, and |p − c|² − ρ² ≥ 10⁻⁶ at knots and midpoints (keeps the barrier defined).
Initial guess: the planner's geodesic (or repaired) nodal data on the same mesh.

The per-interval defects and cost are one ``casadi.Function`` mapped over all intervals
(a fast build); ``build`` returns the solver and its arguments, ``solve`` runs IPOPT.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import pinocchio as pin


def _quat_mul(a, b):
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rot(q):
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def build(problem, mesh, guess, tol: float = 1e-10, print_level: int = 0):
    space = problem.space
    I6 = space.metric.inertia
    gamma = space.metric.gamma  # ∇_{e_i} e_j = gamma[i, j]
    sig = problem.sigma
    obst = [(np.asarray(o.center), o.radius**2, o.tau) for o in problem.obstacles]
    def f(s, a):
        q, v = s[3:7], s[7:13]
        dq = 0.5 * _quat_mul(q, ca.vertcat(v[3], v[4], v[5], 0))
        return ca.vertcat(ca.mtimes(_rot(q), v[0:3]), dq, a)

    def integrand(s, a):
        v = s[7:13]
        conn = ca.SX.zeros(6)
        for i in range(6):
            for j in range(6):
                if np.any(gamma[i, j]):
                    conn += v[i] * v[j] * ca.DM(gamma[i, j])
        w2 = a + conn
        L = 0.5 * ca.mtimes([w2.T, ca.DM(I6), w2]) + 0.5 * sig * ca.mtimes([v.T, ca.DM(I6), v])
        lev = []
        for c, r2, tau in obst:
            d = s[0:3] - ca.DM(c)
            fl = ca.dot(d, d) - r2
            L += 0.5 * tau / fl
            lev.append(fl)
        return L, (ca.vertcat(*lev) if lev else ca.SX.zeros(0))

    s0, s1 = ca.SX.sym("s0", 13), ca.SX.sym("s1", 13)
    a0, am, a1 = ca.SX.sym("a0", 6), ca.SX.sym("am", 6), ca.SX.sym("a1", 6)
    h = ca.SX.sym("h")
    f0, f1 = f(s0, a0), f(s1, a1)
    sm = 0.5 * (s0 + s1) + h / 8 * (f0 - f1)
    fm = f(sm, am)
    defect = s1 - s0 - h / 6 * (f0 + 4 * fm + f1)
    L0, lev0 = integrand(s0, a0)
    Lm, levm = integrand(sm, am)
    L1, _ = integrand(s1, a1)
    cost = h / 6 * (L0 + 4 * Lm + L1)
    F = ca.Function("interval", [s0, s1, a0, am, a1, h], [defect, cost, ca.vertcat(lev0, levm)])
    M = mesh.num_intervals
    S = ca.SX.sym("S", 13, M + 1)
    Ak = ca.SX.sym("Ak", 6, M + 1)
    Am = ca.SX.sym("Am", 6, M)
    Fm = F.map(M)
    D, C, LEV = Fm(S[:, :-1], S[:, 1:], Ak[:, :-1], Am, Ak[:, 1:], ca.DM(mesh.h).T)
    g = [ca.vec(D), ca.vec(ca.sum1(S[3:7, :] ** 2) - 1)]
    lbg = [np.zeros(13 * M), np.zeros(M + 1)]
    ubg = [np.zeros(13 * M), np.zeros(M + 1)]
    if obst:
        g.append(ca.vec(LEV))
        lbg.append(np.full(LEV.numel(), 1e-6))
        ubg.append(np.full(LEV.numel(), np.inf))
    # guess
    X, V, A = guess
    cfg = space.configuration(X)
    for k in range(1, cfg.shape[0]):  # quaternion sign continuity
        if cfg[k, 3:] @ cfg[k - 1, 3:] < 0:
            cfg[k, 3:] *= -1
    S0 = np.concatenate([cfg, V], axis=1).T
    z = ca.vertcat(ca.vec(S), ca.vec(Ak), ca.vec(Am))
    nz = z.numel()
    lbz = np.full(nz, -np.inf)
    ubz = np.full(nz, np.inf)
    idx = lambda r, k: 13 * k + r  # noqa: E731  index of S[r, k] in vec(S)
    for i, k in enumerate(mesh.waypoint_knots):
        qi = space.configuration(problem.waypoints[i])
        if qi[3:] @ cfg[k, 3:] < 0:
            qi[3:] *= -1
        for r in range(7):
            lbz[idx(r, k)] = ubz[idx(r, k)] = qi[r]
        S0[:7, k] = qi
    for r in range(6):
        lbz[idx(7 + r, 0)] = ubz[idx(7 + r, 0)] = problem.v0[r]
        lbz[idx(7 + r, M)] = ubz[idx(7 + r, M)] = problem.vT[r]
    z0 = np.concatenate([S0.T.reshape(-1), A.reshape(-1), (0.5 * (A[:-1] + A[1:])).reshape(-1)])
    nlp = {"x": z, "f": ca.sum2(C), "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": print_level, "print_time": False, "ipopt.tol": tol,
            "ipopt.linear_solver": "mumps", "ipopt.hessian_approximation": "exact", "ipopt.max_iter": 500}
    solver = ca.nlpsol("ipopt", "ipopt", nlp, opts)
    args = dict(x0=z0, lbx=lbz, ubx=ubz, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    return solver, args


def solve(solver, args):
    t0 = time.perf_counter()
    sol = solver(**args)
    t = time.perf_counter() - t0
    stats = solver.stats()
    return sol, t, stats


def nodal_data(problem, mesh, sol):
    M = mesh.num_intervals
    z = np.asarray(sol["x"]).reshape(-1)
    S = z[: 13 * (M + 1)].reshape(M + 1, 13)
    Ak = z[13 * (M + 1): 13 * (M + 1) + 6 * (M + 1)].reshape(M + 1, 6)
    X = np.empty((M + 1, 4, 4))
    for k in range(M + 1):
        qn = S[k, 3:7] / np.linalg.norm(S[k, 3:7])
        X[k] = pin.XYZQUATToSE3(np.concatenate([S[k, :3], qn])).homogeneous
    return X, S[:, 7:].copy(), Ak
