"""The direct method's transcription on a robot's joint space (numpy + Pinocchio).

The same C² quintic-Hermite curve in exponential charts as the Lie groups
(:mod:`planner.interpolation`, with the joints' product algebra), the same Gauss quadrature
and the same variation fields (q → q ⊕ η, η Hermite in the nodal unknowns), with a metric
M(q) that varies. At each quadrature point, with τ = rnea₀(q, v, v') and A = M⁻¹τ (the
covariant acceleration), the integrand is

    e = ½ τᵀ M⁻¹ τ + ½ σ vᵀ M v + ½ Σ V(q).

Under the variation (body / tangent coordinates, exact to first order)

    δq = η,   δv = η' + [v, η],   δv' = η'' + [v', η] + [v, η'],

so δτ = τ_q η + τ_v δv + M δv' with τ_q, τ_v from ``pin.computeRNEADerivatives`` and

    δ(½ τᵀM⁻¹τ) = Aᵀ δτ − ½ Aᵀ (δM) A,      (δM) A = ∂_q rnea₀(q, 0, A) η,
    δ(½ σ vᵀMv) = σ (Mv)ᵀ δv + ½ σ vᵀ ∂_q rnea₀(q, 0, v) η.

The gradient below is exactly this first variation tested against the Hermite space. The
Gauss–Newton matrix is that of the residuals r = L⁻¹τ and √σ Lᵀv (M = LLᵀ) with their
exact Jacobians — δr = L⁻¹δτ − (L⁻¹δL) r, L⁻¹δL = Φ(L⁻¹ δM L⁻ᵀ) (Φ: the strictly lower
part plus half the diagonal), δM from ∂_q rnea₀(q, 0, e_j) — plus the potentials' PSD
Hessians V'' ∇d ∇dᵀ. With the
``"identity"`` metric, τ = v' + ∇_v v and M = I.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .discretisation import GAUSS_TAU, GAUSS_WEIGHTS, gauss_newton_blocks, quadrature_times
from .evaluation import CurveEvaluation
from .interpolation import chart_end_data, chart_velocity_acceleration


def limit_barrier(m: np.ndarray, width: float):
    """Barrier in the margin m > 0 to a joint limit: β(m) = (w − m)³ / (m w³) for m < w,
    0 beyond (C² at m = w, ~1/m at the limit). Returns (β, β', β'') (inf where m ≤ 0)."""
    m = np.asarray(m, dtype=float)
    inside = m < width
    ok = m > 0
    ms = np.where(ok & inside, m, width)
    r = width - ms
    w3 = width**3
    b = r**3 / (ms * w3)
    db = (-3 * r**2 * ms - r**3) / (ms**2 * w3)
    ddb = (6 * r * ms**2 + 6 * r**2 * ms + 2 * r**3) / (ms**3 * w3)
    zero = ~inside & ok
    b, db, ddb = (np.where(zero, 0.0, x) for x in (b, db, ddb))
    return np.where(ok, b, np.inf), np.where(ok, db, 0.0), np.where(ok, ddb, 0.0)


class JointTranscription:
    """Energy, Galerkin gradient and Gauss–Newton blocks of a joint-space curve (the
    ``transcription`` capability of :class:`~planner.joint_space.JointSpace`)."""

    def __init__(self, space):
        self.space = space

    # ---- the curve at sample points ----------------------------------------------------------
    def _curve(self, mesh, X, V, A, tau, order=2, chart=None):
        space = self.space
        if chart is None:
            chart = chart_end_data(space, X[:-1], X[1:], V[1:], A[1:])
        xih, d1, s1 = chart
        B = mesh.basis(tau, order=order)  # (order+1, M, Q, 6)
        data = np.stack([np.zeros_like(xih), V[:-1], A[:-1], xih, d1, s1], axis=1)  # (M, 6, n)
        D = [B[d] @ data for d in range(order + 1)]  # each (M, Q, n)
        x = space.integrate(X[:-1][:, None, :], D[0])
        if order == 0:
            return chart, x, None, None
        v, a = chart_velocity_acceleration(space, D[0], D[1], D[2])
        return chart, x, v, a

    # ---- dynamics ---------------------------------------------------------------------------
    def _dynamics(self, q, v, a, want: bool, sigma: float):
        """τ, M, A = M⁻¹τ at points (P, ·) and, if ``want``, τ_q, τ_v, ∂_q(M A), ∂_q(M v)."""
        space = self.space
        P, n = v.shape
        if space.metric_name == "identity":
            alg = space.algebra
            tau = a + alg.connection(v, v)
            Mm = np.broadcast_to(np.eye(n), (P, n, n))
            out = {"tau": tau, "M": Mm, "A": tau}
            if want:
                G = alg.gamma  # G[i, j] = ∇_{e_i} e_j
                tv = alg.connection_matrix(v) + np.einsum("pj,ijk->pki", v, G)
                zero = np.zeros((P, n, n))
                out.update(tq=zero, tv=tv, dMA=zero, dMv=zero)
            return out
        model = space.model
        data = model.createData()
        tau = np.empty((P, n))
        Mm = np.empty((P, n, n))
        if want:
            tq = np.empty((P, n, n))
            tv = np.empty((P, n, n))
            for k in range(P):
                dq, dv, da = pin.computeRNEADerivatives(model, data, q[k], v[k], a[k])
                tq[k] = dq
                tv[k] = dv
                Mm[k] = da
                tau[k] = data.tau
        else:
            for k in range(P):
                tau[k] = pin.rnea(model, data, q[k], v[k], a[k])
                Mm[k] = pin.crba(model, data, q[k])
        Mm = 0.5 * (Mm + np.swapaxes(Mm, -1, -2))
        L = np.linalg.cholesky(Mm)
        Aacc = np.linalg.solve(Mm, tau[..., None])[..., 0]
        out = {"tau": tau, "M": Mm, "A": Aacc, "L": L}
        if want:
            zero = np.zeros(n)
            dMA = np.empty((P, n, n))
            for k in range(P):
                dMA[k] = pin.computeRNEADerivatives(model, data, q[k], zero, Aacc[k])[0]
            dMv = None
            if sigma > 0:
                dMv = np.empty((P, n, n))
                for k in range(P):
                    dMv[k] = pin.computeRNEADerivatives(model, data, q[k], zero, v[k])[0]
            out.update(tq=tq, tv=tv, dMA=dMA, dMv=dMv)
        return out

    def _factor_variation(self, q: np.ndarray, L: np.ndarray) -> np.ndarray:
        """L⁻¹ δL along each tangent direction, (P, n, n, n): Φ(L⁻¹ ∂_i M L⁻ᵀ) with ∂_i M
        from ∂_q rnea₀(q, 0, e_j) (only the Gauss–Newton matrix needs it)."""
        model = self.space.model
        data = model.createData()
        P, n = q.shape[0], self.space.nv
        zero = np.zeros(n)
        eye = np.eye(n)
        dM = np.empty((P, n, n, n))  # dM[p, :, j, i] = ∂(M e_j)/∂q_i
        for k in range(P):
            for j in range(n):
                dM[k, :, j, :] = pin.computeRNEADerivatives(model, data, q[k], zero, eye[j])[0]
        Linv = np.linalg.inv(L)
        X = np.einsum("pab,pbci,pdc->padi", Linv, dM, Linv, optimize=True)
        X *= (np.tril(np.ones((n, n)), -1) + 0.5 * eye)[None, :, :, None]
        return X

    # ---- potentials ---------------------------------------------------------------------------
    def _potentials(self, problem, q, om_flat, want: bool, t=None):
        """Feasibility, energy by term, and (if ``want``) dV (P, n), PSD HV (P, n, n);
        ``t`` (P,): the points' times since T_0 (moving spheres)."""
        space = self.space
        P = q.shape[0]
        n = space.nv
        terms = {}
        feasible = True
        dV = np.zeros((P, n)) if want else None
        HV = np.zeros((P, n, n)) if want else None
        # joint limits (bounded scalar joints)
        if space.limit_q.size:
            m = space.limit_margins(q)  # (P, 2, k)
            b, db, ddb = limit_barrier(m, space.limit_width[None, None, :])
            if np.any(m <= 0):
                feasible = False
                terms["joint limits"] = np.inf
            else:
                terms["joint limits"] = 0.5 * space.limit_tau * float(om_flat @ b.sum(axis=(1, 2)))
                if want:
                    sgn = np.array([1.0, -1.0])[None, :, None]  # ∂m/∂q: +1 lower, −1 upper
                    g = space.limit_tau * np.sum(db * sgn, axis=1)  # (P, k)
                    hdiag = space.limit_tau * np.sum(ddb, axis=1)
                    dV[:, space.limit_v] += g
                    HV[:, space.limit_v, space.limit_v] += hdiag
        rc = space.collision(problem.obstacles)
        nob = len(problem.obstacles)
        pot = np.zeros(nob + 1)  # per obstacle, then self collision
        if rc.num_pairs:
            res = rc.potentials(q, want=want, stop_at_collision=True, t=t)
            if not res["feasible"]:
                feasible = False
            else:
                pot = om_flat @ res["terms"]
                if want:
                    dV += res["dV"]
                    HV += res["H"]
        for j in range(nob):
            terms[f"obstacle {j}"] = 0.5 * pot[j] if feasible else np.inf
        if rc.num_pairs and np.any(rc.pair_obstacle() < 0):
            terms["self collision"] = 0.5 * pot[nob] if feasible else np.inf
        return feasible, terms, dV, HV

    # ---- the transcription protocol ------------------------------------------------------------
    def evaluate(self, problem, mesh, X, V, A, gradient, hessian, tau=GAUSS_TAU, weights=GAUSS_WEIGHTS):
        """The :class:`~planner.discretisation.CurveEvaluation` of nodal data (X, V, A)."""
        space = self.space
        n = space.nv
        sigma = problem.sigma
        chart, x, v, a = self._curve(mesh, X, V, A, tau)
        M_, Q = x.shape[:2]
        om = mesh.h[:, None] * weights[None, :]
        P = M_ * Q
        qf, vf, af, omf = x.reshape(P, -1), v.reshape(P, n), a.reshape(P, n), om.reshape(P)
        want = gradient or hessian
        feasible, pterms, dV, HV = self._potentials(problem, qf, omf, want,
                                                    quadrature_times(problem, mesh, tau).reshape(P))
        if not feasible:
            want = False
        dyn = self._dynamics(qf, vf, af, want, sigma)
        tau_, Mm, Aacc = dyn["tau"], dyn["M"], dyn["A"]
        Mv = (Mm @ vf[..., None])[..., 0]
        acc = 0.5 * float(omf @ np.sum(tau_ * Aacc, axis=-1))
        vel = 0.5 * sigma * float(omf @ np.sum(vf * Mv, axis=-1))
        terms = {"acceleration": acc, "velocity": vel}
        terms.update({k: val for k, val in pterms.items() if k.startswith("obstacle")})
        for k in ("self collision", "joint limits"):
            if k in pterms:
                terms[k] = pterms[k]
        cost = sum(terms.values()) if feasible else np.inf
        ev = CurveEvaluation(cost, terms, feasible, x, v, Aacc.reshape(M_, Q, n), chart=chart)
        if not want:
            return ev
        alg = space.algebra
        adv = alg.ad_matrix(vf)
        ada = alg.ad_matrix(af)
        tq, tv = dyn["tq"], dyn["tv"]
        T0 = tq + tv @ adv + Mm @ ada
        T1 = tv + Mm @ adv
        T = lambda B, y: (np.swapaxes(B, -1, -2) @ y[..., None])[..., 0]  # noqa: E731  Bᵀy
        g0 = T(T0, Aacc) - 0.5 * T(dyn["dMA"], Aacc)
        g1 = T(T1, Aacc)
        g2 = tau_.copy() if space.metric_name == "kinetic" else Aacc.copy()
        if sigma > 0:
            g0 += sigma * T(adv, Mv)
            if dyn["dMv"] is not None:
                g0 += 0.5 * sigma * T(dyn["dMv"], vf)
            g1 += sigma * Mv
        g0 += 0.5 * dV
        gu = np.stack([g0, g1, g2], axis=1) * omf[:, None, None]  # (P, 3, n)
        ev.gradient = (mesh.gradient_basis(tau) @ gu.reshape(M_, 3 * Q, n)).reshape(M_, 6 * n)

        def build():
            rows = 2 * n if sigma > 0 else n
            S = np.zeros((P, rows, n, 3))
            if "L" in dyn:
                L = dyn["L"]
                # exact Jacobians of the residuals r = L⁻¹τ and r_v = √σ Lᵀv:
                # δr = L⁻¹δτ − (L⁻¹δL) r,  δr_v = √σ (Lᵀδv + (L⁻¹δL)ᵀ Lᵀ v)
                X = self._factor_variation(qf, L)  # (P, n, n, n_dir): L⁻¹ δL per direction
                r = np.linalg.solve(L, tau_[..., None])[..., 0]
                S[:, :n, :, 0] = np.linalg.solve(L, T0) - np.einsum("paci,pc->pai", X, r)
                S[:, :n, :, 1] = np.linalg.solve(L, T1)
                S[:, :n, :, 2] = np.swapaxes(L, -1, -2)  # L⁻¹M = Lᵀ
                if sigma > 0:
                    Lt = np.sqrt(sigma) * np.swapaxes(L, -1, -2)
                    Ltv = (Lt @ vf[..., None])[..., 0]
                    S[:, n:, :, 0] = Lt @ adv + np.einsum("pcai,pc->pai", X, Ltv)
                    S[:, n:, :, 1] = Lt
            else:
                S[:, :n, :, 0] = T0
                S[:, :n, :, 1] = T1
                S[:, :n, :, 2] = np.eye(n)
                if sigma > 0:
                    S[:, n:, :, 0] = np.sqrt(sigma) * adv
                    S[:, n:, :, 1] = np.sqrt(sigma) * np.eye(n)
            S *= np.sqrt(omf)[:, None, None, None]
            out = np.empty((M_, 6 * n, 6 * n))
            return gauss_newton_blocks(S.reshape(M_, Q, rows, n, 3), mesh.quadrature_basis(tau),
                                       HV.reshape(M_, Q, n, n), mesh.b0_outer(tau, weights), out)

        ev.matrix_builder = build
        if hessian:
            ev.hessian = build()
        return ev

    def points(self, mesh, X, V, A, tau: np.ndarray, chart=None) -> np.ndarray:
        """Configurations of the curve at local points τ of every interval, (M, len(τ), nq)."""
        return self._curve(mesh, X, V, A, tau, order=0, chart=chart)[1]

    def clearance(self, problem, mesh, X, V, A, samples_per_interval: int = 8, chart=None) -> np.ndarray:
        """Minimum signed distance [m] to each obstacle on a grid ``samples_per_interval``
        times finer than the knots."""
        if not problem.obstacles:
            return np.zeros(0)
        tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
        x = self.points(mesh, X, V, A, tau, chart)
        rc = self.space.collision(problem.obstacles)
        t = None  # each sample at its time (where a sphere moves)
        if any(ob.moving for ob in problem.obstacles):
            t = quadrature_times(problem, mesh, tau).reshape(-1)
        return rc.min_clearances(x.reshape(-1, self.space.nq), pairs="world", t=t)[0][: len(problem.obstacles)]
