"""Unicycle trajectories: speeds (u, ω) as functions of t, θ = ∫ω, p = ∫u e(θ).

:class:`UnicycleTrajectory` is the common interface (that of :class:`planner.Trajectory`
plus the multiplier λ(t) and the raw derivative arrays); the body velocity is (u, 0, ω) at
every t by construction, so the knife-edge constraint holds identically.
:class:`DirectUnicycleTrajectory` is the direct methods' curve: on a knot interval
[t_k, t_k + h], u and ω are quintic Hermite polynomials with data Du, Dr, θ = θ_k + ∫ω
exactly and p = p_k + ∫ u e(θ) by Gauss quadrature on [t_k, t]
(:mod:`planner.unicycle.quadrature`). Its multiplier comes from the lateral equation
λ' = m E_y (:mod:`planner.unicycle.residual`), one constant per segment fitted to the normal
components ⟨E, S(v)⟩/⟨S(v), S(v)⟩.
"""

from __future__ import annotations


import numpy as np

from ..errors import SolverError
from ..interpolation import hermite_basis
from ..problem import Problem
from ..trajectory import SolverInfo, checked_times
from .quadrature import GTAU, GW, _gauss_integration_matrix, integrated_basis, wrap
from .residual import world_residual


#: the unicycle solvers report like the others (the same class, kept under this name)
UnicycleSolverInfo = SolverInfo


class UnicycleTrajectory:
    """A unicycle trajectory: speeds (u, ω) as functions of t, θ = ∫ω, p = ∫u e(θ).

    Same interface as :class:`planner.Trajectory` (``traj(t)``, ``velocity``,
    ``covariant_acceleration``, ``state``, ``sample``, ``clearance``, ``summary``, ``cost``,
    ``cost_terms``, ``times``, ``info``) plus :meth:`multiplier` λ(t) and
    :meth:`state_arrays` (u, ω and their derivatives up to the third). The body velocity
    is (u, 0, ω) at every t by construction: the knife-edge constraint holds identically.
    """

    problem: Problem
    info: UnicycleSolverInfo

    # subclasses implement state_arrays(t) -> dict(p (...,2), theta (...), u (...,4), r (...,4))
    def state_arrays(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def space(self):
        return self.problem.space

    @property
    def t0(self) -> float:
        return float(self.problem.times[0])

    @property
    def tf(self) -> float:
        return float(self.problem.times[-1])

    def _check_t(self, t) -> np.ndarray:
        return np.clip(checked_times(t, self.t0, self.tf), self.t0, self.tf)

    def _vel(self, s):
        u, r = s["u"], s["r"]
        z = np.zeros_like(u[..., 0])
        v = np.stack([u[..., 0], z, r[..., 0]], -1)
        v1 = np.stack([u[..., 1], z, r[..., 1]], -1)
        v2 = np.stack([u[..., 2], z, r[..., 2]], -1)
        v3 = np.stack([u[..., 3], z, r[..., 3]], -1)
        return v, v1, v2, v3

    def state(self, t):
        """Internal arrays (x, v, v', D²x) at times t (any shape), batched."""
        s = self.state_arrays(self._check_t(t))
        x = np.concatenate([s["p"], s["theta"][..., None]], -1)
        v, v1, _, _ = self._vel(s)
        w2 = v1 + self.space.metric.connection(v, v)
        return x, v, v1, w2

    def __call__(self, t):
        return self.state(t)[0]

    def velocity(self, t):
        """Body velocity (u, 0, ω), (..., 3)."""
        return self.state(t)[1]

    def body_acceleration(self, t):
        return self.state(t)[2]

    def covariant_acceleration(self, t):
        """D²x/dt² = (u', ωu, ω') in body coordinates, (..., 3)."""
        return self.state(t)[3]

    def points(self, t):
        return self.state(t)[0]

    def positions(self, t):
        return self.state_arrays(self._check_t(t))["p"]

    def configurations(self, t):
        return self.space.configuration(self.points(t))

    def derivatives(self, t):
        """(v, v', v'', v''') in body coordinates at t."""
        return self._vel(self.state_arrays(self._check_t(t)))

    def multiplier(self, t):
        """λ(t), the Lagrange multiplier of the knife-edge constraint (E = λ'Y + λS(v))."""
        raise NotImplementedError

    @property
    def times(self) -> np.ndarray:
        return self._times

    def sample(self, rate: float = 1000.0) -> dict:
        """Uniform samples at ``rate`` [Hz]: dict of arrays t, x, v, dv, w2, q, lam."""
        n = int(np.floor((self.tf - self.t0) * rate + 1e-9)) + 1
        t = self.t0 + np.arange(n) / rate
        x, v, a, w2 = self.state(t)
        return {"t": t, "x": x, "v": v, "dv": a, "w2": w2, "q": self.space.configuration(x), "lam": self.multiplier(t)}

    def clearance(self, rate: float = 2000.0) -> np.ndarray:
        """Minimum signed clearance to each disk, sampled at ``rate`` [Hz] [m]."""
        if not self.problem.obstacles:
            return np.zeros(0)
        n = int(np.ceil((self.tf - self.t0) * rate)) + 1
        t = np.linspace(self.t0, self.tf, n)
        t = np.union1d(t, self.times)
        p = self.positions(t)
        return np.array([np.min(np.linalg.norm(p - ob.center, axis=-1) - ob.radius) for ob in self.problem.obstacles])

    def clearance_profile(self, t) -> np.ndarray:
        p = self.positions(t)
        return np.array([np.linalg.norm(p - ob.center, axis=-1) - ob.radius for ob in self.problem.obstacles])

    def waypoint_errors(self) -> np.ndarray:
        """|x(T_i) − x_i| with the heading error wrapped to (−π, π]."""
        x = self.points(self.problem.times)
        d = x - self.problem.waypoints
        d[:, 2] = wrap(d[:, 2])
        return np.linalg.norm(d, axis=-1)

    def end_velocity_errors(self) -> tuple[float, float]:
        v = self.velocity(np.array([self.t0, self.tf]))
        return float(np.linalg.norm(v[0] - self.problem.v0)), float(np.linalg.norm(v[1] - self.problem.vT))

    def energy(self, max_step: float = 0.005) -> tuple[float, dict]:
        """J and its terms by 16-point Gauss quadrature on sub-intervals of at most
        ``max_step`` [s] (independent of the solver's rule)."""
        pr = self.problem
        sp = pr.space
        x, gw = np.polynomial.legendre.leggauss(16)
        edges = np.linspace(self.t0, self.tf, max(2, int(np.ceil((self.tf - self.t0) / max_step))) + 1)
        edges = np.union1d(edges, pr.times)
        a, b = edges[:-1, None], edges[1:, None]
        t = 0.5 * (a + b) + 0.5 * (b - a) * x
        wt = 0.5 * (b - a) * gw
        X, v, _, w2 = self.state(t)
        terms = {
            "acceleration": 0.5 * float(np.sum(wt * sp.metric.inner(w2, w2))),
            "velocity": 0.5 * pr.sigma * float(np.sum(wt * sp.metric.inner(v, v))),
        }
        for j, ob in enumerate(pr.obstacles):
            terms[f"obstacle {j}"] = 0.5 * float(np.sum(wt * ob.value(sp, X)))
        return float(sum(terms.values())), terms

    def summary(self) -> str:
        lines = [f"{self.info.method}: J = {self.cost:.8g}"]
        for k, v in self.cost_terms.items():
            lines.append(f"  {k:>14s}: {v:.8g}")
        for j, c in enumerate(self.clearance()):
            lines.append(f"  clearance to obstacle {j} (disk): {c:.4g} m")
        e0, e1 = self.end_velocity_errors()
        vy = float(np.max(np.abs(self.sample(1000.0)["v"][:, 1])))
        lam = self.multiplier(np.linspace(self.t0, self.tf, 501))
        lines.append(f"  max waypoint error: {np.max(self.waypoint_errors()):.2e}; end-velocity errors: {e0:.1e}, {e1:.1e}")
        lines.append(f"  max |vy| at 1 kHz: {vy:.1e}; lambda in [{np.nanmin(lam):.4g}, {np.nanmax(lam):.4g}]")
        lines.append(f"  iterations: {self.info.iterations}, residual: {self.info.residual:.2e}, "
                     f"solve time: {self.info.solve_time * 1e3:.1f} ms")
        return "\n".join(lines)

    def __repr__(self):
        return f"{type(self).__name__}({self.space!r}, J={self.cost:.8g})"


class DirectUnicycleTrajectory(UnicycleTrajectory):
    """The direct methods' curve: piecewise quintic Hermite (u, ω), exact θ, Gauss p.

    Args:
        z: the solver's unknowns; targets: the unwrapped waypoints; info: UnicycleSolverInfo.
        Du, Dr: (M, 6) Hermite data (value, first, second derivative at both ends) of u and
            ω per knot interval.
        pK, thK: (K, 2) and (K,) knot positions and headings.
        ev: the solver's evaluation at z (``cost``, ``terms``).
    """

    def __init__(self, problem, mesh, z, targets, info, Du, Dr, pK, thK, ev):
        self.problem = problem
        self.mesh = mesh
        self.z = z
        self.targets = targets
        self.info = info
        self._times = mesh.knots
        self.Du, self.Dr = Du, Dr
        self.pK, self.thK = pK, thK
        self.cost = ev.cost
        self.cost_terms = ev.terms
        self._init_multiplier()

    def _init_multiplier(self):
        """λ = c_i + m∫_{T_i}^t E_y on segment i (the lateral equation λ' = m E_y, which
        needs only second derivatives), with c_i the |S(v)|²-weighted least-squares fit of
        the pointwise estimate ⟨E, S⟩/⟨S, S⟩ from the normal components."""
        mesh = self.mesh
        tq = mesh.knots[:-1, None] + mesh.h[:, None] * GTAU[None, :]
        wq = mesh.h[:, None] * GW[None, :]
        Ey, ES, SS = self._lateral(tq)
        m = self.space.mass
        full = m * np.sum(wq * Ey, axis=1)
        self._lamK = np.concatenate([[0.0], np.cumsum(full)])  # m∫_{t_0}^{t_k} E_y
        loc = m * (mesh.h[:, None] * (Ey @ _gauss_integration_matrix().T))  # m∫_{t_k}^{t_q}
        Iq = self._lamK[:-1, None] + loc
        seg = mesh.segment_of_interval
        wk = mesh.waypoint_knots
        self._lam_c = np.zeros(self.problem.num_segments)
        for i in range(self.problem.num_segments):
            sel = seg == i
            I_rel = Iq[sel] - self._lamK[wk[i]]
            den = np.sum(wq[sel] * SS[sel])
            self._lam_c[i] = np.sum(wq[sel] * (ES[sel] - I_rel * SS[sel])) / den if den > 1e-300 else np.nan

    def _lateral(self, t):
        s = self.state_arrays(t)
        v, v1, v2, v3 = self._vel(s)
        E = world_residual(self.problem, s["p"], s["theta"], v, v1, v2, v3)
        S = self.space.constraint_tensor(v)
        return E[..., 1], self.space.metric.inner(E, S), self.space.metric.inner(S, S)

    def state_arrays(self, t):
        t = np.asarray(t, float)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = self.mesh.locate(tf)
        h = self.mesh.h[k]
        B = hermite_basis(tau, h, order=3)
        Du, Dr = self.Du[k], self.Dr[k]
        u = np.stack([np.sum(B[d] * Du, -1) for d in range(4)], -1)
        r = np.stack([np.sum(B[d] * Dr, -1) for d in range(4)], -1)
        th = self.thK[k] + np.sum(integrated_basis(tau, h) * Dr, -1)
        # p = p_k + ∫_{t_k}^{t} u e(θ): Gauss on [t_k, t]
        sub = tau[:, None] * GTAU[None, :]  # (T, G) local τ of the sub-nodes
        Bs = hermite_basis(sub, h[:, None], order=0)[0]
        us = np.sum(Bs * Du[:, None], -1)
        ths = self.thK[k][:, None] + np.sum(integrated_basis(sub, h[:, None]) * Dr[:, None], -1)
        wts = (tau * h)[:, None] * GW[None, :]
        p = self.pK[k] + np.stack([np.sum(wts * us * np.cos(ths), -1), np.sum(wts * us * np.sin(ths), -1)], -1)
        return {
            "p": p.reshape(shape + (2,)),
            "theta": th.reshape(shape),
            "u": u.reshape(shape + (4,)),
            "r": r.reshape(shape + (4,)),
        }

    def multiplier(self, t):
        """λ(t) estimated from the constrained necessary condition (Theorem 4.1): on segment
        i, λ = c_i + m∫_{T_i}^t E_y (the lateral component, λ' = m E_y), c_i fitted to
        ⟨E, S(v)⟩/⟨S(v), S(v)⟩ (the normal components) by |S|²-weighted least squares.
        NaN on a segment where S(v) ≡ 0 (u = ω = 0: no information on λ)."""
        t = self._check_t(t)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = self.mesh.locate(tf)
        h = self.mesh.h[k]
        sub = tf[:, None] - (tau * h)[:, None] * (1 - GTAU[None, :])  # Gauss nodes of [t_k, t]
        Ey = self._lateral(sub)[0]
        m = self.space.mass
        seg = self.mesh.segment_of_interval[k]
        wk = self.mesh.waypoint_knots
        lam = self._lam_c[seg] + self._lamK[k] - self._lamK[wk[seg]] + m * np.sum((tau * h)[:, None] * GW * Ey, axis=1)
        return lam.reshape(shape)


def check_clearance(traj: UnicycleTrajectory, diag, method: str = "unicycle direct") -> None:
    """SolverError (with ``diag``) if the sampled clearance to some disk is ≤ 0."""
    if traj.problem.obstacles:
        clr = traj.clearance()
        if np.any(clr <= 0):
            j = int(np.argmin(clr))
            raise SolverError(f"{method}: trajectory touches obstacle {j} (clearance {clr[j]:.3g} m)", diag)
