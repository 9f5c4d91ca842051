"""C² interpolation on a Lie group: quintic Hermite curves in exponential charts.

On a knot interval [t_k, t_k + h] the curve is

    x(t) = x_k · Exp(ξ(t − t_k)),   ξ a quintic polynomial in the Lie algebra,

with ξ(0) = 0, ξ'(0) = v_k, ξ''(0) = a_k and, at the far end,
ξ(h) = Log(x_k⁻¹ x_{k+1}), ξ'(h) = J_r(ξ_h)⁻¹ v_{k+1},
ξ''(h) = J_r(ξ_h)⁻¹ (a_{k+1} − DJ_r(ξ_h)[ξ'(h)] ξ'(h)).

Here v is the body velocity and a = v' its time derivative (both body coordinates), and
J_r(ξ) = Σ_{n≥0} (−ad_ξ)ⁿ/(n+1)! is the right Jacobian of Exp, so that the body velocity
of the curve is v = J_r(ξ) ξ' and v' = J_r(ξ) ξ'' + DJ_r(ξ)[ξ'] ξ'. Each knot's (x, v, a)
is therefore met exactly from both sides: x, v and v' — hence the covariant acceleration
v' + ∇_v v — are continuous, and the curve is C². On Rⁿ it is the usual quintic Hermite
interpolant, which contains every cubic spline.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .space import Space
from .kernels import _series_terms



@lru_cache(maxsize=None)
def _hermite_monomial_coeffs() -> np.ndarray:
    """C (6, 6): p(τ) = Σ_k C[k, j] τᵏ for data j in (p0, p0', p0'', p1, p1', p1'') (τ-derivs)."""
    rows = []
    for tau in (0.0, 1.0):
        for der in range(3):
            row = []
            for k in range(6):
                if k < der:
                    row.append(0.0)
                else:
                    f = np.prod(np.arange(k - der + 1, k + 1)) if der else 1.0
                    row.append(f * tau ** (k - der))
            rows.append(row)
    return np.linalg.inv(np.array(rows))


def hermite_basis(tau: np.ndarray, h: np.ndarray | float, order: int = 2) -> np.ndarray:
    """Quintic Hermite basis and its t-derivatives.

    Args:
        tau: local coordinates τ = (t − t_k)/h in [0, 1], shape (...).
        h: interval length(s) [s], broadcastable to tau.
        order: highest t-derivative returned.

    Returns:
        B of shape (order+1, ..., 6) with the curve's d-th t-derivative equal to
        Σ_j B[d, ..., j] · data_j, for data (p0, v0, a0, p1, v1, a1) given as t-derivatives.
    """
    tau = np.asarray(tau, dtype=float)
    h = np.asarray(h, dtype=float)
    P = np.empty(tau.shape + (6,))  # monomials τᵏ, k = 0 … 5
    P[..., 0] = 1.0
    for k in range(1, 6):
        P[..., k] = P[..., k - 1] * tau
    unit = h.ndim == 0 and float(h) == 1.0
    out = np.empty((order + 1,) + (tau.shape if unit else np.broadcast_shapes(tau.shape, h.shape)) + (6,))
    for d in range(order + 1):  # the d-th τ-derivative of the basis (= the t-derivative at h = 1)
        if out[d].shape == P.shape:
            np.matmul(P, _hermite_derivative_coeffs(d), out=out[d])
        else:
            out[d] = P @ _hermite_derivative_coeffs(d)  # (broadcast over h's other axes)
    if unit:
        return out
    # τ-derivative data scale: dp/dτ = h dp/dt, d²p/dτ² = h² d²p/dt²; the d-th t-derivative
    # is the τ-derivative over h^d
    h = h[..., None]
    scale = np.concatenate(np.broadcast_arrays(1.0, h, h * h, 1.0, h, h * h), axis=-1)
    for d in range(order + 1):
        out[d] *= scale / h**d if d else scale
    return out


@lru_cache(maxsize=None)
def _hermite_derivative_coeffs(d: int) -> np.ndarray:
    """(6, 6): the d-th τ-derivative of the basis is Σ_k τᵏ · out[k, j]."""
    D = np.zeros((6, 6))  # D[k − d, k] = k!/(k − d)!: d-th derivative of τᵏ
    for k in range(d, 6):
        D[k - d, k] = np.prod(np.arange(k - d + 1, k + 1)) if d else 1.0
    return D @ _hermite_monomial_coeffs()


def _num_terms(A: np.ndarray, space: Space | None = None, xi: np.ndarray | None = None) -> int:
    """Terms N of Σ_{n≤N} (−A)ⁿ/(n+1)! for a truncation error below kernels._SERIES_TOL (a bound
    from the largest operator norm ρ of A = ad_ξ in the batch: ρ^{N+1}/(N+2)! < tol).

    ρ is the group's closed-form bound on ‖ad_ξ‖₂ if it has one (``space.ad_norm_bound``
    with ``xi``), else the Frobenius norm (an upper bound of ‖A‖₂)."""
    bound = None if space is None or xi is None else space.ad_norm_bound
    if bound is not None:
        rho = float(np.max(bound(xi), initial=0.0))
    else:
        rho = float(np.sqrt(np.max(np.sum(A * A, axis=(-2, -1)), initial=0.0)))
    return getattr(_series_terms, "py_func", _series_terms)(rho)  # in Python: no compile for one scalar


def _coeffs(N: int) -> np.ndarray:
    return 1.0 / np.cumprod(np.arange(1, N + 2, dtype=float))  # c_n = 1/(n+1)!


def right_jacobian_apply(space: Space, xi: np.ndarray, y: np.ndarray) -> np.ndarray:
    """J_r(ξ) y = Σ (−1)ⁿ/(n+1)! ad_ξⁿ y, batched (Horner's scheme on the ad matrix)."""
    A = space.algebra.ad_matrix(xi)
    N = _num_terms(A, space, xi)
    c = _coeffs(N)
    y = np.broadcast_to(y, A.shape[:-1])[..., None]
    t = c[N] * y
    for k in range(N - 1, -1, -1):
        t = c[k] * y - A @ t
    return t[..., 0]


def _horner_with_derivative(space: Space, xi: np.ndarray, z: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Horner's scheme for J_r(ξ) Y together with its derivative in the direction ξ → ξ + εz.

    The pair (t, dt), t_k = c_k Y − ad_ξ t_{k+1}, evolves linearly:
    [t; dt] ← [c_k Y; 0] − [[ad_ξ, 0], [ad_z, ad_ξ]] [t; dt], one matrix product per step
    on the stacked 2n-vectors. Y: (..., n, k). Returns (J_r(ξ) Y, DJ_r(ξ)[z] Y[..., :1]),
    the derivative only for the first column.
    """
    n = space.dim
    A = space.algebra.ad_matrix(xi)
    Bz = space.algebra.ad_matrix(np.broadcast_to(z, A.shape[:-1]))
    N = _num_terms(A, space, xi)
    c = _coeffs(N)
    big = np.zeros(A.shape[:-2] + (2 * n, 2 * n))
    big[..., :n, :n] = A
    big[..., n:, n:] = A
    big[..., n:, :n] = Bz
    Ys = np.zeros(A.shape[:-2] + (2 * n, Y.shape[-1]))
    Ys[..., :n, :] = Y
    t = c[N] * Ys
    for k in range(N - 1, -1, -1):
        t = big @ t
        np.subtract(c[k] * Ys, t, out=t)
    return t[..., :n, :], t[..., n:, :1]


def right_jacobian_derivative_apply(
    space: Space, xi: np.ndarray, z: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """DJ_r(ξ)[z] y = d/dε J_r(ξ + εz) y at ε = 0, batched."""
    y = np.broadcast_to(y, np.broadcast_shapes(np.shape(xi), np.shape(y)))[..., None]
    return _horner_with_derivative(space, xi, z, y)[1][..., 0]


def right_jacobian_matrix(space: Space, xi: np.ndarray) -> np.ndarray:
    """J_r(ξ) as a matrix, shape (..., n, n)."""
    A = space.algebra.ad_matrix(xi)
    N = _num_terms(A, space, xi)
    c = _coeffs(N)
    eye = np.eye(space.dim)
    T = np.broadcast_to(c[N] * eye, A.shape).copy()
    for k in range(N - 1, -1, -1):
        T = c[k] * eye - A @ T
    return T


def chart_velocity_acceleration(space: Space, xi, dxi, ddxi):
    """Body velocity v = J_r(ξ)ξ' and its derivative v' = J_r(ξ)ξ'' + DJ_r(ξ)[ξ']ξ' in one
    pass of Horner's scheme (:func:`_horner_with_derivative` on the columns ξ', ξ''), batched."""
    xi, dxi, ddxi = np.broadcast_arrays(xi, dxi, ddxi)
    if xi.ndim > 2 and xi[..., 0].size > 8192:  # bounded temporaries: blocks along axis 0
        step = max(1, 8192 * xi.shape[0] // xi[..., 0].size)
        parts = [chart_velocity_acceleration(space, xi[i:i + step], dxi[i:i + step], ddxi[i:i + step])
                 for i in range(0, xi.shape[0], step)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    J, dJ = _horner_with_derivative(space, xi, dxi, np.stack([dxi, ddxi], axis=-1))
    return J[..., 0], J[..., 1] + dJ[..., 0]


def right_jacobian_inverse(space: Space, xi: np.ndarray) -> np.ndarray:
    """J_r(ξ)⁻¹, shape (..., n, n): the group's closed form when it has one (SO(3), SE(3):
    Pinocchio's Jlog3/Jlog6 formulas), else the inverse of the series matrix."""
    jinv = space.closed_form_right_jacobian_inv
    return np.linalg.inv(right_jacobian_matrix(space, xi)) if jinv is None else jinv(xi)


def chart_end_data(
    space: Space,
    x0: np.ndarray,
    x1: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
):
    """Far-end chart data (ξ_h, ξ'(h), ξ''(h)) of intervals from x0 to (x1, v1, a1), batched."""
    xih = space.difference(x0, x1)
    Jinv = right_jacobian_inverse(space, xih)
    d1 = (Jinv @ v1[..., None])[..., 0]
    rhs = a1 - right_jacobian_derivative_apply(space, xih, d1, d1)
    s1 = (Jinv @ rhs[..., None])[..., 0]
    return xih, d1, s1


def chart_curve(
    space: Space,
    basis: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    xih: np.ndarray,
    d1: np.ndarray,
    s1: np.ndarray,
):
    """Chart polynomial ξ and its first two t-derivatives at the basis' sample points.

    Args:
        basis: (3, ..., 6) from :func:`hermite_basis`; v0, a0, xih, d1, s1: (..., n)
            broadcastable against the basis' sample axes.

    Returns:
        (ξ, ξ', ξ''), each (..., n).
    """
    zero = np.zeros_like(xih)
    data = np.stack(np.broadcast_arrays(zero, v0, a0, xih, d1, s1), axis=-2)  # (..., 6, n)
    return tuple(np.einsum("...j,...jn->...n", basis[d], data) for d in range(3))


def curve_state(space: Space, x0: np.ndarray, xi, dxi, ddxi):
    """Point, body velocity, body acceleration v' and covariant acceleration of
    x0·Exp(ξ(t)) from the chart polynomial's values, batched.
    """
    x = space.integrate(x0, xi)
    v, a = chart_velocity_acceleration(space, xi, dxi, ddxi)
    return x, v, a, space.covariant_acceleration(x, v, a)
