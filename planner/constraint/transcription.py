"""The constrained Hermite transcription: knot poses, Hermite body velocities, defects.

For a space with a velocity constraint the curve cannot be a chart-Hermite interpolant
(a polynomial in exponential coordinates is not tangent to a non-integrable distribution).
Instead the body velocity is the interpolant and the curve is its flow: on a knot interval
[t_k, t_k + h]

    v(t) = Σ_j B_j(τ) D_j      (quintic Hermite: v, v', v'' at both knots; τ = (t − t_k)/h)
    x(t) = x_k · flow of x' = x·v from t_k,

so a velocity constraint on v holds at every t once its components' nodal data vanish
(v = B w). On SE(2) — the one group implemented, written for the unicycle — the flow is
θ(t) = θ_k + ∫ω (exact, the integrated basis) and p(t) = p_k + ∫ R(θ)(vx, vy) by the
8-point Gauss rule (from t_k to the Gauss nodes by the Lagrange-interpolant integration
matrix). Unknowns are the nodal data of every knot,

    X_k (pose), V_k = v, A_k = v', S_k = v'' (left limit; the right limit too at an
    interior waypoint, where D³x of a minimiser may jump),

and every knot interval carries a defect

    c_k = x_{k+1} − x_k − (∫ R(θ)(vx, vy), ∫ω)    (3 numbers, world frame),

so that the cost, the obstacle terms and the defects each couple two neighbouring knots:
the KKT matrix of the SQP (:mod:`planner.constraint.sqp`) is banded.
J = ∫ ½(‖D²x‖² + σ‖v‖² + Σ V_r(x, t)) with D²x = (vx' − ω vy, vy' + ω vx, ω') and
‖·‖² = m x² + m y² + J θ² (the flat metric of R² × S¹) is integrated by the same rule.

A disk obstacle V = τ/(|p − c(t)|² − ρ²) may move (c(t) = c + ċ (t − T_0)): its centre is
taken at each Gauss node's time (``Layout.node_centers``, fixed by the mesh), so the
derivatives in the unknowns are the static formulas at that centre.

:func:`evaluate` returns the cost by term, the defects and, per interval, the gradient
(24), the Gauss–Newton Hessian of the cost (24×24), the Hessian of the Lagrangian
J + μᵀc (given the defect multipliers μ) and the defect Jacobian (3×24), from the compiled
kernels below.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np

from .. import compiled
from ..discretisation import Mesh
from ..evaluation import CurveEvaluation
from ..interpolation import _hermite_monomial_coeffs, hermite_basis
from ..kernel_types import F1, F2, F3, F4, f8, i8
from . import transcription_reference

GAUSS_NODES = 8
_GX, _GW = np.polynomial.legendre.leggauss(GAUSS_NODES)
GTAU = 0.5 * (_GX + 1.0)
GW = 0.5 * _GW

# local unknowns of one knot interval: knot k then knot k+1, each (X, V, A, S) × 3
NL = 24
_POSE0, _POSE1 = 0, 12


def integrated_basis(tau, h) -> np.ndarray:
    """∫_0^{τh} B0 dt of the quintic Hermite basis (data as t-derivatives), (..., 6)."""
    tau, h = np.broadcast_arrays(np.asarray(tau, float), np.asarray(h, float))
    C = _hermite_monomial_coeffs()
    P = np.stack([tau ** (k + 1) / (k + 1) for k in range(6)], axis=-1)
    scale = np.stack([np.ones_like(h), h, h**2, np.ones_like(h), h, h**2], axis=-1)
    return np.einsum("...k,kj->...j", P, C) * scale * h[..., None]


@lru_cache(maxsize=None)
def gauss_integration_matrix() -> np.ndarray:
    """A[g, g'] = ∫_0^{τ_g} ℓ_{g'}(s) ds for the Lagrange basis on the Gauss nodes."""
    G = GAUSS_NODES
    Vd = np.vander(2 * GTAU - 1, G, increasing=True)
    coef = np.linalg.inv(Vd)  # ℓ_j(x) = Σ_k coef[k, j] x^k, x = 2τ − 1
    A = np.zeros((G, G))
    for g in range(G):
        x = 2 * GTAU[g] - 1
        ints = np.array([(x ** (k + 1) - (-1) ** (k + 1)) / (k + 1) for k in range(G)]) * 0.5
        A[g] = ints @ coef
    return A


class Layout:
    """Unknowns of the transcription on one mesh, their pins and the KKT ordering.

    The unknown vector z holds per knot k the 12 numbers (X, V, A, S)_k (S the left limit
    of v''), then at each interior waypoint the right limit of v'' (3). ``idx`` (M, 24)
    maps each interval's local unknowns (X, V, A, S of knot k — S the right limit —, then
    of knot k+1) into z. Pinned (not free): the waypoint poses, the end velocities and the
    constrained velocity components of every knot (their value is driven to the target 0
    by the SQP, see :mod:`planner.constraint.sqp`).

    KKT order: the free unknowns knot by knot with each interval's three defect multipliers
    between its two knots; ``cidx`` (M, 24) and ``midx`` (M, 3) give an interval's entries
    in it (−1: pinned), ``kl``/``ku`` the band widths.
    """

    def __init__(self, problem, mesh: Mesh):
        space = problem.space
        self.problem = problem
        self.mesh = mesh
        self.n = space.dim
        K = mesh.knots.size
        M = mesh.num_intervals
        self.K, self.M = K, M
        wk = mesh.waypoint_knots
        inner = wk[1:-1]
        self.nz = 12 * K + 3 * inner.size
        base = 12 * np.arange(K)
        sr = base + 9  # right limit of S: the same slot except at interior waypoints
        sr = sr.copy()
        sr[inner] = 12 * K + 3 * np.arange(inner.size)
        self.sr = sr
        ks = np.arange(M)
        off = np.arange(3)
        left = np.concatenate([base[ks, None] + np.arange(9), sr[ks, None] + off], axis=1)
        right = base[ks + 1, None] + np.arange(12)
        self.idx = np.ascontiguousarray(np.concatenate([left, right], axis=1))  # (M, 24)
        free = np.ones(self.nz, dtype=bool)
        free[(base[wk, None] + off).reshape(-1)] = False  # waypoint poses
        free[base[0] + 3 + off] = False  # v0
        free[base[-1] + 3 + off] = False  # vT
        con = space.velocity_constraint
        self.constrained = np.zeros(self.nz, dtype=bool)
        if con is not None:
            for i in con.indices:
                for d in (3, 6, 9):
                    self.constrained[base + d + i] = True
                self.constrained[sr[inner] + i] = True
        free &= ~self.constrained
        self.free = free
        self.pose = np.zeros(self.nz, dtype=bool)
        self.pose[(base[:, None] + off).reshape(-1)] = True
        # KKT order: sort keys (knot index; right limits just after their knot; multipliers
        # of interval k at k + 0.5)
        knot_of = np.empty(self.nz)
        knot_of[: 12 * K] = np.repeat(np.arange(K), 12)
        knot_of[12 * K:] = np.repeat(inner, 3) + 0.25
        fz = np.nonzero(free)[0]
        keys = np.concatenate([knot_of[fz], np.repeat(ks, 3) + 0.5])
        order = np.argsort(keys, kind="stable")
        pos = np.empty(order.size, dtype=np.int64)
        pos[order] = np.arange(order.size)
        self.nf = fz.size
        self.N = order.size
        cmap = -np.ones(self.nz, dtype=np.int64)
        cmap[fz] = pos[: fz.size]
        self.kkt_of_z = cmap
        self.cidx = np.ascontiguousarray(cmap[self.idx])
        self.midx = np.ascontiguousarray(pos[fz.size:].reshape(M, 3))
        span = np.concatenate([self.cidx, self.midx], axis=1)
        lo = np.where(span >= 0, span, np.iinfo(np.int64).max).min(axis=1)
        hi = span.max(axis=1)
        self.kl = self.ku = int(np.max(hi - lo))
        # Hermite basis at the Gauss nodes, per interval
        h = mesh.h
        B = hermite_basis(GTAU[None, :], h[:, None], order=1)
        self.B0 = np.ascontiguousarray(B[0])  # (M, G, 6)
        self.B1 = np.ascontiguousarray(B[1])
        self.IB = np.ascontiguousarray(integrated_basis(GTAU[None, :], h[:, None]))  # (M, G, 6)
        self.IB1 = np.ascontiguousarray(integrated_basis(np.ones(1)[None, :], h[:, None])[:, 0])  # (M, 6)
        self.Aint = gauss_integration_matrix()
        self.h = np.ascontiguousarray(h)
        obs = problem.obstacles
        self.centers = np.ascontiguousarray(np.array([ob.center for ob in obs], float).reshape(-1, 2))
        # a moving disk's centre at each Gauss node's time since T_0: c + ċ t, (M, G, nob, 2)
        vel = np.array([ob.velocity for ob in obs], float).reshape(-1, 2)
        tq = (mesh.knots[:-1, None] - problem.times[0]) + h[:, None] * GTAU[None, :]
        self.node_centers = np.ascontiguousarray(self.centers[None, None] + tq[:, :, None, None] * vel[None, None])
        self.r2 = np.array([ob.radius**2 for ob in obs], float)
        self.taus = np.array([ob.tau for ob in obs], float)
        self.mass = float(space.mass)
        self.inertia = float(space.inertia_scalar)
        self.sigma = float(problem.sigma)
        self.zero_mu = np.zeros((M, 3))
        self.zero_local = np.zeros((M, NL))

    # ---- nodal data <-> unknowns -----------------------------------------------------------
    def pack(self, X, V, A, S, S_right=None) -> np.ndarray:
        """z from nodal data (K, 3) each; ``S_right`` (K, 3) the right limits of v''
        (default S)."""
        z = np.empty(self.nz)
        Z = z[: 12 * self.K].reshape(self.K, 4, 3)
        Z[:, 0], Z[:, 1], Z[:, 2], Z[:, 3] = X, V, A, S
        inner = self.mesh.waypoint_knots[1:-1]
        Sr = S if S_right is None else S_right
        z[12 * self.K:] = np.asarray(Sr)[inner].reshape(-1)
        return z

    def unpack(self, z):
        """(X, V, A, S_left, S_right), each (K, 3)."""
        Z = z[: 12 * self.K].reshape(self.K, 4, 3)
        Sl = Z[:, 3].copy()
        Sr = Sl.copy()
        inner = self.mesh.waypoint_knots[1:-1]
        Sr[inner] = z[12 * self.K:].reshape(-1, 3)
        return Z[:, 0].copy(), Z[:, 1].copy(), Z[:, 2].copy(), Sl, Sr

    def local(self, z) -> np.ndarray:
        return np.ascontiguousarray(z[self.idx])


# ---- compiled kernels ------------------------------------------------------------------------
_JIT = dict(cache=True, nogil=True, fastmath=False)
#: the one signature each kernel called from Python is compiled for (:mod:`.kernel_types`)
SIGNATURES = {
    "evaluate_kernel": (F2, F1, F3, F3, F3, F2, F2, F1, f8, f8, f8, F4, F1, F1, i8, F2, F2, F2, F2, F3, F3),
    "curve_kernel": (F1, F1, F2, F2, F2, F2, F2, F1, F3, F2, F1, F1, i8, F2, F3),
}


@numba.njit(**_JIT)
def _data_index(i, j):
    """Local index of Hermite datum j (v0, v0', v0'', v1, v1', v1'') of component i."""
    return (3, 6, 9, 15, 18, 21)[j] + i


# local unknowns a point of the interval depends on: pose_k and the velocity data
_ACTIVE = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 15, 16, 17, 18, 19, 20, 21, 22, 23], dtype=np.int64)


@numba.njit(**_JIT)
def _interval(k, L, h, B0, B1, IB, IB1, Aint, GWt, m, Jz, sig, cen, r2, taus, level, mu,
              terms, cons, grad, H, Gj, vv, aa, th, q, dq, dp):
    """One knot interval: terms[k] (acceleration, velocity, obstacles) and cons[k]; ``cen``
    (M, G, nob, 2): each disk's centre at each Gauss node's time (a moving disk's there); with
    ``level`` 1 also the gradient, the Gauss–Newton Hessian of the cost and the defect
    Jacobian; with ``level`` 2 the Hessian of the Lagrangian J + μᵀc (multipliers mu[k])
    instead of the Gauss–Newton one. Returns False if a Gauss node is inside (or on) an
    obstacle."""
    G = GWt.shape[0]
    nob = cen.shape[2]
    hk = h[k]
    Lk = L[k]
    feasible = True
    for g in range(G):
        for i in range(3):
            s0 = 0.0
            s1 = 0.0
            for j in range(6):
                d = Lk[_data_index(i, j)]
                s0 += B0[k, g, j] * d
                s1 += B1[k, g, j] * d
            vv[g, i] = s0
            aa[g, i] = s1
        t = Lk[2]
        for j in range(6):
            t += IB[k, g, j] * Lk[_data_index(2, j)]
        th[g] = t
        c = np.cos(t)
        s = np.sin(t)
        q[g, 0] = c * vv[g, 0] - s * vv[g, 1]
        q[g, 1] = s * vv[g, 0] + c * vv[g, 1]
    # defects
    for a in range(2):
        acc = 0.0
        for g in range(G):
            acc += GWt[g] * q[g, a]
        cons[k, a] = Lk[12 + a] - Lk[a] - hk * acc
    acc = 0.0
    for j in range(6):
        acc += IB1[k, j] * Lk[_data_index(2, j)]
    cons[k, 2] = Lk[14] - Lk[2] - acc
    # cost
    tacc = 0.0
    tvel = 0.0
    for g in range(G):
        w = hk * GWt[g]
        vx, vy, om = vv[g, 0], vv[g, 1], vv[g, 2]
        w2x = aa[g, 0] - om * vy
        w2y = aa[g, 1] + om * vx
        w2t = aa[g, 2]
        tacc += 0.5 * w * (m * (w2x * w2x + w2y * w2y) + Jz * w2t * w2t)
        tvel += 0.5 * sig * w * (m * (vx * vx + vy * vy) + Jz * om * om)
    terms[k, 0] = tacc
    terms[k, 1] = tvel
    pn = np.empty((G, 2))
    if nob > 0:
        for g in range(G):
            for a in range(2):
                acc = Lk[a]
                for g2 in range(G):
                    acc += hk * Aint[g, g2] * q[g2, a]
                pn[g, a] = acc
        for j in range(nob):
            acc = 0.0
            for g in range(G):
                dx = pn[g, 0] - cen[k, g, j, 0]
                dy = pn[g, 1] - cen[k, g, j, 1]
                f = dx * dx + dy * dy - r2[j]
                if f <= 0.0:
                    feasible = False
                else:
                    acc += 0.5 * hk * GWt[g] * taus[j] / f
            terms[k, 2 + j] = acc if feasible else np.inf
    if level == 0 or not feasible:
        return feasible
    # ---- derivatives -----------------------------------------------------------------------
    exact = level == 2
    for a in range(NL):
        grad[k, a] = 0.0
        for b in range(3):
            Gj[k, b, a] = 0.0
        for b in range(NL):
            H[k, a, b] = 0.0
    # dq_g/dL (2 × 24): through (vx, vy) data and through θ (θ_k and the ω data)
    for g in range(G):
        for a in range(2):
            for b in range(NL):
                dq[g, a, b] = 0.0
        c = np.cos(th[g])
        s = np.sin(th[g])
        for j in range(6):
            b0 = B0[k, g, j]
            ix = _data_index(0, j)
            iy = _data_index(1, j)
            dq[g, 0, ix] = c * b0
            dq[g, 1, ix] = s * b0
            dq[g, 0, iy] = -s * b0
            dq[g, 1, iy] = c * b0
            it = _data_index(2, j)
            dq[g, 0, it] = -q[g, 1] * IB[k, g, j]
            dq[g, 1, it] = q[g, 0] * IB[k, g, j]
        dq[g, 0, 2] = -q[g, 1]
        dq[g, 1, 2] = q[g, 0]
    # defect Jacobian
    for a in range(2):
        Gj[k, a, 12 + a] = 1.0
        Gj[k, a, a] = -1.0
        for g in range(G):
            wgt = hk * GWt[g]
            for b in range(NL):
                Gj[k, a, b] -= wgt * dq[g, a, b]
    Gj[k, 2, 14] = 1.0
    Gj[k, 2, 2] -= 1.0
    for j in range(6):
        Gj[k, 2, _data_index(2, j)] -= IB1[k, j]
    # velocity terms: residuals r = Σ_i (α_i B0 + β_i B1)·data_i, blocks (i, i') from
    # C00 = Σ α_i α_i', C01 = Σ α_i β_i', C11 = Σ β_i β_i' (+ the residuals' curvature)
    al = np.zeros((6, 3))
    be = np.zeros((6, 3))
    val = np.zeros(6)
    C00 = np.zeros((3, 3))
    C01 = np.zeros((3, 3))
    C11 = np.zeros((3, 3))
    for g in range(G):
        w = hk * GWt[g]
        vx, vy, om = vv[g, 0], vv[g, 1], vv[g, 2]
        w2x = aa[g, 0] - om * vy
        w2y = aa[g, 1] + om * vx
        sm = np.sqrt(w * m)
        sj = np.sqrt(w * Jz)
        for r in range(6):
            val[r] = 0.0
            for i in range(3):
                al[r, i] = 0.0
                be[r, i] = 0.0
        val[0] = sm * w2x
        be[0, 0] = sm
        al[0, 1] = -sm * om
        al[0, 2] = -sm * vy
        val[1] = sm * w2y
        be[1, 1] = sm
        al[1, 0] = sm * om
        al[1, 2] = sm * vx
        val[2] = sj * aa[g, 2]
        be[2, 2] = sj
        nr = 3
        if sig > 0.0:
            nr = 6
            for i in range(3):
                si = np.sqrt(w * sig * (Jz if i == 2 else m))
                val[3 + i] = si * vv[g, i]
                al[3 + i, i] = si
        for i in range(3):
            ga = 0.0
            gb = 0.0
            for r in range(nr):
                ga += val[r] * al[r, i]
                gb += val[r] * be[r, i]
            for j in range(6):
                grad[k, _data_index(i, j)] += ga * B0[k, g, j] + gb * B1[k, g, j]
            for i2 in range(3):
                c00 = 0.0
                c01 = 0.0
                c11 = 0.0
                for r in range(nr):
                    c00 += al[r, i] * al[r, i2]
                    c01 += al[r, i] * be[r, i2]
                    c11 += be[r, i] * be[r, i2]
                C00[i, i2] = c00
                C01[i, i2] = c01
                C11[i, i2] = c11
        if exact:  # curvature of the residuals: w m (w2x ∂²(−ω vy) + w2y ∂²(ω vx))
            C00[2, 1] -= w * m * w2x
            C00[1, 2] -= w * m * w2x
            C00[2, 0] += w * m * w2y
            C00[0, 2] += w * m * w2y
        for i in range(3):
            for i2 in range(3):
                c00 = C00[i, i2]
                c01 = C01[i, i2]
                c10 = C01[i2, i]
                c11 = C11[i, i2]
                if c00 == 0.0 and c01 == 0.0 and c10 == 0.0 and c11 == 0.0:
                    continue
                for j in range(6):
                    b0j = B0[k, g, j]
                    b1j = B1[k, g, j]
                    x0 = c00 * b0j + c10 * b1j
                    x1 = c01 * b0j + c11 * b1j
                    a = _data_index(i, j)
                    for l in range(6):
                        H[k, a, _data_index(i2, l)] += x0 * B0[k, g, l] + x1 * B1[k, g, l]
    if nob > 0 or exact:
        # weights on q_g (exact Hessian): the potentials through p, the defects
        Wq = np.zeros((G, 2))
        if nob > 0:
            gpn = np.zeros((G, 2))
            for g in range(G):
                for a in range(2):
                    for b in range(NL):
                        acc = 0.0
                        for g2 in range(G):
                            acc += Aint[g, g2] * dq[g2, a, b]
                        dp[g, a, b] = hk * acc
                    dp[g, a, a] += 1.0
            Hp = np.zeros((2, 2))
            T = np.zeros((2, NL))
            for g in range(G):
                w = hk * GWt[g]
                gp0 = 0.0
                gp1 = 0.0
                Hp[0, 0] = 0.0
                Hp[0, 1] = 0.0
                Hp[1, 1] = 0.0
                for j in range(nob):
                    dx = pn[g, 0] - cen[k, g, j, 0]
                    dy = pn[g, 1] - cen[k, g, j, 1]
                    f = dx * dx + dy * dy - r2[j]
                    cg = -w * taus[j] / (f * f)  # ∇_p (½ w τ/f) = cg (dx, dy)
                    ch = 4.0 * w * taus[j] / (f * f * f)  # Gauss–Newton part: ch d dᵀ
                    gp0 += cg * dx
                    gp1 += cg * dy
                    Hp[0, 0] += ch * dx * dx
                    Hp[0, 1] += ch * dx * dy
                    Hp[1, 1] += ch * dy * dy
                    if exact:  # −½ w τ/f² ∇²f: the dpᵀdp part (the ∂²p part is in Wq)
                        Hp[0, 0] += cg
                        Hp[1, 1] += cg
                Hp[1, 0] = Hp[0, 1]
                gpn[g, 0] = gp0
                gpn[g, 1] = gp1
                for ai in range(_ACTIVE.shape[0]):
                    a = _ACTIVE[ai]
                    grad[k, a] += dp[g, 0, a] * gp0 + dp[g, 1, a] * gp1
                    T[0, a] = Hp[0, 0] * dp[g, 0, a] + Hp[0, 1] * dp[g, 1, a]
                    T[1, a] = Hp[1, 0] * dp[g, 0, a] + Hp[1, 1] * dp[g, 1, a]
                for ai in range(_ACTIVE.shape[0]):
                    a = _ACTIVE[ai]
                    d0 = dp[g, 0, a]
                    d1 = dp[g, 1, a]
                    if d0 == 0.0 and d1 == 0.0:
                        continue
                    for bi in range(_ACTIVE.shape[0]):
                        b = _ACTIVE[bi]
                        H[k, a, b] += d0 * T[0, b] + d1 * T[1, b]
            if exact:
                for g2 in range(G):
                    for a in range(2):
                        acc = 0.0
                        for g in range(G):
                            acc += Aint[g, g2] * gpn[g, a]
                        Wq[g2, a] = hk * acc
        if exact:
            for g in range(G):
                for a in range(2):
                    Wq[g, a] -= hk * GWt[g] * mu[k, a]
            # W·∂²q = −(W·q) dθ dθᵀ + [(W·e⊥) dvx − (W·e) dvy] dθᵀ + sym
            dth = np.zeros(7)
            ith = np.zeros(7, dtype=np.int64)
            dv = np.zeros(12)
            iv = np.zeros(12, dtype=np.int64)
            for g in range(G):
                c = np.cos(th[g])
                s = np.sin(th[g])
                wqq = Wq[g, 0] * q[g, 0] + Wq[g, 1] * q[g, 1]
                we = Wq[g, 0] * c + Wq[g, 1] * s
                wn = -Wq[g, 0] * s + Wq[g, 1] * c
                dth[0] = 1.0
                ith[0] = 2
                for j in range(6):
                    dth[1 + j] = IB[k, g, j]
                    ith[1 + j] = _data_index(2, j)
                    dv[j] = wn * B0[k, g, j]
                    iv[j] = _data_index(0, j)
                    dv[6 + j] = -we * B0[k, g, j]
                    iv[6 + j] = _data_index(1, j)
                for a in range(7):
                    for b in range(7):
                        H[k, ith[a], ith[b]] -= wqq * dth[a] * dth[b]
                    for b in range(12):
                        x = dv[b] * dth[a]
                        H[k, iv[b], ith[a]] += x
                        H[k, ith[a], iv[b]] += x
    return feasible


@numba.njit(**_JIT)
def evaluate_kernel(L, h, B0, B1, IB, IB1, Aint, GWt, m, Jz, sig, cen, r2, taus, level, mu,
                    terms, cons, grad, H, Gj):
    """All intervals (see :func:`_interval`); returns feasibility."""
    M = L.shape[0]
    G = GWt.shape[0]
    vv = np.zeros((G, 3))
    aa = np.zeros((G, 3))
    th = np.zeros(G)
    q = np.zeros((G, 2))
    dq = np.zeros((G, 2, NL))
    dp = np.zeros((G, 2, NL))
    feasible = True
    for k in range(M):
        ok = _interval(k, L, h, B0, B1, IB, IB1, Aint, GWt, m, Jz, sig, cen, r2, taus, level, mu,
                       terms, cons, grad, H, Gj, vv, aa, th, q, dq, dp)
        if not ok:
            feasible = False
            if level > 0:
                return False
    return feasible


class Evaluation(CurveEvaluation):
    """A :class:`~planner.evaluation.CurveEvaluation` with the defects (M, 3) and, per
    interval, the local derivatives: ``gradient`` (M, 24), ``hessian`` (M, 24, 24) — the
    Gauss–Newton Hessian of J (``exact`` False) or the Hessian of the Lagrangian J + μᵀc
    (``exact`` True) —, ``jacobian`` (M, 3, 24) of the defects."""

    def __init__(self, cost, cost_terms, feasible, defects, chart=None):
        super().__init__(cost, cost_terms, feasible, None, None, None, chart=chart)
        self.defects = defects
        self.exact = False
        self.jacobian = None


def evaluate(layout: Layout, z: np.ndarray, level: int = 0, mu: np.ndarray | None = None) -> Evaluation:
    """Cost by term and defects (M, 3); with ``level`` 1 the local gradient, Gauss–Newton
    Hessian and defect Jacobian; ``level`` 2: the Hessian of the Lagrangian J + μᵀc
    (``mu`` (M, 3), default 0) instead of the Gauss–Newton one."""
    lay = layout
    M = lay.M
    nob = lay.taus.size
    L = lay.local(z)
    terms = np.zeros((M, 2 + nob))
    cons = np.zeros((M, 3))
    n = M if level > 0 else 1
    grad = np.empty((n, NL))
    H = np.empty((n, NL, NL))
    Gj = np.empty((n, 3, NL))
    mu_ = lay.zero_mu if mu is None else np.ascontiguousarray(np.asarray(mu, float).reshape(M, 3))
    kernel = compiled.constrained(evaluate_kernel, transcription_reference.evaluate_kernel)
    feasible = kernel(L, lay.h, lay.B0, lay.B1, lay.IB, lay.IB1, lay.Aint, GW, lay.mass, lay.inertia,
                               lay.sigma, lay.node_centers, lay.r2, lay.taus, int(level), mu_,
                               terms, cons, grad, H, Gj)
    tot = terms.sum(axis=0)
    ct = {"acceleration": float(tot[0]), "velocity": float(tot[1])}
    for j in range(nob):
        ct[f"obstacle {j}"] = float(tot[2 + j])
    cost = float(tot.sum()) if feasible else np.inf
    ev = Evaluation(cost, ct, bool(feasible), cons)
    if level > 0 and feasible:
        ev.gradient, ev.hessian, ev.jacobian = grad, H, Gj
        ev.exact = level == 2
    return ev


# ---- the curve at any t --------------------------------------------------------------------
@lru_cache(maxsize=None)
def _curve_coeffs():
    from ..interpolation import _hermite_derivative_coeffs

    Cd = np.ascontiguousarray(np.stack([_hermite_derivative_coeffs(d) for d in range(4)]))  # (4, 6, 6)
    CI = np.ascontiguousarray(_hermite_monomial_coeffs() / (np.arange(6) + 1.0)[:, None])  # ∫ τᵐ → τᵐ⁺¹/(m+1)
    return Cd, CI


@numba.njit(**_JIT)
def _basis(tau, h, C, d, out):
    """Σ_m τᵐ C[m, j] · scale_j / hᵈ (the d-th t-derivative of the basis), into out (6)."""
    for j in range(6):
        acc = 0.0
        p = 1.0
        for m in range(6):
            acc += p * C[m, j]
            p *= tau
        sc = 1.0 if j % 3 == 0 else (h if j % 3 == 1 else h * h)
        out[j] = acc * sc / h**d


@numba.njit(**_JIT)
def _ibasis(tau, h, CI, out):
    """∫_0^{τh} B0 dt (6)."""
    for j in range(6):
        acc = 0.0
        p = tau
        for m in range(6):
            acc += p * CI[m, j]
            p *= tau
        sc = 1.0 if j % 3 == 0 else (h if j % 3 == 1 else h * h)
        out[j] = acc * sc * h


@numba.njit(**_JIT)
def knot_before(knots, x):
    """The last k with knots[k] ≤ x (−1 if none): ``np.searchsorted(knots, x, "right") − 1``
    for sorted float knots, by bisection (numba's searchsorted compiles its generic
    comparisons, complex ones included: seconds of the first use)."""
    lo, hi = 0, knots.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if knots[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@numba.njit(**_JIT)
def curve_kernel(knots, hh, X, V, A, Sl, Sr, t, Cd, CI, gt, gw, nder, xo, do):
    """The curve at times t: poses xo (T, 3), v and its derivatives do (T, nder+1, 3)."""
    M = hh.shape[0]
    G = gt.shape[0]
    b = np.empty(6)
    D = np.empty((3, 6))
    for n in range(t.shape[0]):
        k = min(max(knot_before(knots, t[n]), 0), M - 1)
        h = hh[k]
        tau = min(max((t[n] - knots[k]) / h, 0.0), 1.0)
        for i in range(3):
            D[i, 0], D[i, 1], D[i, 2] = V[k, i], A[k, i], Sr[k, i]
            D[i, 3], D[i, 4], D[i, 5] = V[k + 1, i], A[k + 1, i], Sl[k + 1, i]
        for d in range(nder + 1):
            _basis(tau, h, Cd[d], d, b)
            for i in range(3):
                acc = 0.0
                for j in range(6):
                    acc += b[j] * D[i, j]
                do[n, d, i] = acc
        _ibasis(tau, h, CI, b)
        th = X[k, 2]
        for j in range(6):
            th += b[j] * D[2, j]
        px = X[k, 0]
        py = X[k, 1]
        for g in range(G):
            ts = tau * gt[g]
            _ibasis(ts, h, CI, b)
            ths = X[k, 2]
            for j in range(6):
                ths += b[j] * D[2, j]
            _basis(ts, h, Cd[0], 0, b)
            vx = 0.0
            vy = 0.0
            for j in range(6):
                vx += b[j] * D[0, j]
                vy += b[j] * D[1, j]
            w = tau * h * gw[g]
            c = np.cos(ths)
            s = np.sin(ths)
            px += w * (c * vx - s * vy)
            py += w * (s * vx + c * vy)
        xo[n, 0], xo[n, 1], xo[n, 2] = px, py, th


def curve(mesh: Mesh, X, V, A, S_left, S_right, t, derivatives: int = 1):
    """The transcription's curve at times t (any shape, inside the mesh): (x, v, v', …) up
    to the ``derivatives``-th derivative of v (≤ 3), each (..., 3). On the interval of t the
    velocity is the quintic Hermite interpolant, θ = θ_k + ∫ω exactly and
    p = p_k + ∫ R(θ)(vx, vy) by the 8-point Gauss rule on [t_k, t] (compiled)."""
    t = np.asarray(t, float)
    shape = t.shape
    c = compiled.kernel_array  # (a read-only array would compile another specialisation)
    tf = c(t.reshape(-1))
    Cd, CI = _curve_coeffs()
    xo = np.empty((tf.size, 3))
    do = np.empty((tf.size, derivatives + 1, 3))
    kernel = compiled.constrained(curve_kernel, transcription_reference.curve_kernel)
    kernel(mesh.knots, mesh.h, c(X), c(V), c(A), c(S_left), c(S_right), tf, Cd, CI, GTAU, GW, int(derivatives), xo, do)
    return (xo.reshape(shape + (3,)),) + tuple(do[:, d].reshape(shape + (3,)) for d in range(derivatives + 1))


def second_derivatives_from(mesh: Mesh, A) -> tuple[np.ndarray, np.ndarray]:
    """v'' at the knots (left and right limits) estimated from v' at the knots (second-order
    differences inside each segment; one-sided at the segment ends)."""
    K = mesh.knots.size
    S = np.zeros((K, A.shape[-1]))
    Sl = S.copy()
    Sr = S.copy()
    wk = mesh.waypoint_knots
    t = mesh.knots
    for i in range(wk.size - 1):
        a, b = wk[i], wk[i + 1]
        ts, As = t[a:b + 1], A[a:b + 1]
        if b - a >= 2:
            g = np.gradient(As, ts, axis=0, edge_order=2)
        else:
            g = np.repeat(((As[1] - As[0]) / (ts[1] - ts[0]))[None], 2, axis=0)
        Sr[a:b] = g[:-1]
        Sl[a + 1:b + 1] = g[1:]
    Sl[0] = Sr[0]
    Sr[-1] = Sl[-1]
    return Sl, Sr
