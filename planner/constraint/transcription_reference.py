"""The numpy reference of the compiled constrained-transcription kernels.

:func:`evaluate_kernel` and :func:`curve_kernel` take the arguments of, and write the same
outputs as, the numba kernels of the same names in :mod:`planner.constraint.transcription`
(whose docstring has the mathematics: the Hermite body velocity, its flow on SE(2), the
defects, the cost and the obstacle terms by the 8-point Gauss rule). They compute the same
to rounding (the sums are taken in another order), vectorised over the knot intervals and
the Gauss nodes (over the sample times for the curve) instead of compiled, so that a first
solve need not wait for the compiler.
"""

from __future__ import annotations

import numpy as np

_BLOCK = 64  # intervals per block of the derivatives
NL = 24  # local unknowns of an interval: (X, V, A, S) of knot k, then of knot k + 1
# local index of Hermite datum j (v0, v0', v0'', v1, v1', v1'') of velocity component i:
# transcription._data_index(i, j)
_DI = np.array([3, 6, 9, 15, 18, 21])[None, :] + np.arange(3)[:, None]  # (3, 6)
# the derivatives' working order: x_k, y_k, the vx data, the vy data, θ_k, the ω data, pose_{k+1}
_PERM = np.concatenate([[0, 1], _DI[0], _DI[1], [2], _DI[2], [12, 13, 14]])
_INV = np.argsort(_PERM)  # local index -> working index
_VX, _VY, _OM = slice(2, 8), slice(8, 14), slice(15, 21)
_V, _TH, _U = slice(2, 14), slice(14, 21), slice(2, 21)  # (vx, vy) data; θ's dependence; all velocity data


def evaluate_kernel(L: np.ndarray, h: np.ndarray, B0: np.ndarray, B1: np.ndarray, IB: np.ndarray, IB1: np.ndarray,
                    Aint: np.ndarray, GWt: np.ndarray, m: float, Jz: float, sig: float, cen: np.ndarray,
                    r2: np.ndarray, taus: np.ndarray, level: int, mu: np.ndarray, terms: np.ndarray,
                    cons: np.ndarray, grad: np.ndarray, H: np.ndarray, Gj: np.ndarray) -> bool:
    """:func:`planner.constraint.transcription.evaluate_kernel` in numpy: the cost terms
    ``terms`` (M, 2 + nob) and defects ``cons`` (M, 3) of every interval; with ``level`` 1
    also ``grad`` (M, 24), the Gauss–Newton Hessian of the cost ``H`` (M, 24, 24) and the
    defect Jacobian ``Gj`` (M, 3, 24); with ``level`` 2 the Hessian of the Lagrangian
    J + μᵀc (multipliers ``mu`` (M, 3)) in ``H`` instead. Returns False if a Gauss node is
    inside (or on) a disk; its interval's obstacle terms are then inf from that disk's on.

    As the compiled kernel: at ``level`` 0 every interval's terms and defects are written;
    at ``level`` > 0 the evaluation stops at the first infeasible interval k₀ — terms and
    defects are written up to k₀ included, the derivatives up to k₀ excluded, the other
    rows are left as they were."""
    M = L.shape[0]
    nob = cen.shape[2]
    D = L[:, _DI]  # (M, 3, 6) the velocity data
    Dt = D.transpose(0, 2, 1)
    vv = np.matmul(B0, Dt)  # (M, G, 3)
    aa = np.matmul(B1, Dt)
    th = L[:, 2, None] + np.matmul(IB, D[:, 2, :, None])[..., 0]  # (M, G)
    c, s = np.cos(th), np.sin(th)
    vx, vy, om = vv[..., 0], vv[..., 1], vv[..., 2]
    q = np.stack([c * vx - s * vy, s * vx + c * vy], axis=-1)  # (M, G, 2)
    hk = h[:, None]
    w = hk * GWt[None, :]  # (M, G)
    cs = np.empty((M, 3))
    cs[:, :2] = L[:, 12:14] - L[:, :2] - hk * np.einsum("g,kga->ka", GWt, q)
    cs[:, 2] = L[:, 14] - L[:, 2] - np.einsum("kj,kj->k", IB1, D[:, 2])
    w2x = aa[..., 0] - om * vy
    w2y = aa[..., 1] + om * vx
    w2t = aa[..., 2]
    ts = np.empty((M, 2 + nob))
    ts[:, 0] = np.sum(0.5 * w * (m * (w2x * w2x + w2y * w2y) + Jz * w2t * w2t), axis=1)
    ts[:, 1] = np.sum(0.5 * sig * w * (m * (vx * vx + vy * vy) + Jz * om * om), axis=1)
    ok = np.ones(M, dtype=bool)
    if nob > 0:
        pn = L[:, None, :2] + hk[..., None] * np.matmul(Aint, q)  # (M, G, 2)
        dd = pn[:, :, None, :] - cen  # (M, G, nob, 2)
        f = dd[..., 0] * dd[..., 0] + dd[..., 1] * dd[..., 1] - r2  # (M, G, nob)
        inside = f <= 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            ob = np.sum(np.where(inside, 0.0, 0.5 * w[..., None] * taus / f), axis=1)  # (M, nob)
        # the kernel's flag stays down from the first disk with a node inside it on
        bad = np.logical_or.accumulate(inside.any(axis=1), axis=1)  # (M, nob)
        ts[:, 2:] = np.where(bad, np.inf, ob)
        ok = ~bad[:, -1]
    feasible = bool(ok.all())
    if level == 0 or feasible:
        terms[:] = ts
        cons[:] = cs
        nd = M if level > 0 else 0
    else:
        k0 = int(np.argmin(ok))  # the first infeasible interval
        terms[: k0 + 1] = ts[: k0 + 1]
        cons[: k0 + 1] = cs[: k0 + 1]
        nd = k0
    if nd == 0:
        return feasible
    # ---- derivatives of intervals [0, nd), in blocks small enough to stay in the cache --------
    exact = level == 2
    if nob == 0:
        dd, f = np.zeros((M, GWt.shape[0], 0, 2)), np.zeros((M, GWt.shape[0], 0))
    for a in range(0, nd, _BLOCK):
        b = min(a + _BLOCK, nd)
        sl = slice(a, b)
        grad[sl], H[sl], Gj[sl] = _derivatives(B0[sl], B1[sl], IB[sl], IB1[sl], Aint, w[sl], c[sl], s[sl], q[sl],
                                               vv[sl], aa[sl], hk[sl], dd[sl], f[sl], m, Jz, sig, taus, mu[sl],
                                               exact)
    return feasible


def _derivatives(B0, B1, IB, IB1, Aint, w, c, s, q, vv, aa, hk, dd, f, m, Jz, sig, taus, mu,
                 exact) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The local gradient, Hessian (Gauss–Newton or of the Lagrangian) and defect Jacobian of
    the intervals of the arguments (all sliced to them), in the kernel's local order.

    Worked in the order ``_PERM`` where each velocity component's data, and what θ at a node
    depends on, are contiguous: the blocks of the Hessian are products of the basis weighted
    by the node's coefficients, added to slices."""
    nd, G = w.shape
    nob = f.shape[2]
    vx, vy, om = vv[..., 0], vv[..., 1], vv[..., 2]
    w2x = aa[..., 0] - om * vy
    w2y = aa[..., 1] + om * vx
    w2t = aa[..., 2]
    VX, VY, OM, V, TH, U = _VX, _VY, _OM, _V, _TH, _U
    dth = np.concatenate([np.ones((nd, G, 1)), IB], axis=2)  # dθ_g over TH (θ_k, the ω data)
    B0T, B1T = B0.transpose(0, 2, 1), B1.transpose(0, 2, 1)
    # dq_g/dL (2 × 24): through the (vx, vy) data and through θ
    dq = np.zeros((nd, G, 2, NL))
    dq[:, :, 0, VX] = c[..., None] * B0
    dq[:, :, 1, VX] = s[..., None] * B0
    dq[:, :, 0, VY] = -s[..., None] * B0
    dq[:, :, 1, VY] = c[..., None] * B0
    dq[:, :, 0, TH] = -q[..., 1, None] * dth
    dq[:, :, 1, TH] = q[..., 0, None] * dth
    # defect Jacobian
    gj = np.zeros((nd, 3, NL))
    gj[:, :2] = -np.matmul(w[:, None, :], dq.reshape(nd, G, 2 * NL)).reshape(nd, 2, NL)
    gj[:, 0, 21] += 1.0
    gj[:, 1, 22] += 1.0
    gj[:, 0, 0] -= 1.0
    gj[:, 1, 1] -= 1.0
    gj[:, 2, 23] = 1.0
    gj[:, 2, 14] = -1.0
    gj[:, 2, OM] -= IB1
    # velocity terms: the residuals √(w m) (w2x, w2y) couple the three components (rows
    # over U); the others, √(w J) ω' and the σ terms, one component each (diagonal blocks)
    gd = np.zeros((nd, NL))
    hs = np.zeros((nd, NL, NL))
    sm = np.sqrt(w * m)[..., None]
    Jr = np.zeros((nd, G, 2, NL))
    Jr[..., 0, VX] = sm * B1
    Jr[..., 0, VY] = -(sm * om[..., None]) * B0
    Jr[..., 0, OM] = -(sm * vy[..., None]) * B0
    Jr[..., 1, VY] = sm * B1
    Jr[..., 1, VX] = (sm * om[..., None]) * B0
    Jr[..., 1, OM] = (sm * vx[..., None]) * B0
    val = np.stack([sm[..., 0] * w2x, sm[..., 0] * w2y], axis=-1)  # (nd, G, 2)
    Jr = Jr[..., U].reshape(nd, 2 * G, U.stop - U.start)
    JrT = Jr.transpose(0, 2, 1)
    gd[:, U] = np.matmul(JrT, val.reshape(nd, 2 * G, 1))[..., 0]
    hs[:, U, U] = np.matmul(JrT, Jr)
    wJ = w * Jz
    gd[:, OM] += np.matmul(B1T, (wJ * w2t)[..., None])[..., 0]
    hs[:, OM, OM] += np.matmul(B1T, wJ[..., None] * B1)
    if sig > 0.0:
        S = np.matmul(B0T, (w * sig)[..., None] * B0)  # (nd, 6, 6)
        gs = np.matmul(B0T, (w * sig)[..., None] * vv * np.array([m, m, Jz]))  # (nd, 6, 3)
        for i, (blk, mi) in enumerate(((VX, m), (VY, m), (OM, Jz))):
            gd[:, blk] += gs[..., i]
            hs[:, blk, blk] += mi * S
    if exact:  # curvature of the residuals: w m (w2x ∂²(−ω vy) + w2y ∂²(ω vx))
        P1 = np.matmul(B0T, (-w * m * w2x)[..., None] * B0)  # (nd, 6, 6), symmetric
        P2 = np.matmul(B0T, (w * m * w2y)[..., None] * B0)
        hs[:, OM, VY] += P1
        hs[:, VY, OM] += P1
        hs[:, OM, VX] += P2
        hs[:, VX, OM] += P2
    Wq = None  # weights on q_g of the exact Hessian: the potentials through p, the defects
    if nob > 0:
        # (a product per interval: one product over all of them would be a threaded BLAS call)
        P = slice(0, 21)  # what a node's position depends on: pose_k and the velocity data
        dp = (hk[..., None] * np.matmul(Aint, dq[..., P].reshape(nd, G, 42))).reshape(nd, G, 2, 21)
        dp[:, :, 0, 0] += 1.0
        dp[:, :, 1, 1] += 1.0
        cg = -w[..., None] * taus / (f * f)  # ∇_p (½ w τ/f) = cg (dx, dy)
        ch = 4.0 * w[..., None] * taus / (f * f * f)  # Gauss–Newton part: ch d dᵀ
        dx, dy = dd[..., 0], dd[..., 1]
        gpn = np.stack([np.sum(cg * dx, axis=2), np.sum(cg * dy, axis=2)], axis=-1)  # (nd, G, 2)
        Hp = np.empty((nd, G, 2, 2))  # Σ over the disks of ch d dᵀ
        Hp[..., 0, 0] = np.sum(ch * dx * dx, axis=2)
        Hp[..., 0, 1] = Hp[..., 1, 0] = np.sum(ch * dx * dy, axis=2)
        Hp[..., 1, 1] = np.sum(ch * dy * dy, axis=2)
        if exact:  # −½ w τ/f² ∇²f: the dpᵀdp part (the ∂²p part is in Wq)
            cs = np.sum(cg, axis=2)
            Hp[..., 0, 0] += cs
            Hp[..., 1, 1] += cs
        dpT = dp.reshape(nd, 2 * G, 21).transpose(0, 2, 1)
        gd[:, P] += np.matmul(dpT, gpn.reshape(nd, 2 * G, 1))[..., 0]
        hs[:, P, P] += np.matmul(dpT, np.matmul(Hp, dp).reshape(nd, 2 * G, 21))
        if exact:
            Wq = hk[..., None] * np.matmul(Aint.T, gpn)
    if exact:
        Wd = -w[..., None] * mu[:, None, :2]
        Wq = Wd if Wq is None else Wq + Wd
        # W·∂²q = −(W·q) dθ dθᵀ + [(W·e⊥) dvx − (W·e) dvy] dθᵀ + sym
        wqq = Wq[..., 0] * q[..., 0] + Wq[..., 1] * q[..., 1]
        we = Wq[..., 0] * c + Wq[..., 1] * s
        wn = -Wq[..., 0] * s + Wq[..., 1] * c
        hs[:, TH, TH] -= np.matmul(dth.transpose(0, 2, 1), wqq[..., None] * dth)
        dv = np.concatenate([wn[..., None] * B0, -we[..., None] * B0], axis=2)  # (nd, G, 12) over V
        X = np.matmul(dv.transpose(0, 2, 1), dth)  # (nd, 12, 7)
        hs[:, V, TH] += X
        hs[:, TH, V] += X.transpose(0, 2, 1)
    iv = _INV
    return gd[:, iv], hs[:, iv[:, None], iv[None, :]], gj[:, :, iv]


def _powers(tau: np.ndarray, first: int) -> np.ndarray:
    """τ^first, …, τ^(first+5) along a new last axis, by successive products."""
    P = np.empty(tau.shape + (6,))
    P[..., 0] = tau if first else 1.0
    for m_ in range(1, 6):
        P[..., m_] = P[..., m_ - 1] * tau
    return P


def curve_kernel(knots: np.ndarray, hh: np.ndarray, X: np.ndarray, V: np.ndarray, A: np.ndarray, Sl: np.ndarray,
                 Sr: np.ndarray, t: np.ndarray, Cd: np.ndarray, CI: np.ndarray, gt: np.ndarray, gw: np.ndarray,
                 nder: int, xo: np.ndarray, do: np.ndarray) -> None:
    """:func:`planner.constraint.transcription.curve_kernel` in numpy: at the times ``t``
    (T,) the poses into ``xo`` (T, 3) and v, v', … up to the ``nder``-th derivative into
    ``do`` (T, nder + 1, 3) — on the interval of t (the last with its knot ≤ t, clamped to
    the mesh) v the quintic Hermite interpolant, θ = θ_k + ∫ω exactly and
    p = p_k + ∫ R(θ)(vx, vy) by the Gauss rule ``gt``, ``gw`` on [t_k, t]."""
    M = hh.shape[0]
    k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, M - 1)
    h = hh[k]  # (T,)
    tau = np.minimum(np.maximum((t - knots[k]) / h, 0.0), 1.0)
    D = np.stack([V[k], A[k], Sr[k], V[k + 1], A[k + 1], Sl[k + 1]], axis=-1)  # (T, 3, 6)
    one = np.ones_like(h)
    sc = np.stack([one, h, h * h, one, h, h * h], axis=-1)  # (T, 6)
    P = _powers(tau, 0)
    for d in range(nder + 1):
        b = (P @ Cd[d]) * sc / (h**d)[:, None]
        do[:, d] = np.einsum("nj,nij->ni", b, D)
    bi = (_powers(tau, 1) @ CI) * sc * h[:, None]
    th = X[k, 2] + np.einsum("nj,nj->n", bi, D[:, 2])
    # at the Gauss nodes on [t_k, t]: the polynomials' coefficients first (C (scale · D))
    tg = tau[:, None] * gt[None, :]  # (T, G)
    E = (D * sc[:, None, :]).transpose(0, 2, 1)  # (T, 6, 3) the scaled data
    ths = X[k, 2][:, None] + np.matmul(_powers(tg, 1), np.matmul(CI, E[..., 2:]) * h[:, None, None])[..., 0]
    vxy = np.matmul(_powers(tg, 0), np.matmul(Cd[0], E[..., :2]))  # (T, G, 2)
    w = (tau * h)[:, None] * gw[None, :]
    c, s = np.cos(ths), np.sin(ths)
    xo[:, 0] = X[k, 0] + np.sum(w * (c * vxy[..., 0] - s * vxy[..., 1]), axis=1)
    xo[:, 1] = X[k, 1] + np.sum(w * (s * vxy[..., 0] + c * vxy[..., 1]), axis=1)
    xo[:, 2] = th
