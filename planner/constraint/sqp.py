"""SQP on the constrained transcription: banded KKT steps, an ℓ1 merit line search.

Each iteration solves the KKT system of the local model at z (unknowns d, multiplier
change Δμ of the defects c)

    [H  Gᵀ] [ d ]     [ g + Gᵀμ + H δ ]
    [G  0 ] [Δμ ] = − [ c + G δ       ]

over the free unknowns, where δ is the prescribed step of the pinned unknowns — nonzero
only for constrained velocity components not yet at their target 0 (a start from a relaxed
solution, see :mod:`planner.constraint.solve`): a full step reaches the constraint, a
shortened one moves part of the way, so the line search makes the continuation from the
relaxed curve onto the constraint. H is the Hessian of the Lagrangian J + μᵀc when it
curves upwards along the step (Newton), else the Gauss–Newton Hessian of J. The unknowns
are scaled by diag(H)^{-1/2} (velocity data) and the defect rows by their norms; with
each interval's multipliers between its two knots the matrix is banded (half-bandwidths
about two knots) and is factorised by LAPACK's banded LU with partial pivoting (dgbtrf).

The line search (halving) takes the first step that keeps every Gauss node outside the
obstacles and decreases the ℓ1 merit φ = J + ρ(Σ|c| + Σ|z_pinned − target|),
ρ ≥ 2 max |multipliers|; a rejected full step is retried once with a second-order
correction (the same factorisation, right-hand side the defects at the trial point: the
Maratos effect of the ℓ1 merit near the solution). Convergence: the targets reached, defects
below ``ctol``·(1 + max |x|) (:data:`FINE_CTOL` by default) and a full step — or the distance to the solution that the
contraction of the full steps predicts — below ``tol``; or, at the rounding floor, J and the
defects stagnant over three iterations.

Relation to the Riemannian Gauss–Newton loop (:func:`planner.direct._gauss_newton`): the
same rules — Armijo backtracking that refuses any step putting a quadrature point inside an
obstacle, the rounding-floor stop, :class:`~planner.trajectory.SolverInfo` — in a loop of its
own, because the step is another linear system (an indefinite KKT matrix, banded LU; the
Riemannian loop's banded Cholesky needs its SPD Gauss–Newton matrix) and acceptance needs a
merit function (the cost alone cannot rank points that violate the defects).
"""

from __future__ import annotations

import sys

import numba
import numpy as np
from scipy.linalg.lapack import dgbtrf, dgbtrs

from .. import compiled
from ..errors import SolverDiagnostics, SolverError
from ..kernel_types import B1, F1, F2, F3, FF2, I2, f8, i8
from ..progress import report
from ..trajectory import SolverInfo
from . import sqp_reference
from .transcription import NL, Layout, evaluate

_JIT = dict(cache=True, nogil=True)
#: the defect tolerance of the convergence test, relative to 1 + max |x| (the default; a
#: coarse ladder level's is looser, :data:`planner.constraint.solve.COARSE_CTOL`)
FINE_CTOL = 1e-11
#: the one signature each kernel is compiled for (:mod:`.kernel_types`)
SIGNATURES = {
    "kkt_scaling": (I2, I2, B1, F3, F3, F1, F1),
    "assemble_kkt": (I2, I2, B1, F3, F3, F2, F2, F2, F2, F1, F1, f8, f8, i8, i8, FF2, F1),
    "lagrangian_gradient": (I2, F3, F3, F2, F2, F2, F1),
    "local_forms": (F2, F3, F2),
}


@numba.njit(**_JIT)
def kkt_scaling(cidx, midx, kkt_pose, H, Gj, s, r):
    """s: diag(H)^{-1/2} on the free velocity data (1 on poses and where diag(H) ≤ 0);
    r: 1/‖row of G·S‖ on the multiplier rows (1 elsewhere)."""
    M = cidx.shape[0]
    N = s.shape[0]
    for i in range(N):
        s[i] = 0.0
        r[i] = 1.0
    for k in range(M):
        for a in range(NL):
            ca = cidx[k, a]
            if ca >= 0:
                s[ca] += H[k, a, a]
    for i in range(N):
        if kkt_pose[i] or s[i] <= 0.0:
            s[i] = 1.0
        else:
            s[i] = 1.0 / np.sqrt(s[i])
    for k in range(M):
        for c in range(3):
            acc = 0.0
            for a in range(NL):
                ca = cidx[k, a]
                if ca >= 0:
                    x = Gj[k, c, a] * s[ca]
                    acc += x * x
            r[midx[k, c]] = 1.0 / np.sqrt(acc) if acc > 0.0 else 1.0


@numba.njit(**_JIT)
def assemble_kkt(cidx, midx, mult_row, H, Gj, grad, cons, mu, delta, s, r, damping, reg, kl, ku, ab, rhs):
    """The scaled KKT matrix in LAPACK's general band storage (ab[kl + ku + i − j, j]) and
    its right-hand side (see the module docstring)."""
    M = cidx.shape[0]
    N = rhs.shape[0]
    for j in range(N):
        rhs[j] = 0.0
        for i in range(ab.shape[0]):
            ab[i, j] = 0.0
    d0 = kl + ku
    for k in range(M):
        for a in range(NL):
            ca = cidx[k, a]
            if ca < 0:
                continue
            acc = grad[k, a]
            for c in range(3):
                acc += Gj[k, c, a] * mu[k, c]
            for b in range(NL):
                acc += H[k, a, b] * delta[k, b]
            rhs[ca] -= s[ca] * acc
            for b in range(NL):
                cb = cidx[k, b]
                if cb >= 0:
                    ab[d0 + ca - cb, cb] += s[ca] * H[k, a, b] * s[cb]
            for c in range(3):
                mc = midx[k, c]
                v = s[ca] * Gj[k, c, a] * r[mc]
                ab[d0 + mc - ca, ca] += v
                ab[d0 + ca - mc, mc] += v
        for c in range(3):
            mc = midx[k, c]
            acc = cons[k, c]
            for b in range(NL):
                acc += Gj[k, c, b] * delta[k, b]
            rhs[mc] = -r[mc] * acc
            ab[d0, mc] -= reg
    if damping > 0.0:
        for j in range(N):
            if not mult_row[j]:
                ab[d0, j] += damping


@numba.njit(**_JIT)
def lagrangian_gradient(idx, H, Gj, grad, mu, dl, out):
    """out[z] = Σ_intervals (g + Gᵀμ + H dl) scattered to the unknowns z (all, pinned too)."""
    M = idx.shape[0]
    for i in range(out.shape[0]):
        out[i] = 0.0
    for k in range(M):
        for a in range(NL):
            acc = grad[k, a]
            for c in range(3):
                acc += Gj[k, c, a] * mu[k, c]
            for b in range(NL):
                acc += H[k, a, b] * dl[k, b]
            out[idx[k, a]] += acc


@numba.njit(**_JIT)
def local_forms(grad, H, dl):
    """(Σ g·d, Σ dᵀHd) over the intervals' local blocks."""
    M = grad.shape[0]
    lin = 0.0
    quad = 0.0
    for k in range(M):
        for a in range(NL):
            da = dl[k, a]
            if da == 0.0:
                continue
            lin += grad[k, a] * da
            acc = 0.0
            for b in range(NL):
                acc += H[k, a, b] * dl[k, b]
            quad += da * acc
    return lin, quad


def kernels_now():
    """This module's kernels (compiled) or their numpy twins
    (:mod:`planner.constraint.sqp_reference`) while they are being built
    (:func:`planner.compiled.constrained`)."""
    return compiled.constrained(sys.modules[__name__], sqp_reference)


class KKT:
    """Work arrays and the last factorisation of the banded KKT matrix of one layout."""

    def __init__(self, lay: Layout):
        self.lay = lay
        self.ab = np.zeros((2 * lay.kl + lay.ku + 1, lay.N), order="F")
        self.rhs = np.zeros(lay.N)
        self.s = np.ones(lay.N)
        self.r = np.ones(lay.N)
        self.kkt_pose = np.zeros(lay.N, dtype=np.bool_)
        self.kkt_pose[lay.kkt_of_z[lay.free & lay.pose]] = True
        self.mult_row = np.zeros(lay.N, dtype=np.bool_)
        self.mult_row[lay.midx.reshape(-1)] = True
        self.zpos = np.ascontiguousarray(lay.kkt_of_z[lay.free])
        self.factor = None
        self._ab_rhs = None  # band storage that only :meth:`rhs_for` writes (the factor keeps self.ab)

    def solve(self, ev, mu, delta_local, damping: float = 0.0):
        """(d over z — zero on pinned unknowns —, Δμ (M, 3)), or None if the matrix is
        singular."""
        lay = self.lay
        k = kernels_now()
        k.kkt_scaling(lay.cidx, lay.midx, self.kkt_pose, ev.hessian, ev.jacobian, self.s, self.r)
        k.assemble_kkt(lay.cidx, lay.midx, self.mult_row, ev.hessian, ev.jacobian, ev.gradient, ev.defects, mu, delta_local,
                     self.s, self.r, float(damping), 1e-14, lay.kl, lay.ku, self.ab, self.rhs)
        lu, piv, info = dgbtrf(self.ab, lay.kl, lay.ku, overwrite_ab=1)
        if info != 0:
            self.factor = None
            return None
        self.factor = (lu, piv)
        return self._back(self.rhs)

    def rhs_for(self, ev, mu, delta_local, damping: float = 0.0) -> np.ndarray:
        """The right-hand side :meth:`solve` would factorise with, for another pinned move
        ``delta_local``, in the scaling of the last solve (the same assembly kernel, into
        work arrays of its own: the last factorisation stays)."""
        lay = self.lay
        if self._ab_rhs is None:
            self._ab_rhs = np.zeros_like(self.ab, order="F")
        rhs = np.zeros(lay.N)
        kernels_now().assemble_kkt(lay.cidx, lay.midx, self.mult_row, ev.hessian, ev.jacobian, ev.gradient,
                                   ev.defects, mu, delta_local, self.s, self.r, float(damping), 1e-14, lay.kl,
                                   lay.ku, self._ab_rhs, rhs)
        return rhs

    def _back(self, rhs):
        lay = self.lay
        lu, piv = self.factor
        sol, info = dgbtrs(lu, lay.kl, lay.ku, rhs, piv)
        if info != 0 or not np.all(np.isfinite(sol)):
            return None
        d = np.zeros(lay.nz)
        d[lay.free] = self.s[self.zpos] * sol[self.zpos]
        return d, (self.r * sol)[lay.midx]

    def correction(self, defects):
        """The second-order correction: the minimum-norm step (in the last matrix's metric)
        that removes ``defects`` to first order."""
        if self.factor is None:
            return None
        rhs = np.zeros(self.lay.N)
        rhs[self.lay.midx.reshape(-1)] = -(self.r[self.lay.midx] * defects).reshape(-1)
        out = self._back(rhs)
        return None if out is None else out[0]


def _violation(ev, pending: float) -> float:
    return float(np.sum(np.abs(ev.defects))) + pending


def _continuation_step(lay, kkt, ev, z, target, mu, beta, cmax, c_ok, trials: int = 5):
    """One predictor step of the continuation onto the pinned targets: the pinned unknowns
    move by β·(target − z), the free ones by the KKT step of the Gauss–Newton model at ``ev``
    (level 1). The step is affine in β (one matrix, the right-hand side linear in the pinned
    move), so a rejected β is halved within the step — up to ``trials`` values of β, one
    factorisation, a second right-hand side (:meth:`KKT.rhs_for` at β = 0) and
    back-substitution — as a line search on the homotopy parameter. Returns (z, Δμ, ev at the trial (level 0), β taken) for the first β whose
    step is collision-free, keeps the defects below max(c_ok, current) and J finite, else
    None."""
    pinned = ~lay.free
    gap = np.where(pinned, target - z, 0.0)
    out = kkt.solve(ev, mu, (beta * gap)[lay.idx], 1e-10)
    if out is None:
        return None
    d_b, dmu_b = out
    base = None
    b = beta
    for trial in range(trials):
        if trial == 0:
            d, dmu = d_b, dmu_b
        else:
            if base is None:  # the step at β = 0 (the same factorisation)
                base = kkt._back(kkt.rhs_for(ev, mu, lay.zero_local))
                if base is None:
                    return None
            f = b / beta
            d = base[0] + f * (d_b - base[0])
            dmu = base[1] + f * (dmu_b - base[1])
        zt = z + d + b * gap
        if b == 1.0:
            zt[pinned] = target[pinned]
        et = evaluate(lay, zt, 0)
        if (et.feasible and np.isfinite(et.cost) and et.cost <= 10 * ev.cost + 1.0
                and float(np.max(np.abs(et.defects))) <= max(c_ok, cmax)):
            return zt, dmu, et, b
        b *= 0.5
    return None


class _State:
    """The SQP iterate and what the steps share."""

    def __init__(self, lay, z, mu, ev):
        self.lay, self.z, self.mu, self.ev = lay, z, mu, ev
        self.rho = 1.0
        self.full = False
        self.newton = self.soc = 0
        self.step = np.inf
        self.slack = 20 * np.finfo(float).eps * np.sqrt(lay.M * 8.0)


def _sqp_step(st: _State, kkt: KKT, notes: dict):
    """One SQP iteration with the pinned unknowns where they are: Newton (else
    Gauss–Newton) KKT step, ℓ1 merit line search with a second-order correction. Returns
    (accepted, alpha, exact)."""
    lay, z, mu = st.lay, st.z, st.mu
    ev = st.ev
    if ev.hessian is None or not ev.exact:
        ev = evaluate(lay, z, 2, mu)
    exact = False
    for damping in (0.0, 1e-3, 1e-1):  # Newton, then damped Newton (Levenberg) on the scaled unknowns
        out = kkt.solve(ev, mu, lay.zero_local, damping)
        if out is not None:
            d, dmu = out
            if kernels_now().local_forms(ev.gradient, ev.hessian, d[lay.idx])[1] > 0:
                exact = True
                break
    if not exact:  # Gauss–Newton model (positive semidefinite), damped
        ev = evaluate(lay, z, 1)
        out = kkt.solve(ev, mu, lay.zero_local, 1e-10)
        if out is None:
            out = kkt.solve(ev, mu, lay.zero_local, 1e-6)
        if out is None:
            notes["stopped"] = "singular KKT matrix"
            return False, 0.0, exact
        d, dmu = out
    st.newton += exact
    mu_new = mu + dmu
    st.rho = max(st.rho, 2.0 * float(np.max(np.abs(mu_new))))
    rho, slack = st.rho, st.slack
    viol = float(np.sum(np.abs(ev.defects)))
    phi = ev.cost + rho * viol
    dphi = kernels_now().local_forms(ev.gradient, ev.hessian, d[lay.idx])[0] - rho * viol
    bound = lambda a: phi + 1e-4 * a * min(dphi, 0.0) + slack * abs(phi)  # noqa: E731
    alpha = 1.0
    while alpha > 1e-10:
        zt = z + alpha * d
        et = evaluate(lay, zt, 2 if (alpha == 1.0 and st.full) else 0, mu_new)
        if et.feasible:
            if et.cost + rho * float(np.sum(np.abs(et.defects))) <= bound(alpha):
                break
            if alpha == 1.0:  # second-order correction of the full step
                dc = kkt.correction(et.defects)
                if dc is not None:
                    ec = evaluate(lay, zt + dc, 0)
                    if ec.feasible and ec.cost + rho * float(np.sum(np.abs(ec.defects))) <= bound(1.0):
                        zt, et = zt + dc, ec
                        st.soc += 1
                        break
        alpha *= 0.5
    else:
        notes["stopped"] = "line search failed"
        return False, 0.0, exact
    st.z = zt
    st.mu = mu + alpha * dmu
    st.step = float(np.max(np.abs(alpha * d[lay.free]) / (1 + np.abs(zt[lay.free]))))
    st.ev = et if et.hessian is not None else evaluate(lay, zt, 2, st.mu)
    st.full = alpha == 1.0
    return True, alpha, exact


def sqp(lay: Layout, z: np.ndarray, target: np.ndarray, mu: np.ndarray | None = None, tol: float = 1e-9,
        max_iter: int = 100, verbose: bool = False, label: str = "direct", ctol: float = FINE_CTOL):
    """Minimise J(z) subject to the defects c(z) = 0 and the pinned unknowns at ``target``
    (see the module docstring). Returns (z, μ, info, ev) with ev the evaluation at z
    (level 2: the Lagrangian's Hessian).

    While pinned unknowns are off their targets (a relaxed start), the iterations are a
    predictor–corrector continuation: a predictor step moves the pinned unknowns by β of
    their distance to the target and the others by the Gauss–Newton KKT step, taken whole if
    it stays collision-free and keeps the defects below 1e-2·(1 + max |x|); a rejected β is
    halved within the same iteration (down to β/16, :func:`_continuation_step`), the β taken
    doubles for the next predictor (up to 1). If no β is taken, a corrector — an SQP
    iteration at fixed pins — and β is quartered. ``ctol``: the defect tolerance of the
    convergence test, relative to 1 + max |x| (a coarse ladder level's solution only starts
    the next level: :mod:`planner.constraint.solve` passes a looser one there).

    Raises:
        SolverError: the start touches an obstacle.
    """
    M = lay.M
    mu = np.zeros((M, 3)) if mu is None else np.array(mu, float).reshape(M, 3)
    pinned = ~lay.free
    z = np.array(z, float)
    pending = bool(np.any(z[pinned] != target[pinned]))
    ev = evaluate(lay, z, 1 if pending else 2, mu)
    if not ev.feasible:
        raise SolverError("initial guess touches an obstacle",
                          SolverDiagnostics(method=label, message="infeasible start"))
    kkt = KKT(lay)
    st = _State(lay, z, mu, ev)
    history = [ev.cost]
    defect_hist = []
    notes = {}
    it = 0
    converged = False
    scale = 1.0 + float(np.max(np.abs(z[lay.pose])))
    ctol = ctol * scale
    c_ok = 1e-2 * scale
    beta = 1.0
    continuation = 0
    prev_step, prev_full = np.inf, False
    for it in range(1, max_iter + 1):
        if pending:
            if st.ev.hessian is None:
                st.ev = evaluate(lay, st.z, 1, st.mu)
            out = _continuation_step(lay, kkt, st.ev, st.z, target, st.mu, beta,
                                     float(np.max(np.abs(st.ev.defects))), c_ok)
            if out is not None:
                st.z, dmu, _, beta = out
                st.mu = st.mu + dmu
                continuation += 1
                pending = bool(np.any(st.z[pinned] != target[pinned]))
                beta = min(1.0, 2 * beta)
                st.ev = evaluate(lay, st.z, 1 if pending else 2, st.mu)
                st.full = False
                history.append(st.ev.cost)
                c_now = float(np.max(np.abs(st.ev.defects)))
                report(label, it, f"[{label}] it {it:3d}  J = {st.ev.cost:.12g}  |c| = {c_now:.2e}  "
                       f"continuation, beta = {beta:g}", cost=st.ev.cost, residual=c_now, verbose=verbose)
                continue
            # no β down to β/16 kept clear: a corrector, then the predictor again from β/4 (at
            # the corrector's point, where the β rejected here may pass)
            beta *= 0.25
            if beta < 1e-6:
                notes["stopped"] = "continuation onto the constraint failed"
                break
        ok, alpha, exact = _sqp_step(st, kkt, notes)
        if not ok:
            if pending and beta >= 1e-6:
                continue
            break
        cmax = float(np.max(np.abs(st.ev.defects)))
        history.append(st.ev.cost)
        report(label, it, f"[{label}] it {it:3d}  J = {st.ev.cost:.12g}  |c| = {cmax:.2e}  step = {st.step:.2e}  "
               f"alpha = {alpha:g}  {'newton' if exact else 'gauss-newton'}  rho = {st.rho:.2g}"
               + ("  (corrector)" if pending else ""), cost=st.ev.cost, residual=cmax, step=st.step,
               alpha=alpha, verbose=verbose)
        if pending:
            continue
        defect_hist.append(cmax)
        rate = st.step / prev_step if alpha == 1.0 and prev_full else 1.0
        prev_step, prev_full = st.step, alpha == 1.0
        if alpha == 1.0 and cmax < ctol and (st.step < tol or (rate < 0.5 and rate / (1 - rate) * st.step < 0.1 * tol)):
            # the step, or the distance to the solution that the contraction rate θ of the full
            # steps predicts, θ/(1 − θ)·|step|, is below the tolerance (as in the Riemannian loop)
            converged = True
            break
        if (len(defect_hist) > 3 and max(defect_hist[-3:]) < 1e3 * ctol
                and max(abs(c - history[-1]) for c in history[-4:]) <= st.slack * abs(history[-1])):
            # rounding floor: J and the defects stagnant over three iterations
            converged = True
            notes["stopped"] = "rounding floor"
            break
    z, mu, ev = st.z, st.mu, st.ev
    if ev.hessian is None or not ev.exact:
        ev = evaluate(lay, z, 2, mu)
    cmax = float(np.max(np.abs(ev.defects)))
    kres = np.zeros(lay.nz)
    kernels_now().lagrangian_gradient(lay.idx, ev.hessian, ev.jacobian, ev.gradient, mu, lay.zero_local, kres)
    res = float(np.max(np.abs(kres[lay.free]), initial=0.0))
    if not converged and not pending and st.step < 1e-7 and cmax < 10 * ctol:
        converged = True
    notes.update(defect=cmax, step=st.step, newton_steps=st.newton, continuation_steps=continuation,
                 second_order_corrections=st.soc, unknowns=int(lay.nf), defects=3 * M)
    info = SolverInfo(method=label, iterations=it, residual=res, cost_history=history, converged=converged,
                      notes=notes)
    return z, mu, info, ev
