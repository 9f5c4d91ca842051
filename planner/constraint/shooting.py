"""Multiple shooting on the normal extremals of a velocity-constrained problem (Theorem 4.1 /
Corollary 4.4), for the knife edge on SE(2).

State y = (x, y, θ, u, u', u'', ω, ω', ω'', λ) (10 numbers). With v = (u, 0, ω) the
constrained condition E = Y λ' + S(v) λ of :mod:`planner.constraint.conditions` reads, in
the components of E (Y = (0, 1/m, 0), S(v) = (−ω/m, 0, u/J); a = u'' − uω², b = 2u'ω + uω',
e = (cos θ, sin θ), e⊥ = (−sin θ, cos θ), ∇V = Σ_r ∇_p V_r):

    u'''  = −λω/m + u'ω² + 2uωω' + bω + σu' − e·∇V/(2m)
    λ'    = m (2u''ω + 3u'ω' + uω'' + aω − σuω) + e⊥·∇V/2
    ω'''  = λu/J + σω'

plus p' = u e(θ), θ' = ω: an explicit ODE, integrated by classical RK4 with fixed substeps
(compiled, all shooting intervals in one call; flow Jacobians by central differences). Newton
on the defects (sparse LU):

* start: pose = x_0, u = u0, ω = ω0;
* inside a segment: y_{j+1} − Φ_j(y_j) = 0 (10);
* at an interior waypoint: pose of Φ_j = x_i, pose of y_{j+1} = x_i, (u, u', ω, ω')
  continuous (u'', ω'' and λ may jump);
* end: pose of Φ = x_N, u = uT, ω = ωT.

The system is square. Where (u, ω) vanishes on a whole segment the constraint carries no
information about λ (S(v) = 0: an abnormal extremal, Cor. 4.2) and the solver raises
SolverError instead of returning an arbitrary λ. The trajectory is the RK4 flow from the
node on the left (its J, clearance and certificate are those of that curve).
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .. import compiled
from ..discretisation import Mesh
from ..errors import SolverDiagnostics, SolverError
from ..kernel_types import F1, F2, F3, b1, f8, i8
from ..progress import report
from ..problem import Problem
from ..trajectory import SolverInfo, Trajectory
from . import shooting_reference
from .conditions import curve_energy
from .solve import check_problem, solve_constrained, with_constrained_kernels
from .transcription import knot_before

NSTATE = 10
_JIT = dict(cache=True, nogil=True)
#: the one signature each kernel called from Python is compiled for (:mod:`.kernel_types`)
SIGNATURES = {
    "flows": (F2, F1, F1, i8, f8, f8, f8, F2, F2, F1, F1, b1, f8, F2, F3),
    "dense": (F3, F1, F1, F1, f8, f8, f8, f8, F2, F2, F1, F1, F2, F2),
    "_rk4": (F1, f8, f8, i8, f8, f8, f8, F2, F2, F1, F1, F2),
}


@numba.njit(**_JIT)
def _rhs(y, m, Jz, sig, cen, r2, taus, out):
    """The normal extremals' vector field at y with static disks (:func:`_rhs_t` at t = 0
    without velocities)."""
    _rhs_t(y, 0.0, m, Jz, sig, cen, np.zeros_like(cen), r2, taus, out)


@numba.njit(**_JIT)
def _rhs_t(y, tt, m, Jz, sig, cen, vel, r2, taus, out):
    """The vector field at state y and time tt [s since T_0]: disk j centred at
    cen[j] + tt·vel[j] (a moving disk's potential enters only through its gradient at
    (p, t): the same equations)."""
    th = y[2]
    u, u1, u2, r, r1, r2_, lam = y[3], y[4], y[5], y[6], y[7], y[8], y[9]
    c = np.cos(th)
    s = np.sin(th)
    gx = 0.0
    gy = 0.0
    for j in range(cen.shape[0]):
        dx = y[0] - cen[j, 0] - tt * vel[j, 0]
        dy = y[1] - cen[j, 1] - tt * vel[j, 1]
        f = dx * dx + dy * dy - r2[j]
        w = -2.0 * taus[j] / (f * f)
        gx += w * dx
        gy += w * dy
    ge = c * gx + s * gy
    gn = -s * gx + c * gy
    a = u2 - u * r * r
    b = 2.0 * u1 * r + u * r1
    out[0] = u * c
    out[1] = u * s
    out[2] = r
    out[3] = u1
    out[4] = u2
    out[5] = -lam * r / m + u1 * r * r + 2.0 * u * r * r1 + b * r + sig * u1 - ge / (2.0 * m)
    out[6] = r1
    out[7] = r2_
    out[8] = lam * u / Jz + sig * r1
    out[9] = m * (2.0 * u2 * r + 3.0 * u1 * r1 + u * r2_ + a * r - sig * u * r) + 0.5 * gn


@numba.njit(**_JIT)
def _rk4(y, t0, h, steps, m, Jz, sig, cen, vel, r2, taus, grid):
    """``steps`` RK4 steps of size h from y at time t0 [s since T_0] (in place); the states
    into grid[0..steps] if grid has rows."""
    k1 = np.empty(NSTATE)
    k2 = np.empty(NSTATE)
    k3 = np.empty(NSTATE)
    k4 = np.empty(NSTATE)
    t = np.empty(NSTATE)
    keep = grid.shape[0] > 0
    if keep:
        grid[0] = y
    for n in range(steps):
        tn = t0 + n * h
        _rhs_t(y, tn, m, Jz, sig, cen, vel, r2, taus, k1)
        for i in range(NSTATE):
            t[i] = y[i] + 0.5 * h * k1[i]
        _rhs_t(t, tn + 0.5 * h, m, Jz, sig, cen, vel, r2, taus, k2)
        for i in range(NSTATE):
            t[i] = y[i] + 0.5 * h * k2[i]
        _rhs_t(t, tn + 0.5 * h, m, Jz, sig, cen, vel, r2, taus, k3)
        for i in range(NSTATE):
            t[i] = y[i] + h * k3[i]
        _rhs_t(t, tn + h, m, Jz, sig, cen, vel, r2, taus, k4)
        for i in range(NSTATE):
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if keep:
            grid[n + 1] = y


@numba.njit(**_JIT)
def flows(Y0, starts, durations, steps, m, Jz, sig, cen, vel, r2, taus, jac, eps, Phi, dPhi):
    """Φ_j(Y0[j]) from time starts[j] [s since T_0] over durations[j] (``steps`` RK4 steps
    each) and, with ``jac``, the Jacobians dPhi[j] (10×10) by central differences of step
    eps·(1 + |y_i|)."""
    J = Y0.shape[0]
    none = np.empty((0, NSTATE))
    for j in range(J):  # serial: safe under concurrent callers (solve_many's threads)
        h = durations[j] / steps
        y = Y0[j].copy()
        _rk4(y, starts[j], h, steps, m, Jz, sig, cen, vel, r2, taus, none)
        Phi[j] = y
        if jac:
            for i in range(NSTATE):
                e = eps * (1.0 + abs(Y0[j, i]))
                yp = Y0[j].copy()
                yp[i] += e
                _rk4(yp, starts[j], h, steps, m, Jz, sig, cen, vel, r2, taus, none)
                ym = Y0[j].copy()
                ym[i] -= e
                _rk4(ym, starts[j], h, steps, m, Jz, sig, cen, vel, r2, taus, none)
                for a in range(NSTATE):
                    dPhi[j, a, i] = (yp[a] - ym[a]) / (2.0 * e)


@numba.njit(**_JIT)
def dense(grid, knots, h, t, t_ref, m, Jz, sig, cen, vel, r2, taus, out, dout):
    """States at times t (and their derivatives): one RK4 step from the last grid point
    before t. grid (J, steps+1, 10), knots (J+1,), h (J,) the substeps; t_ref = T_0 (the
    disks' time origin)."""
    J = grid.shape[0]
    steps = grid.shape[1] - 1
    y = np.empty(NSTATE)
    none = np.empty((0, NSTATE))
    for n in range(t.shape[0]):
        j = min(max(knot_before(knots, t[n]), 0), J - 1)
        k = int(np.floor((t[n] - knots[j]) / h[j] + 1e-12))
        k = min(max(k, 0), steps - 1)
        tk = knots[j] + k * h[j]
        dt = t[n] - tk
        y[:] = grid[j, k]
        _rk4(y, tk - t_ref, dt, 1, m, Jz, sig, cen, vel, r2, taus, none)
        out[n] = y
        _rhs_t(y, t[n] - t_ref, m, Jz, sig, cen, vel, r2, taus, dout[n])


def kernels_now():
    """This module's kernels (compiled) or their numpy twins
    (:mod:`planner.constraint.shooting_reference`) while they are being built
    (:func:`planner.compiled.constrained`)."""
    return compiled.constrained(sys.modules[__name__], shooting_reference)


class _Layout:
    """Shooting nodes, their waypoint flags and the square defect system."""

    def __init__(self, problem: Problem, node_times: np.ndarray, is_wp: np.ndarray, targets: np.ndarray):
        self.problem = problem
        self.t = node_times
        self.J = node_times.size - 1
        self.durations = np.diff(node_times)
        self.is_wp = is_wp
        self.targets = targets
        self.wp_index = {int(n): i for i, n in enumerate(np.nonzero(is_wp)[0])}
        self._pattern()

    def residual(self, Y, Phi):
        pr = self.problem
        T = self.targets
        res = [Y[0, :3] - T[0], [Y[0, 3] - pr.v0[0], Y[0, 6] - pr.v0[2]]]
        for j in range(self.J):
            n = j + 1
            if n == self.J:
                i = self.wp_index[n]
                res += [Phi[j, :3] - T[i], [Phi[j, 3] - pr.vT[0], Phi[j, 6] - pr.vT[2]]]
            elif self.is_wp[n]:
                i = self.wp_index[n]
                res += [Phi[j, :3] - T[i], Y[n, :3] - T[i], (Y[n] - Phi[j])[[3, 4, 6, 7]]]
            else:
                res += [Y[n] - Phi[j]]
        return np.concatenate([np.asarray(r, float).reshape(-1) for r in res])

    def _pattern(self):
        """The residual is affine in (Y, Φ): F = C_Y vec(Y[:-1]) + C_Φ vec(Φ) + const; the two
        sparse selection matrices, row by row in :meth:`residual`'s order."""
        ry, cy, vy, rp, cp, vp = [], [], [], [], [], []
        row = 0

        def take(rows, cols, vals, r, c, v):
            rows.append(r), cols.append(c), vals.append(v)

        for k in (0, 1, 2, 3, 6):
            take(ry, cy, vy, row, k, 1.0)
            row += 1
        for j in range(self.J):
            n = j + 1
            if n == self.J:
                for k in (0, 1, 2, 3, 6):
                    take(rp, cp, vp, row, j * NSTATE + k, 1.0)
                    row += 1
            elif self.is_wp[n]:
                for k in range(3):
                    take(rp, cp, vp, row, j * NSTATE + k, 1.0)
                    row += 1
                for k in range(3):
                    take(ry, cy, vy, row, n * NSTATE + k, 1.0)
                    row += 1
                for k in (3, 4, 6, 7):
                    take(ry, cy, vy, row, n * NSTATE + k, 1.0)
                    take(rp, cp, vp, row, j * NSTATE + k, -1.0)
                    row += 1
            else:
                for k in range(NSTATE):
                    take(ry, cy, vy, row, n * NSTATE + k, 1.0)
                    take(rp, cp, vp, row, j * NSTATE + k, -1.0)
                    row += 1
        shape = (row, self.J * NSTATE)
        self.CY = sp.csr_matrix((vy, (ry, cy)), shape=shape)
        self.CP = sp.csr_matrix((vp, (rp, cp)), shape=shape)


class ShootingTrajectory(Trajectory):
    """The shooting solution: the RK4 flow of the normal-extremal system from the node
    states (u, ω and their derivatives are those of an extremal, vy ≡ 0); λ(t) from the
    state. J and the clearance are those of this curve."""

    nodal_curve = False

    def __init__(self, problem, layout: _Layout, Y, steps: int, info: SolverInfo):
        self.problem = problem
        self.space = problem.space
        self.layout = layout
        self.Y = np.asarray(Y, float)
        self.steps = int(steps)
        self.info = info
        sp_ = problem.space
        self._args = (sp_.mass, sp_.inertia_scalar, float(problem.sigma), *_timed_obstacle_arrays(problem))
        J = layout.J
        self.grid = np.empty((J, steps + 1, NSTATE))
        self.h = layout.durations / steps
        starts = layout.t[:-1] - problem.times[0]
        if kernels_now() is shooting_reference:  # all intervals in one vectorised call
            shooting_reference.grids(self.Y, starts, self.h, steps, *self._args, self.grid)
        else:
            for j in range(J):
                _rk4(self.Y[j].copy(), starts[j], self.h[j], steps, *self._args, self.grid[j])
        wk = np.nonzero(layout.is_wp)[0]
        self.mesh = Mesh(layout.t.copy(), np.diff(layout.t), wk, np.repeat(np.arange(wk.size - 1), np.diff(wk)))
        self.X = self.Y[:, :3].copy()
        self.V = np.stack([self.Y[:, 3], np.zeros(J + 1), self.Y[:, 6]], -1)
        self.A = np.stack([self.Y[:, 4], np.zeros(J + 1), self.Y[:, 7]], -1)
        self._chart = None
        self.cost, self.cost_terms = curve_energy(self)

    def _states(self, t):
        t = np.asarray(t, float)
        tf = compiled.kernel_array(t.reshape(-1))  # (read-only: another specialisation)
        out = np.empty((tf.size, NSTATE))
        dout = np.empty((tf.size, NSTATE))
        kernels_now().dense(self.grid, self.layout.t, self.h, tf, float(self.problem.times[0]), *self._args, out, dout)
        return out.reshape(t.shape + (NSTATE,)), dout.reshape(t.shape + (NSTATE,))

    def state(self, t):
        y, _ = self._states(self._check_t(t))
        z = np.zeros(y.shape[:-1])
        v = np.stack([y[..., 3], z, y[..., 6]], -1)
        a = np.stack([y[..., 4], z, y[..., 7]], -1)
        return y[..., :3], v, a, a + self.space.metric.connection(v, v)

    def derivatives(self, t):
        y, dy = self._states(self._check_t(t))
        z = np.zeros(y.shape[:-1])
        return (np.stack([y[..., 3], z, y[..., 6]], -1), np.stack([y[..., 4], z, y[..., 7]], -1),
                np.stack([y[..., 5], z, y[..., 8]], -1), np.stack([dy[..., 5], z, dy[..., 8]], -1))

    def multiplier(self, t):
        """λ(t) from the shooting state."""
        return self._states(self._check_t(t))[0][..., 9]

    def clearance(self, samples_per_interval: int = 8) -> np.ndarray:
        """Minimum signed clearance to each obstacle of this curve, on a grid
        ``samples_per_interval`` times finer than the shooting nodes (and at least 1 kHz)."""
        if not self.problem.obstacles:
            return np.zeros(0)
        n = max(samples_per_interval * self.layout.J, int(np.ceil((self.tf - self.t0) * 1000.0))) + 1
        t = np.linspace(self.t0, self.tf, n)
        x = self.points(t)
        ts = t - self.problem.times[0]  # a moving disk's centre at each sample's time
        return np.array([float(np.min(ob.clearance(self.space, x, ts))) for ob in self.problem.obstacles])

    def knot_data(self, knots):
        """(X, V, A, S_left, S_right) of this curve at ``knots`` (v'' from the state; its
        left limit at the shooting nodes from the flow arriving there)."""
        t = np.clip(np.asarray(knots, float), self.t0, self.tf)
        eps = 1e-12 * max(1.0, abs(self.tf))
        v, a, s, _ = self.derivatives(t)
        sl = self.derivatives(np.clip(t - eps, self.t0, self.tf))[2]
        return self.points(t), v, a, sl, s

    def __repr__(self) -> str:
        return f"ShootingTrajectory({self.space!r}, {self.layout.J} shooting intervals, J={self.cost:.8g})"


def _obstacle_arrays(problem):
    """(centres (O, 2) at T_0, ρ², τ) of the disks."""
    obs = problem.obstacles
    return (np.ascontiguousarray(np.array([ob.center for ob in obs], float).reshape(-1, 2)),
            np.array([ob.radius**2 for ob in obs], float), np.array([ob.tau for ob in obs], float))


def _timed_obstacle_arrays(problem):
    """(centres (O, 2) at T_0, velocities (O, 2), ρ², τ): what the timed kernels take."""
    cen, r2, taus = _obstacle_arrays(problem)
    vel = np.ascontiguousarray(np.array([ob.velocity for ob in problem.obstacles], float).reshape(-1, 2))
    return cen, vel, r2, taus


def solve_constrained_shooting(problem: Problem, dt: float = 0.02, guess=None, shoot_dt: float = 0.1,
                               step: float = 1e-3, tol: float = 1e-11, max_iter: int = 30,
                               verbose: bool = False) -> ShootingTrajectory:
    """Multiple shooting for the unicycle, started from the direct solution.

    Args:
        dt: knot spacing of the direct solve that gives the start (if ``guess`` is None).
        guess: a trajectory to start from (a direct solution: its λ from ``multiplier``).
        shoot_dt: target length of the shooting intervals [s].
        step: target RK4 step [s].
        tol: defect tolerance (max-norm, relative to 1 + the state scale).

    Raises:
        SolverError: abnormal or degenerate multiplier problem, Newton failure.
    """
    return with_constrained_kernels(problem, _solve, problem, dt, guess, shoot_dt, step, tol, max_iter, verbose)


def _solve(problem, dt, guess, shoot_dt, step, tol, max_iter, verbose) -> ShootingTrajectory:
    t0 = time.perf_counter()
    check_problem(problem)
    if guess is None:
        guess = solve_constrained(problem, dt=dt)
    T = problem.times
    targets = guess.points(T).copy()
    targets[:, :2] = problem.waypoints[:, :2]
    targets[:, 2] = problem.waypoints[:, 2] + 2 * np.pi * np.round((targets[:, 2] - problem.waypoints[:, 2]) / (2 * np.pi))
    nodes, is_wp = [np.array([T[0]])], [True]
    for i in range(problem.num_segments):
        n = max(1, int(np.ceil((T[i + 1] - T[i]) / shoot_dt - 1e-9)))
        nodes.append(np.linspace(T[i], T[i + 1], n + 1)[1:])
        is_wp += [False] * (n - 1) + [True]
    node_t = np.concatenate(nodes)
    node_t[np.nonzero(is_wp)[0]] = T
    is_wp = np.array(is_wp)
    lay = _Layout(problem, node_t, is_wp, targets)
    steps = max(2, int(np.ceil(np.max(lay.durations) / step)))
    spc = problem.space
    for i in range(problem.num_segments):
        v = guess.velocity(np.linspace(T[i], T[i + 1], 201))
        S = spc.velocity_constraint.tensor(spc.metric, v)[..., 0]
        if np.max(np.sqrt(spc.metric.inner(S, S))) < 1e-8:
            raise SolverError(
                f"unicycle shooting: abnormal extremal on segment {i} ({T[i]} s to {T[i + 1]} s): the "
                f"velocity (u, omega) vanishes there (max |v| = {float(np.max(np.abs(v))):.1e}), so S(v) = 0 "
                f"and the knife-edge constraint gives no information about the multiplier lambda "
                f"(Corollary 4.2: lambda' Y + lambda S(v) = 0 has nonzero solutions); the normal "
                f"shooting system is singular",
                SolverDiagnostics(method="unicycle shooting", message="abnormal extremal"))
    Y = np.zeros((lay.J + 1, NSTATE))
    x = guess.points(node_t)
    v, a, s, _ = guess.derivatives(node_t)
    Y[:, 0:3] = x
    Y[:, 3], Y[:, 4], Y[:, 5] = v[:, 0], a[:, 0], s[:, 0]
    Y[:, 6], Y[:, 7], Y[:, 8] = v[:, 2], a[:, 2], s[:, 2]
    lam = np.asarray(guess.multiplier(node_t), float) if hasattr(guess, "multiplier") else np.zeros(node_t.size)
    Y[:, 9] = np.nan_to_num(lam)
    Y[np.nonzero(is_wp)[0], :3] = targets
    scale = 1.0 + np.max(np.abs(Y))
    args = (spc.mass, spc.inertia_scalar, float(problem.sigma), *_timed_obstacle_arrays(problem))
    starts = np.ascontiguousarray(node_t[:-1] - T[0])  # each shooting interval's start since T_0
    Phi = np.empty((lay.J, NSTATE))
    dPhi = np.empty((lay.J, NSTATE, NSTATE))

    def evaluate(Yc, jac):
        kernels_now().flows(np.ascontiguousarray(Yc[:-1]), starts, lay.durations, steps, *args, jac, 1e-6, Phi, dPhi)
        F = lay.residual(Yc, Phi)
        if not jac:
            return F, None
        Jm = lay.CY + lay.CP @ sp.block_diag(list(dPhi), format="csr")
        return F, Jm.tocsc()

    history = []
    converged = False
    it = 0
    fnorm = np.inf
    for it in range(1, max_iter + 1):
        F, Jm = evaluate(Y, True)
        fnorm = float(np.max(np.abs(F)))
        history.append(fnorm)
        report("unicycle shooting", it, f"[unicycle shooting] it {it:2d} max defect = {fnorm:.3e}",
               residual=fnorm, verbose=verbose)
        if not np.isfinite(fnorm):
            break
        if fnorm < tol * scale:
            converged = True
            break
        lam_cols = np.arange(lay.J) * NSTATE + 9
        cn = np.sqrt(np.asarray(Jm.multiply(Jm).sum(axis=0)).reshape(-1))
        if np.any(cn[lam_cols] < 1e-12 * np.max(cn)):
            bad = int(np.argmin(cn[lam_cols]))
            raise SolverError(
                f"unicycle shooting: the defects do not depend on the multiplier lambda at shooting node "
                f"{bad} (t = {node_t[bad]:.4g} s): the multiplier problem is degenerate there "
                f"(abnormal extremal, Cor. 4.2)",
                SolverDiagnostics("unicycle shooting", it, fnorm, history, "degenerate multiplier"))
        try:
            dx = splu(Jm).solve(-F)
        except RuntimeError:
            raise SolverError(
                "unicycle shooting: singular Newton matrix (degenerate multiplier problem or abnormal extremal)",
                SolverDiagnostics("unicycle shooting", it, fnorm, history, "singular Jacobian")) from None
        if not np.all(np.isfinite(dx)):
            raise SolverError("unicycle shooting: Newton step not finite (degenerate multiplier problem)",
                              SolverDiagnostics("unicycle shooting", it, fnorm, history, "ill-conditioned Jacobian"))
        alpha = 1.0
        while alpha > 1e-6:
            Yn = Y.copy()
            Yn[:-1] += alpha * dx.reshape(lay.J, NSTATE)
            Fn, _ = evaluate(Yn, False)
            if np.all(np.isfinite(Fn)) and np.max(np.abs(Fn)) < (1 - 1e-4 * alpha) * fnorm + 1e-14 * scale:
                break
            alpha *= 0.5
        else:
            break
        Y = Yn
    diag = SolverDiagnostics("unicycle shooting", it, fnorm, history)
    if not converged:
        diag.message = "not converged"
        raise SolverError(f"unicycle shooting did not converge (max defect {fnorm:.2e})", diag)
    info = SolverInfo("unicycle shooting", it, fnorm, [], converged=True)
    info.notes.update(shooting_intervals=lay.J, rk4_steps_per_interval=steps, defect_history=history)
    traj = ShootingTrajectory(problem, lay, Y, steps, info)
    info.cost_history = [traj.cost]
    info.solve_time = time.perf_counter() - t0
    return traj
