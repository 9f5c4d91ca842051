"""Left-invariant metrics on a Lie algebra: Levi-Civita connection and curvature.

With the inner product ⟨u, w⟩ = uᵀ 𝕀 w on the Lie algebra 𝔤 (𝕀 the body's inertia),
the Levi-Civita connection restricted to left-invariant fields is

    ∇_u w = ½ [u, w] − ½ 𝕀⁻¹ (ad_uᵀ 𝕀 w + ad_wᵀ 𝕀 u)

and the curvature is R(u, w) z = ∇_u ∇_w z − ∇_w ∇_u z − ∇_[u,w] z. Both are
multilinear with constant coefficients, so they are stored as tensors built once from
the structure constants c[i, j, :] = [e_i, e_j]:

    Γ[i, j, :] = ∇_{e_i} e_j,     Rt[i, j, l, :] = R(e_i, e_j) e_l.

A vector field W = x·w along a curve x with body velocity v has covariant derivative
DW/dt = x·(w' + ∇_v w); in particular the covariant acceleration is v' + ∇_v v.
"""

from __future__ import annotations

import numpy as np


class LeftInvariantMetric:
    """Connection and curvature of the metric 𝕀 on a Lie algebra.

    Args:
        structure: structure constants, shape (n, n, n), ``structure[i, j] = [e_i, e_j]``.
        inertia: symmetric positive-definite (n, n) matrix 𝕀.
        bracket: optional closed-form batched bracket (same result as the structure
            constants, faster); the tests check they agree.
    """

    def __init__(self, structure: np.ndarray, inertia: np.ndarray, bracket=None):
        self._fast_bracket = bracket
        self.structure = np.asarray(structure, dtype=float)
        self.inertia = np.asarray(inertia, dtype=float)
        n = self.inertia.shape[0]
        self.dim = n
        self.inertia_inv = np.linalg.inv(self.inertia)
        # 𝕀 = C Cᵀ (lower Cholesky); ‖u‖² = |Cᵀ u|².
        self.chol = np.linalg.cholesky(self.inertia)
        c = self.structure
        # ad_{e_i} as matrices: ad[i][k, j] = c[i, j, k].
        ad = np.transpose(c, (0, 2, 1))
        gamma = np.empty((n, n, n))
        for i in range(n):
            for j in range(n):
                ui = np.eye(n)[i]
                wj = np.eye(n)[j]
                term = ad[i].T @ self.inertia @ wj + ad[j].T @ self.inertia @ ui
                gamma[i, j] = 0.5 * c[i, j] - 0.5 * self.inertia_inv @ term
        self.gamma = gamma
        # R(e_i, e_j) e_l = ∇_i ∇_j e_l − ∇_j ∇_i e_l − ∇_{[e_i,e_j]} e_l
        curv = np.einsum("jlm,imk->ijlk", gamma, gamma) - np.einsum("ilm,jmk->ijlk", gamma, gamma)
        curv -= np.einsum("ijm,mlk->ijlk", c, gamma)
        self.curvature_tensor = curv

    # ---- products (batched over leading axes; matmul-based for speed) ------------------
    def inner(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """⟨u, w⟩ = uᵀ 𝕀 w, batched."""
        return np.sum((u @ self.inertia) * w, axis=-1)

    @staticmethod
    def _bilinear_matrix(u: np.ndarray, tensor: np.ndarray) -> np.ndarray:
        """M(u)[k, j] = Σ_i u_i T[i, j, k], batched."""
        n = tensor.shape[0]
        m = (u @ tensor.reshape(n, n * n)).reshape(u.shape[:-1] + (n, n))
        return np.swapaxes(m, -1, -2)

    def ad_matrix(self, u: np.ndarray) -> np.ndarray:
        """ad_u as a matrix, shape (..., n, n): ad_u w = [u, w]."""
        return self._bilinear_matrix(u, self.structure)

    def bracket(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Lie bracket [u, w], batched."""
        if self._fast_bracket is not None:
            return self._fast_bracket(u, w)
        u, w = np.broadcast_arrays(u, w)
        return (self.ad_matrix(u) @ w[..., None])[..., 0]

    def connection_matrix(self, u: np.ndarray) -> np.ndarray:
        """The matrix Γ_u of z ↦ ∇_u z, shape (..., n, n)."""
        return self._bilinear_matrix(u, self.gamma)

    def connection(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """∇_u w for left-invariant fields, batched."""
        u, w = np.broadcast_arrays(u, w)
        return (self.connection_matrix(u) @ w[..., None])[..., 0]

    def curvature(self, u: np.ndarray, w: np.ndarray, z: np.ndarray) -> np.ndarray:
        """R(u, w) z, batched."""
        return np.einsum("...i,...j,...l,ijlk->...k", u, w, z, self.curvature_tensor, optimize=True)

    def curvature_matrix_first(self, v: np.ndarray) -> np.ndarray:
        """The matrix of z ↦ R(z, v) v, shape (..., n, n)."""
        n = self.dim
        R2 = self.__dict__.get("_curv_vv")
        if R2 is None:
            # R2[(j, l), (k, i)] = Rt[i, j, l, k]: the matrix entries are quadratic in v
            R2 = np.ascontiguousarray(np.transpose(self.curvature_tensor, (1, 2, 3, 0)).reshape(n * n, n * n))
            self._curv_vv = R2
        vv = (v[..., :, None] * v[..., None, :]).reshape(v.shape[:-1] + (n * n,))
        return (vv @ R2).reshape(v.shape[:-1] + (n, n))

    def sharp(self, covector: np.ndarray) -> np.ndarray:
        """𝕀⁻¹ applied to a covector (the gradient of a body-frame differential)."""
        return covector @ self.inertia_inv.T
