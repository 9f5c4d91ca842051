"""The direct method's global gradient and banded matrix from its per-interval blocks: the
numpy reference of :func:`planner.kernels.assemble_gradient` and
:func:`planner.kernels.assemble_banded` (the same sums in the same order, so the same
numbers bit for bit, but for the sign of a zero or the NaN of a singular matrix's
diagonal; used while a background build compiles the kernels, and with
``PLANNER_KERNELS=numpy``), and LAPACK's banded Cholesky factorisation and solve, the
reference of :func:`planner.kernels.band_cholesky` and :func:`planner.kernels.band_solve`
(the same factor up to rounding).

Interval m couples the unknowns m·b … m·b + 2b − 1 (b = 3n: η, η', η'' at its two knots);
its gradient block g_m (2b) and matrix block H_m (2b × 2b) are summed into the global
gradient g (N = (M + 1)·b) and matrix H, which is stored in LAPACK's lower band storage
ab[d, c] = H[c + d, c] (d < 2b). Pinned unknowns (``free`` False) get a zero gradient and
an identity row and column; the diagonal is damped, H_cc ← H_cc(1 + λ) (H_cc + λ|H_cc|
where negative), and the matrix Jacobi-scaled, ab ← S ab S with S = diag(|H_cc|(1 + λ))^{-1/2}.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpbtrf, dpbtrs


def assemble_gradient(grad: np.ndarray, free: np.ndarray, out: np.ndarray) -> None:
    """``out`` ← the global gradient of the per-interval gradients ``grad`` (M, 2b), zero
    on the pinned unknowns."""
    M, b2 = grad.shape
    b = b2 // 2
    out[:] = 0.0
    out[: M * b] += grad[:, :b].reshape(-1)
    out[b:] += grad[:, b:].reshape(-1)
    out[~free] = 0.0


def assemble_banded(hess: np.ndarray, free: np.ndarray, damping: float, ab: np.ndarray, s: np.ndarray) -> None:
    """``ab`` (2b, N) ← the damped, scaled lower band of the global matrix of the
    per-interval blocks ``hess`` (M, 2b, 2b); ``s`` (N) ← the scale factors."""
    M, b2, _ = hess.shape
    b = b2 // 2
    bw, N = ab.shape
    ab[...] = 0.0
    base = (np.arange(M) * b)[:, None]
    for d in range(min(bw, b2)):
        lc = np.arange(b2 - d)
        np.add.at(ab[d], (base + lc).reshape(-1), hess[:, lc + d, lc].reshape(-1))
    d0 = ab[0].copy()
    s[:] = np.where(free, 1.0 / np.sqrt(np.maximum(np.abs(d0) * (1 + damping), 1e-300)), 1.0)
    v = np.where(d0 >= 0, d0 * (1 + damping), d0 + damping * np.abs(d0))
    ab[0] = np.where(free, v * s * s, 1.0)
    for d in range(1, bw):
        both = free[: N - d] & free[d:]
        ab[d, : N - d] = np.where(both, ab[d, : N - d] * s[: N - d] * s[d:], 0.0)
        ab[d, N - d:] = 0.0


def band_cholesky(ab: np.ndarray, b: int) -> tuple[np.ndarray, int]:
    """LAPACK's dpbtrf on the lower band ``ab`` (in place where it can be): (factor, info).
    A factor with a NaN (or non-positive) diagonal entry is reported as not positive
    definite, info = its 1-based index, as the kernel does (dpbtrf itself returns 0 for a
    matrix with NaN entries)."""
    cb, info = dpbtrf(ab, lower=1, overwrite_ab=1)
    if info == 0:
        bad = ~(cb[0] > 0)
        if bad.any():
            info = int(np.argmax(bad)) + 1
    return cb, int(info)


def band_solve(cb: np.ndarray, b: int, rhs: np.ndarray) -> np.ndarray:
    """LAPACK's dpbtrs with the factor of :func:`band_cholesky`: H⁻¹ rhs."""
    return dpbtrs(cb, rhs, lower=1)[0]
