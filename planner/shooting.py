"""Multiple shooting on the necessary conditions.

Every knot interval [t_k, t_{k+1}] of the mesh is a shooting interval. The unknowns are the
node states (x_k, v_k, w₂_k, w₃_k) (point, body velocity, D²x, D³x; at an interior waypoint
the state leaving it, since w₃ may jump there). The flow Φ of the first-order system of
:mod:`planner.integrators` over each interval is computed by RKMK4 with ``substeps`` steps,
for all intervals at once, and Newton drives the defects

    log(Φ_x(x_k, z_k)⁻¹ x_{k+1}),   z_{k+1} − Φ_z(x_k, z_k)

to zero (without the w₃ component on intervals that end at an interior waypoint), with the
waypoints x(T_i) = x_i and the end velocities v(T_0) = v0, v(T_N) = vT eliminated from the
unknowns. The system is square; its Jacobian is block bidiagonal (flow Jacobians by central
differences, computed by the compiled kernels of :mod:`planner.flow_kernels` when
:func:`planner.flow_kernels.supports` the problem (static obstacles, and spheres moving as
c + ċ t: each interval flows from its start time), else vectorised across nodes in numpy; the
right-Jacobian inverse of log for x_{k+1}) and is factorised sparse (SuperLU), O(M) per
iteration.

The returned :class:`ShootingTrajectory` keeps the node states: between knots it is the
RKMK4 flow of the necessary conditions from the left node (so its derivatives are those of
an extremal, not of an interpolant); its nodal data (X, V, A = v') also define the usual C²
Hermite interpolant, which is what J and the clearance are computed on.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .direct import internal_waypoints, solve_direct
from .discretisation import Mesh, evaluate_curve
from . import compiled, flow_kernels
from .errors import ProblemError, SolverDiagnostics, SolverError
from .flow_kernels import shooting_jacobian_blocks
from .integrators import body_acceleration, flow
from .interpolation import right_jacobian_inverse
from .problem import Problem
from .progress import report
from .trajectory import SolverInfo, Trajectory


class ShootingTrajectory(Trajectory):
    """A trajectory given by node states of the necessary conditions (see module doc).

    Attributes:
        Z: node states (v, w₂, w₃), shape (M+1, 3, n); at interior waypoints w₃ is the
            value on the right.
        substeps: RKMK4 steps per knot interval, in the solve and in evaluation (the same
            discrete flow, so the curve arriving at a node meets it to the defect level).
    """

    nodal_curve = False

    def __init__(self, problem, mesh, X, Z, substeps: int, info=None):
        self.Z = np.asarray(Z, dtype=float)
        self.substeps = int(substeps)
        V = self.Z[:, 0].copy()
        A = body_acceleration(problem, self.Z)
        super().__init__(problem, mesh, X, V, A, info)

    def state(self, t):
        """(x, v, v', D²x) at times t from the flow out of the node on the left."""
        t = self._check_t(t)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = self.mesh.locate(tf)
        s = tau * self.mesh.h[k]
        x, z = flow(self.problem, self.X[k], self.Z[k], s, self.substeps,
                    self.mesh.knots[k] - self.problem.times[0])
        a = body_acceleration(self.problem, z)
        ps = self.space.point_shape
        n = self.space.dim
        return (
            x.reshape(shape + ps),
            z[:, 0].reshape(shape + (n,)),
            a.reshape(shape + (n,)),
            z[:, 1].reshape(shape + (n,)),
        )

    def hermite(self) -> Trajectory:
        """The plain C² Hermite interpolant of the same nodal data."""
        return Trajectory(self.problem, self.mesh, self.X, self.V, self.A, self.info)


def third_derivative(problem: Problem, traj: Trajectory, t: np.ndarray, side: np.ndarray):
    """D³x = w₂' + ∇_v w₂ at times t, w₂' by a one-sided 5-point difference of
    traj.state (side +1: to the right, −1: to the left)."""
    t = np.asarray(t, dtype=float)
    k, _ = traj.mesh.locate(t)
    hk = traj.mesh.h[np.clip(k, 0, traj.mesh.num_intervals - 1)]
    eps = hk / 16.0
    coef = np.array([-25.0, 48.0, -36.0, 16.0, -3.0]) / 12.0
    ts = t[:, None] + side[:, None] * eps[:, None] * np.arange(5)[None, :]
    ts = np.clip(ts, traj.t0, traj.tf)
    _, v, _, w2 = traj.state(ts)
    dw2 = np.einsum("j,kjn->kn", coef, w2) * (side / eps)[:, None]
    return dw2 + problem.space.metric.connection(v[:, 0], w2[:, 0])


def initial_states(problem: Problem, mesh: Mesh, guess: Trajectory):
    """Node points X and states Z = (v, w₂, w₃) from a trajectory (w₃ from the right,
    except at the last knot)."""
    t = np.clip(mesh.knots, guess.t0, guess.tf)
    x, v, _, w2 = guess.state(t)
    side = np.ones_like(t)
    side[-1] = -1.0
    w3 = third_derivative(problem, guess, t, side)
    return np.array(x), np.stack([v, w2, w3], axis=1)


def _pinned_waypoints(problem: Problem, x_guess: np.ndarray) -> np.ndarray:
    """The waypoints as the shooting pins them (on SE(2): the guess's heading winding)."""
    return problem.space.nearest_representative(internal_waypoints(problem), x_guess)


class _Shooting:
    """Defects and their sparse Jacobian for one problem and mesh."""

    def __init__(self, problem: Problem, mesh: Mesh, substeps: int, fd_step: float):
        self.problem = problem
        self.space = problem.space
        self.mesh = mesh
        self.substeps = substeps
        self.fd_step = fd_step
        self._starts = mesh.knots[:-1] - problem.times[0]  # each interval's start since T_0
        n = self.space.dim
        M = mesh.num_intervals
        self.n, self.M = n, M
        free = np.ones((M + 1, 4, n), dtype=bool)
        free[mesh.waypoint_knots, 0] = False  # x at waypoints
        free[0, 1] = False  # v0
        free[M, 1] = False  # vT
        rows = np.ones((M, 4, n), dtype=bool)
        for k in mesh.waypoint_knots[1:-1]:
            rows[k - 1, 3] = False  # w₃ may jump at interior waypoints
        self.free = free.reshape(-1)
        self.rows = rows.reshape(-1)
        b = 4 * n
        # the entries of the kept rows and free columns in CSC order, built once: column
        # kb + c holds those of B_{k−1} (rows (k−1)b + r: r < n for c < n, the identity's
        # r = c otherwise), then those of A_k (rows kb + r, r < b); each entry's source
        # in concat(A.ravel(), J_r⁻¹.ravel(), ones) is kept, and :meth:`_assemble` only
        # gathers the values and drops exact zeros
        # (one column block's pattern, then shifted to every block k)
        OA, OJ = M * b * b, M * n * n
        c = np.arange(b)[:, None]
        sl = np.arange(n + b)[None, :]
        lin = c < n
        isB = (sl < n) & (lin | (sl == 0))
        isA = sl >= n
        rA = sl - n
        tpl = isB | isA  # per column c: B's slots, then A's (row order)
        t_row = np.where(isB, np.where(lin, sl, c) - b, rA)[tpl]  # row − k b
        t_src = np.where(isB, np.where(lin, OA - n * n + sl * n + c, OA + OJ - 3 * n + (c - n)), rA * b + c)[tpl]
        t_step = np.where(isB, np.where(lin, n * n, 3 * n), b * b)[tpl]  # source stride per block
        t_col = np.broadcast_to(c, tpl.shape)[tpl]
        t_B = isB[tpl]
        kc = np.arange(M + 1)[:, None]
        row = kc * b + t_row[None, :]
        col = kc * b + t_col[None, :]
        valid = np.where(t_B[None, :], kc >= 1, kc < M)
        valid &= self.rows[np.clip(row, 0, M * b - 1)] & self.free[col]
        self._src = (t_src[None, :] + kc * t_step[None, :])[valid]
        self._row = (np.cumsum(self.rows) - 1)[row[valid]]
        self._col = (np.cumsum(self.free) - 1)[col[valid]]
        self._shape = (int(self.rows.sum()), int(self.free.sum()))
        self._ones = np.ones(M * 3 * n)

    def defects(self, X, Z):
        """(M, 4, n) defects of all intervals (full, including the rows that are dropped)."""
        Y, Zf = flow(self.problem, X[:-1], Z[:-1], self.mesh.h, self.substeps, self._starts)
        dx = self.space.difference(Y, X[1:])
        return np.concatenate([dx[:, None, :], Z[1:] - Zf], axis=1)

    def jacobian(self, X, Z, D):
        n, M = self.n, self.M
        b = 4 * n
        Z0 = Z[:-1]
        scale = np.concatenate([np.zeros((M, 1, n)), np.abs(Z0)], axis=1).reshape(M, b)
        eps = self.fd_step * (1.0 + scale)  # (M, b)
        if flow_kernels.supports(self.problem):  # static obstacles or spheres at c + ċ t
            A = shooting_jacobian_blocks(self.problem, X, Z, self.mesh.h, self.substeps, eps, self._starts)
        else:
            A = self._flow_jacobian_reference(X, Z, eps)
        return self._assemble(A, D)

    def _flow_jacobian_reference(self, X, Z, eps):
        """(M, row, col) central-difference flow Jacobians of the defects in the left node
        (numpy, all nodes and perturbations stacked into one batched flow)."""
        space, n, M = self.space, self.n, self.M
        b = 4 * n
        X0, Z0 = X[:-1], Z[:-1]
        E = np.eye(b)
        Xs, Zs = [], []
        for sgn in (1.0, -1.0):
            for j in range(b):
                dj = sgn * eps[:, j]
                if j < n:
                    Xs.append(space.compose(X0, space.exp(dj[:, None] * E[j, :n])))
                    Zs.append(Z0)
                else:
                    Xs.append(X0)
                    Zs.append(Z0 + (dj[:, None] * E[j, n:]).reshape(M, 3, n))
        Xb = np.concatenate(Xs)
        Zb = np.concatenate(Zs)
        hb = np.tile(self.mesh.h, 2 * b)
        Y, Zf = flow(self.problem, Xb, Zb, hb, self.substeps, np.tile(self._starts, 2 * b))
        X1 = np.concatenate([X[1:]] * (2 * b))
        Z1 = np.concatenate([Z[1:]] * (2 * b))
        Db = np.concatenate([space.difference(Y, X1)[:, None, :], Z1 - Zf], axis=1)
        Db = Db.reshape(2, b, M, b)  # (sign, column j, interval, row)
        A = (Db[0] - Db[1]) / (2 * eps.T[:, :, None])  # (j, M, row)
        return np.transpose(A, (1, 2, 0))  # (M, row, col)

    def _assemble(self, A, D):
        """The sparse Jacobian [A_k, B_k] of the defects (kept rows, columns of the free
        unknowns; CSC, exact zeros dropped), B_k = blockdiag(J_r(log defect)⁻¹, I): the
        same matrix as :meth:`_assemble_reference`, from the structure built once."""
        Jr = right_jacobian_inverse(self.space, D[:, 0])
        data = np.concatenate([A.reshape(-1), Jr.reshape(-1), self._ones])[self._src]
        nz = data != 0.0
        if not nz.all():
            data = data[nz]
            rows, cols = self._row[nz], self._col[nz]
        else:
            rows, cols = self._row, self._col
        indptr = np.zeros(self._shape[1] + 1, dtype=np.int64)
        np.cumsum(np.bincount(cols, minlength=self._shape[1]), out=indptr[1:])
        return sp.csc_matrix((data, rows, indptr), shape=self._shape)

    def _assemble_reference(self, A, D):
        """:meth:`_assemble` by a COO → CSR conversion and row and column selection."""
        space, n, M = self.space, self.n, self.M
        b = 4 * n
        # sparsity pattern of the block bidiagonal Jacobian
        kk = np.arange(M)[:, None, None]
        r = np.arange(b)[None, :, None]
        c = np.arange(b)[None, None, :]
        rA = np.broadcast_to(kk * b + r, (M, b, b)).reshape(-1)
        cA = np.broadcast_to(kk * b + c, (M, b, b)).reshape(-1)
        cB = cA + b
        B = np.zeros((M, b, b))
        B[:, :n, :n] = right_jacobian_inverse(space, D[:, 0])
        B[:, n:, n:] = np.eye(3 * n)
        N = (M + 1) * b
        data = np.concatenate([A.reshape(-1), B.reshape(-1)])
        rr = np.concatenate([rA, rA])
        cc = np.concatenate([cA, cB])
        J = sp.csr_matrix((data, (rr, cc)), shape=(M * b, N))
        J.eliminate_zeros()
        return J[self.rows][:, self.free]

    def update(self, X, Z, delta, alpha):
        n, M = self.n, self.M
        full = np.zeros((M + 1) * 4 * n)
        full[self.free] = alpha * delta
        full = full.reshape(M + 1, 4, n)
        Xn = self.space.compose(X, self.space.exp(full[:, 0]))
        Zn = Z + full[:, 1:]
        return Xn, Zn


def solve_shooting(
    problem: Problem,
    dt: float = 0.01,
    guess: Trajectory | None = None,
    tol: float = 1e-12,
    max_iter: int = 50,
    verbose: bool = False,
    substeps: int = 4,
    fd_step: float = 1e-6,
    **_,
) -> ShootingTrajectory:
    """Solve ``problem`` by multiple shooting on the necessary conditions.

    Args:
        dt: knot spacing [s] (the shooting intervals; each segment gets round(T_i/dt) ≥ 2).
        guess: initial trajectory; default the direct solution at the same dt.
        tol: convergence when the max defect ≤ tol, or when Newton stalls at rounding level
            (no further decrease, max defect ≤ 1e-9·(1 + max |z|)).
        max_iter: Newton iteration limit.
        verbose: print one line per iteration (:func:`planner.progress.report`).
        substeps: RKMK4 steps per knot interval.
        fd_step: relative central-difference step for the flow Jacobians.

    Returns:
        A :class:`ShootingTrajectory` (a :class:`~planner.trajectory.Trajectory`).

    Raises:
        SolverError: Newton fails to drive the defects to zero.
    """
    with compiled.fixed_dispatch():  # one path (compiled or numpy flows) for the whole solve
        return _solve_shooting(problem, dt, guess, tol, max_iter, verbose, substeps, fd_step)


def _solve_shooting(problem, dt, guess, tol, max_iter, verbose, substeps, fd_step) -> ShootingTrajectory:
    t_start = time.perf_counter()
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ProblemError(f"substeps: expected a positive integer, got {substeps!r}")
    mesh = Mesh.build(problem.times, dt)
    if guess is None:
        guess = solve_direct(problem, dt=dt)
        guess_name = "direct"
    elif not isinstance(guess, Trajectory):
        raise ProblemError(f"guess: expected a planner Trajectory, got {type(guess).__name__}")
    else:
        if guess.space.group_kind != problem.space.group_kind or guess.space.dim != problem.space.dim:
            raise ProblemError(f"guess: trajectory is on {guess.space.name}, problem on {problem.space.name}")
        guess_name = "given"
    X, Z = initial_states(problem, mesh, guess)
    W = _pinned_waypoints(problem, X[mesh.waypoint_knots])
    X[mesh.waypoint_knots] = W
    Z[0, 0] = problem.v0
    Z[-1, 0] = problem.vT
    sh = _Shooting(problem, mesh, int(substeps), fd_step)

    def residual_of(D):
        return float(np.max(np.abs(D.reshape(-1)[sh.rows]))) if D.size else 0.0

    D = sh.defects(X, Z)
    res = residual_of(D)
    res_hist = [res]
    cost_hist = []
    it = 0
    converged = False
    stalled = False
    for it in range(1, max_iter + 1):
        scale = 1.0 + float(np.max(np.abs(Z)))
        if not np.isfinite(res):
            break
        if res <= tol:
            converged = True
            it -= 1
            break
        J = sh.jacobian(X, Z, D)
        try:
            delta = splu(J.tocsc()).solve(-D.reshape(-1)[sh.rows])
        except RuntimeError as exc:  # singular factor
            raise SolverError(
                f"shooting: singular Newton matrix ({exc})",
                SolverDiagnostics("shooting", it, res, cost_hist, "singular Jacobian"),
            ) from None
        alpha = 1.0
        accepted = False
        while alpha >= 1.0 / 64:
            Xn, Zn = sh.update(X, Z, delta, alpha)
            Dn = sh.defects(Xn, Zn)
            rn = residual_of(Dn)
            if np.isfinite(rn) and rn < res:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            # rounding level reached: Newton can no longer decrease the defects
            stalled = res <= 1e-9 * scale
            break
        X, Z, D, res = Xn, Zn, Dn, rn
        res_hist.append(res)
        cost_hist.append(float(evaluate_curve(problem, mesh, X, Z[:, 0], body_acceleration(problem, Z)).cost))
        report("shooting", it, f"[shooting] it {it:3d}  max defect = {res:.3e}  alpha = {alpha:g}  "
               f"J = {cost_hist[-1]:.10g}", cost=cost_hist[-1], residual=res, alpha=alpha, verbose=verbose)
    else:
        it = max_iter
    scale = 1.0 + float(np.max(np.abs(Z)))
    if not converged and res <= tol:
        converged = True
    converged = converged or stalled
    Dr = D.reshape(-1)[sh.rows]
    Dfull = D.copy()
    notes = {
        "guess": guess_name,
        "substeps": int(substeps),
        "intervals": mesh.num_intervals,
        "unknowns": int(sh.free.sum()),
        "defect_history": res_hist,
        "max_defect_x": float(np.max(np.abs(Dfull[:, 0]))),
        "max_defect_z": float(np.max(np.abs(np.where(sh.rows.reshape(D.shape)[:, 1:], Dfull[:, 1:], 0.0)))),
        "scale": scale,
        "stalled_at_rounding": bool(stalled),
    }
    info = SolverInfo(
        method="shooting",
        iterations=it,
        residual=float(np.max(np.abs(Dr))) if Dr.size else 0.0,
        cost_history=cost_hist,
        solve_time=time.perf_counter() - t_start,
        converged=converged,
        notes=notes,
    )
    if not converged:
        raise SolverError(
            f"shooting did not converge: max defect {res:.3e} after {it} iterations "
            f"(defects {['%.1e' % r for r in res_hist[-5:]]})",
            SolverDiagnostics("shooting", it, res, cost_hist, "not converged"),
        )
    return ShootingTrajectory(problem, mesh, X, Z, substeps, info)
