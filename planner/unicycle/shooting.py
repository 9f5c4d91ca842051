"""Multiple shooting on the normal extremals of the unicycle (Theorem 4.1 / Cor. 4.4).

State y = (x, y, θ, u, u', u'', ω, ω', ω'', λ) (10 numbers). With v = (u, 0, ω) and
E = v''' + F(x, v, v', v'') the Riemannian residual of :func:`planner.unicycle.residual.body_residual`
(F is E with v''' = 0: the general formulas D⁴x + R(D²x, v)v − σD²x + ½ grad V), the
constrained necessary condition E = λ'Y + λS(v) reads

    (u''', ω''') = (λS(v) − F)_(x, θ),     λ' = (F − λS(v))_y / Y_y,

plus p' = u (cos θ, sin θ), θ' = ω: an explicit ODE for the 10-state (λ is in the state).
The flow over each shooting interval is computed by classical RK4 with fixed substeps, for
all intervals at once; flow Jacobians by the complex step (exact to round-off). Newton
drives the defects to zero:

* start: pose = x_0, u = u0, ω = ω0;
* inside a segment: y_{j+1} − Φ_j(y_j) = 0 (10);
* at an interior waypoint: pose of Φ_j = x_i, pose of y_{j+1} = x_i, and (u, u', ω, ω')
  continuous (C², so D²x continuous; u'', ω'' and λ may jump);
* end: pose of Φ = x_N, u = uT, ω = ωT.

The system is square (10 unknowns per shooting interval). Where (u, ω) vanishes on a
whole segment the constraint carries no information about λ (S(v) = 0: an abnormal
extremal, Cor. 4.2, the λ columns of the Jacobian vanish) and the solver raises
SolverError instead of returning an arbitrary λ.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import SolverDiagnostics, SolverError
from ..problem import Problem
from .direct import solve_unicycle_direct
from .residual import body_residual
from .space import check_unicycle_problem
from .trajectory import UnicycleSolverInfo, UnicycleTrajectory, check_clearance

NSTATE = 10


def rhs(problem: Problem, y: np.ndarray) -> np.ndarray:
    """dy/dt of the normal-extremal system, batched over leading axes (complex-safe)."""
    sp = problem.space
    p, th = y[..., 0:2], y[..., 2]
    u, u1, u2, r, r1, r2, lam = (y[..., k] for k in range(3, 10))
    z = np.zeros_like(u)
    v = np.stack([u, z, r], -1)
    v1 = np.stack([u1, z, r1], -1)
    v2 = np.stack([u2, z, r2], -1)
    F = body_residual(problem, p, th, v, v1, v2, np.zeros_like(v))
    S = _constraint_tensor(sp, v)
    Yy = sp.constraint_field()[1]
    rest = lam[..., None] * S - F
    u3 = rest[..., 0]
    r3 = rest[..., 2]
    dlam = -rest[..., 1] / Yy
    c, s = np.cos(th), np.sin(th)
    return np.stack([u * c, u * s, r, u1, u2, u3, r1, r2, r3, dlam], -1)


def _constraint_tensor(sp, v):
    # S(v) = −𝕀⁻¹ ad_vᵀ e^y (complex-safe version of Unicycle.constraint_tensor)
    ad = np.einsum("...i,ijk->...kj", v, sp.metric.structure)  # ad[k, j] = Σ v_i c[i, j, k]
    cov = -np.einsum("...ji,j->...i", ad, sp.constraint_covector())
    return cov @ sp.metric.inertia_inv.T


def third_derivatives(problem: Problem, y: np.ndarray):
    """(u''', ω''', λ') at states y."""
    d = rhs(problem, y)
    return d[..., 5], d[..., 8], d[..., 9]


def rk4_step(problem, y, h):
    h = np.asarray(h)[..., None] if np.ndim(h) else h
    k1 = rhs(problem, y)
    k2 = rhs(problem, y + 0.5 * h * k1)
    k3 = rhs(problem, y + 0.5 * h * k2)
    k4 = rhs(problem, y + h * k3)
    return y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def flow(problem, y0, durations, steps: int, keep=False):
    """RK4 flow of states y0 (J, ..., 10) over durations (J,) with ``steps`` substeps."""
    h = (durations / steps).reshape((-1,) + (1,) * (y0.ndim - 1))
    y = y0
    grid = [y0] if keep else None
    for _ in range(steps):
        k1 = rhs(problem, y)
        k2 = rhs(problem, y + 0.5 * h * k1)
        k3 = rhs(problem, y + 0.5 * h * k2)
        k4 = rhs(problem, y + h * k3)
        y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        if keep:
            grid.append(y)
    return (y, np.stack(grid, axis=1)) if keep else y


class _Layout:
    def __init__(self, problem: Problem, node_times: np.ndarray, seg_start: np.ndarray, targets: np.ndarray):
        self.problem = problem
        self.t = node_times  # (J+1,)
        self.J = node_times.size - 1
        self.durations = np.diff(node_times)
        self.is_wp = seg_start  # bool (J+1,): node is a waypoint
        self.targets = targets
        wp_nodes = np.nonzero(seg_start)[0]
        self.wp_index = {int(n): i for i, n in enumerate(wp_nodes)}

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
        return np.concatenate([np.asarray(r).reshape(-1) for r in res])


def solve_unicycle_shooting(
    problem: Problem,
    dt: float = 0.02,
    guess=None,
    shoot_dt: float = 0.1,
    step: float = 5e-4,
    tol: float = 1e-12,
    max_iter: int = 30,
    verbose: bool = False,
) -> "ShootingUnicycleTrajectory":
    """Multiple shooting for the unicycle, started from the direct solution.

    Args:
        dt: knot spacing of the direct solve that gives the initial guess (if ``guess`` is
            None).
        guess: a UnicycleTrajectory to start from (its λ via ``multiplier``).
        shoot_dt: target length of the shooting intervals [s].
        step: target RK4 step [s].
        tol: defect tolerance (max-norm, relative to 1 + the state scale).

    Raises:
        SolverError: abnormal/degenerate multiplier problem, Newton failure.
    """
    t0 = time.perf_counter()
    check_unicycle_problem(problem)
    if guess is None:
        guess = solve_unicycle_direct(problem, dt=dt)
    T = problem.times
    targets = guess.points(T).copy()
    targets[:, :2] = problem.waypoints[:, :2]
    # the pinned headings are the waypoints' up to the winding the guess took
    targets[:, 2] = problem.waypoints[:, 2] + 2 * np.pi * np.round((targets[:, 2] - problem.waypoints[:, 2]) / (2 * np.pi))
    nodes, is_wp = [np.array([T[0]])], [True]
    for i in range(problem.num_segments):
        n = max(1, int(np.ceil((T[i + 1] - T[i]) / shoot_dt - 1e-9)))
        tt = np.linspace(T[i], T[i + 1], n + 1)[1:]
        nodes.append(tt)
        is_wp += [False] * (n - 1) + [True]
    node_t = np.concatenate(nodes)
    node_t[np.nonzero(is_wp)[0]] = T
    is_wp = np.array(is_wp)
    lay = _Layout(problem, node_t, is_wp, targets)
    steps = max(2, int(np.ceil(np.max(lay.durations) / step)))
    # abnormality check on the guess: S(v) = 0 on a whole segment
    sp = problem.space
    for i in range(problem.num_segments):
        ts = np.linspace(T[i], T[i + 1], 201)
        v = guess.velocity(ts)
        Sn = np.sqrt(sp.metric.inner(sp.constraint_tensor(v), sp.constraint_tensor(v)))
        vmax = float(np.max(np.abs(v)))
        if np.max(Sn) < 1e-8:
            raise SolverError(
                f"unicycle shooting: abnormal extremal on segment {i} ({T[i]} s to {T[i + 1]} s): the "
                f"velocity (u, omega) vanishes there (max |v| = {vmax:.1e}), so S(v) = 0 and the "
                f"knife-edge constraint gives no information about the multiplier lambda "
                f"(Corollary 4.2: lambda' Y + lambda S(v) = 0 has nonzero solutions); the normal "
                f"shooting system is singular",
                SolverDiagnostics(method="unicycle shooting", message="abnormal extremal"),
            )
    # initial states
    Y = np.zeros((lay.J + 1, NSTATE))
    s = guess.state_arrays(node_t)
    Y[:, 0:2] = s["p"]
    Y[:, 2] = s["theta"]
    Y[:, 3:6] = s["u"][:, :3]
    Y[:, 6:9] = s["r"][:, :3]
    lam = np.asarray(guess.multiplier(node_t), float)
    Y[:, 9] = np.nan_to_num(lam)
    Y[np.nonzero(is_wp)[0], :3] = targets
    nunk = lay.J * NSTATE
    scale = 1.0 + np.max(np.abs(Y), axis=0)

    def evaluate(Yc, jac=False):
        Y0 = Yc[:-1]
        if not jac:
            Phi = flow(problem, Y0, lay.durations, steps)
            return lay.residual(Yc, Phi), None
        eps = 1e-30
        pert = np.broadcast_to(Y0[:, None, :], (lay.J, NSTATE + 1, NSTATE)).astype(complex)
        pert = pert + 1j * eps * np.concatenate([np.zeros((1, NSTATE)), np.eye(NSTATE)])[None]
        out = flow(problem, pert, lay.durations, steps)
        Phi = out[:, 0].real
        dPhi = out[:, 1:].imag.transpose(0, 2, 1) / eps  # (J, 10 out, 10 in)
        F = lay.residual(Yc, Phi)
        # Jacobian by assembling the (linear) residual map around Phi/Y
        Jm = np.zeros((F.size, nunk))
        base = F
        # residual is affine in (Y, Phi): probe with unit vectors (cheap, no integration)
        for j in range(lay.J):
            for k in range(NSTATE):
                col = j * NSTATE + k
                Yp = Yc.copy()
                Yp[j, k] += 1.0
                Pp = Phi.copy()
                Pp[j] += dPhi[j][:, k]
                Jm[:, col] = lay.residual(Yp, Pp) - base
        return F, Jm

    history = []
    converged = False
    it = 0
    fnorm = np.inf
    F = None
    for it in range(1, max_iter + 1):
        F, Jm = evaluate(Y, jac=True)
        fnorm = float(np.max(np.abs(F)))
        history.append(fnorm)
        if verbose:
            print(f"[unicycle shooting] it {it:2d} max defect = {fnorm:.3e}")
        if fnorm < tol * float(np.max(scale)):
            converged = True
            break
        # degeneracy of the multiplier columns
        lam_cols = np.arange(lay.J) * NSTATE + 9
        cn = np.linalg.norm(Jm, axis=0)
        if np.max(cn[lam_cols] / np.maximum(np.max(cn), 1e-300)) < 1e-12 or np.any(cn[lam_cols] < 1e-14 * np.max(cn)):
            bad = int(np.argmin(cn[lam_cols]))
            raise SolverError(
                f"unicycle shooting: the defects do not depend on the multiplier lambda at shooting node "
                f"{bad} (t = {node_t[bad]:.4g} s): the multiplier problem is degenerate there "
                f"(abnormal extremal, Cor. 4.2)",
                SolverDiagnostics("unicycle shooting", it, fnorm, history, "degenerate multiplier"),
            )
        colscale = np.where(cn > 0, 1.0 / np.where(cn > 0, cn, 1.0), 1.0)
        try:
            dx = colscale * np.linalg.solve(Jm * colscale[None, :], -F)
        except np.linalg.LinAlgError:
            raise SolverError(
                "unicycle shooting: singular Newton matrix (degenerate multiplier problem or abnormal extremal)",
                SolverDiagnostics("unicycle shooting", it, fnorm, history, "singular Jacobian"),
            ) from None
        if not np.all(np.isfinite(dx)) or np.max(np.abs(Jm @ dx + F)) > 1e-6 * (1 + fnorm):
            raise SolverError(
                "unicycle shooting: Newton matrix numerically singular; the multiplier problem is "
                "degenerate (abnormal extremal, Cor. 4.2)",
                SolverDiagnostics("unicycle shooting", it, fnorm, history, "ill-conditioned Jacobian"),
            )
        alpha = 1.0
        while alpha > 1e-6:
            Yn = Y.copy()
            Yn[:-1] += alpha * dx.reshape(lay.J, NSTATE)
            Fn, _ = evaluate(Yn)
            if np.all(np.isfinite(Fn)) and np.max(np.abs(Fn)) < (1 - 1e-4 * alpha) * fnorm + 1e-14:
                break
            alpha *= 0.5
        else:
            break
        Y = Yn
    diag = SolverDiagnostics("unicycle shooting", it, fnorm, history)
    if not converged:
        diag.message = "not converged"
        raise SolverError(f"unicycle shooting did not converge (max defect {fnorm:.2e})", diag)
    info = UnicycleSolverInfo("unicycle shooting", it, fnorm, [], converged=True)
    cn = np.linalg.norm(Jm, axis=0)
    cond = float(np.linalg.cond(Jm / np.where(cn > 0, cn, 1.0)[None, :]))
    info.notes.update(shooting_intervals=lay.J, rk4_steps_per_interval=steps, defect_history=history,
                      jacobian_condition=cond)
    traj = ShootingUnicycleTrajectory(problem, lay, Y, steps, info)
    info.solve_time = time.perf_counter() - t0
    check_clearance(traj, diag, "unicycle shooting")
    return traj


class ShootingUnicycleTrajectory(UnicycleTrajectory):
    """The shooting solution: RK4 flow of the normal-extremal system from the node states;
    at any t, one RK4 step from the last grid point before t (so u, ω and their
    derivatives are those of an extremal, and vy = 0 by construction); λ(t) from the state.
    """

    def __init__(self, problem, layout: _Layout, Y, steps, info):
        self.problem = problem
        self.layout = layout
        self.info = info
        self.steps = steps
        self.Y = Y
        _, grid = flow(problem, Y[:-1], layout.durations, steps, keep=True)  # (J, steps+1, 10)
        self.grid = grid
        self.h = layout.durations / steps
        self._times = layout.t
        self.cost, self.cost_terms = self.energy()

    def _y(self, t):
        t = np.asarray(t, float)
        tf = t.reshape(-1)
        lay = self.layout
        j = np.clip(np.searchsorted(lay.t, tf, side="right") - 1, 0, lay.J - 1)
        k = np.clip(np.floor((tf - lay.t[j]) / self.h[j] + 1e-12).astype(int), 0, self.steps - 1)
        dtau = tf - (lay.t[j] + k * self.h[j])
        y = rk4_step(self.problem, self.grid[j, k], dtau)
        return y.reshape(t.shape + (NSTATE,))

    def state_arrays(self, t):
        y = self._y(t)
        u3, r3, _ = third_derivatives(self.problem, y)
        return {
            "p": y[..., 0:2],
            "theta": y[..., 2],
            "u": np.concatenate([y[..., 3:6], u3[..., None]], -1),
            "r": np.concatenate([y[..., 6:9], r3[..., None]], -1),
            "lam": y[..., 9],
        }

    def multiplier(self, t):
        """λ(t) from the shooting state."""
        return self._y(self._check_t(t))[..., 9]
