"""The numpy reference of the SQP's compiled kernels (:mod:`planner.constraint.sqp`).

Same signatures, same outputs (to rounding: only the order of a few sums differs), for
the solves that run while those kernels are still being compiled in the background
(:func:`planner.compiled.constrained_available`). The KKT system, its scaling and band
storage are described in :mod:`planner.constraint.sqp`.

Each interval k contributes its local blocks — the Hessian H[k] (24×24) over its local
unknowns, the defect Jacobian Gj[k] (3×24), the gradient grad[k] (24) — at the global
positions ``cidx[k]`` (−1: a pinned unknown, left out) and ``midx[k]`` (its three
multipliers). The scatter-adds run in the compiled kernels' interval order (``np.add.at``
is sequential), so the scaling s and the Hessian's entries equal theirs bit for bit; the
row norms r, the right-hand side and the local forms sum short products in einsum's
order instead (equal to rounding).
"""

from __future__ import annotations

import numpy as np

#: local unknowns of a knot interval (the value of :data:`planner.constraint.transcription.NL`)
NL = 24


def kkt_scaling(cidx: np.ndarray, midx: np.ndarray, kkt_pose: np.ndarray, H: np.ndarray, Gj: np.ndarray,
                s: np.ndarray, r: np.ndarray) -> None:
    """s: diag(H)^{-1/2} on the free velocity data (1 on poses and where diag(H) ≤ 0);
    r: 1/‖row of G·S‖ on the multiplier rows (1 elsewhere). In place."""
    M = cidx.shape[0]
    ok = cidx >= 0
    s[:] = 0.0
    r[:] = 1.0
    diag = H[:, np.arange(NL), np.arange(NL)]
    np.add.at(s, cidx[ok], diag[ok])
    unit = kkt_pose | (s <= 0.0)
    s[unit] = 1.0
    s[~unit] = 1.0 / np.sqrt(s[~unit])
    sl = np.where(ok, s[np.where(ok, cidx, 0)], 0.0)  # (M, 24): the scale of each local unknown
    x = Gj * sl[:, None, :]
    acc = np.einsum("kca,kca->kc", x, x)
    r[midx.reshape(-1)] = np.where(acc > 0.0, 1.0 / np.sqrt(np.where(acc > 0.0, acc, 1.0)), 1.0).reshape(M * 3)


def assemble_kkt(cidx: np.ndarray, midx: np.ndarray, mult_row: np.ndarray, H: np.ndarray, Gj: np.ndarray,
                 grad: np.ndarray, cons: np.ndarray, mu: np.ndarray, delta: np.ndarray, s: np.ndarray,
                 r: np.ndarray, damping: float, reg: float, kl: int, ku: int, ab: np.ndarray,
                 rhs: np.ndarray) -> None:
    """The scaled KKT matrix in LAPACK's general band storage (ab[kl + ku + i − j, j]) and
    its right-hand side, in place: the blocks s·H·s, the multiplier rows r·G·s and
    columns (its transpose), −reg on the multipliers' diagonal, ``damping`` on the other
    diagonal entries; rhs −s·(g + Gᵀμ + H δ) on the unknowns, −r·(c + G δ) on the
    multipliers."""
    d0 = kl + ku
    ab[:] = 0.0
    rhs[:] = 0.0
    ok = cidx >= 0
    k_, a_ = np.nonzero(ok)
    ca = cidx[k_, a_]
    # right-hand side of the unknowns
    acc = grad + np.einsum("kca,kc->ka", Gj, mu) + np.einsum("kab,kb->ka", H, delta)
    np.add.at(rhs, ca, -s[ca] * acc[k_, a_])
    # s H s: pairs (a, b) of the same interval, both free, in the kernel's order (k, a, b)
    pair = ok[:, :, None] & ok[:, None, :]
    kk, aa, bb = np.nonzero(pair)
    ci, cj = cidx[kk, aa], cidx[kk, bb]
    np.add.at(ab, (d0 + ci - cj, cj), s[ci] * H[kk, aa, bb] * s[cj])
    # multiplier rows and columns: interval k's multipliers only meet interval k's unknowns
    mc = midx[k_]  # (n, 3)
    v = (s[ca][:, None] * Gj[k_, :, a_]) * r[mc]
    cab = np.broadcast_to(ca[:, None], mc.shape)
    np.add.at(ab, (d0 + mc - cab, cab), v)
    np.add.at(ab, (d0 + cab - mc, mc), v)
    m = midx.reshape(-1)
    rhs[m] = (-r[midx] * (cons + np.einsum("kcb,kb->kc", Gj, delta))).reshape(-1)
    ab[d0, m] -= reg
    if damping > 0.0:
        ab[d0, ~mult_row] += damping


def lagrangian_gradient(idx: np.ndarray, H: np.ndarray, Gj: np.ndarray, grad: np.ndarray, mu: np.ndarray,
                        dl: np.ndarray, out: np.ndarray) -> None:
    """out[z] = Σ_intervals (g + Gᵀμ + H dl) scattered to the unknowns z (all, pinned too)."""
    out[:] = 0.0
    acc = grad + np.einsum("kca,kc->ka", Gj, mu) + np.einsum("kab,kb->ka", H, dl)
    np.add.at(out, idx.reshape(-1), acc.reshape(-1))


def local_forms(grad: np.ndarray, H: np.ndarray, dl: np.ndarray) -> tuple[float, float]:
    """(Σ g·d, Σ dᵀHd) over the intervals' local blocks (rows where d = 0 skipped, as the
    kernel does: a non-finite row there does not count)."""
    on = dl != 0.0
    lin = float(np.sum(grad[on] * dl[on]))
    Hd = np.einsum("kab,kb->ka", H, dl)
    quad = float(np.sum(dl[on] * Hd[on]))
    return lin, quad
