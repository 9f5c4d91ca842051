"""Quadrature of the unicycle's direct methods: (u, ω) ↦ (θ, p) and the discrete cost.

The forward speed u and yaw rate ω are C¹ piecewise quintic Hermite polynomials
(:func:`planner.interpolation.hermite_basis`: nodal value, first and second derivative).
On a knot interval [t_k, t_k + h]

    θ(t_k + τh) = θ_k + ∫_0^{τh} ω dt = θ_k + Σ_j IB_j(τ) ω_j     (exact: :func:`integrated_basis`),
    p(t_k + τh) = p_k + ∫_0^{τh} u e(θ) dt,   e(θ) = (cos θ, sin θ),

the position integral by the 8-point Gauss–Legendre rule ∫_0^h f ≈ h Σ_g GW_g f(GTAU_g h),
and from t_k to the Gauss nodes themselves by the Lagrange-interpolant integration matrix
(:func:`_gauss_integration_matrix`). The cost J = ½∫ |D²x|² + σ|v|² + Σ_r V_r with
D²x = (u', ωu, ω') and |·|² = m x² + m y² + J θ² is integrated by the same rule
(:func:`gauss_cost_terms`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..interpolation import _hermite_monomial_coeffs

GAUSS_NODES = 8
_GX, _GW = np.polynomial.legendre.leggauss(GAUSS_NODES)
GTAU = 0.5 * (_GX + 1.0)
GW = 0.5 * _GW


def integrated_basis(tau, h) -> np.ndarray:
    """∫_0^{τh} B0 dt for the quintic Hermite basis (data as t-derivatives), (..., 6)."""
    tau, h = np.broadcast_arrays(np.asarray(tau, float), np.asarray(h, float))
    C = _hermite_monomial_coeffs()
    P = np.stack([tau ** (k + 1) / (k + 1) for k in range(6)], axis=-1)
    scale = np.stack([np.ones_like(h), h, h**2, np.ones_like(h), h, h**2], axis=-1)
    return np.einsum("...k,kj->...j", P, C) * scale * h[..., None]


@lru_cache(maxsize=None)
def _gauss_integration_matrix() -> np.ndarray:
    """A[g, g'] = ∫_0^{τ_g} ℓ_{g'}(s) ds for the Lagrange basis on the Gauss nodes."""
    G = GAUSS_NODES
    V = np.vander(2 * GTAU - 1, G, increasing=True)  # Legendre-interval monomials
    coef = np.linalg.inv(V)  # ℓ_j(x) = Σ_k coef[k, j] x^k, x = 2τ − 1
    A = np.zeros((G, G))
    for g in range(G):
        x = 2 * GTAU[g] - 1
        ints = np.array([(x ** (k + 1) - (-1) ** (k + 1)) / (k + 1) for k in range(G)]) * 0.5
        A[g] = ints @ coef
    return A


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def gauss_cost_terms(problem, wq, u, u1, r, r1, pn):
    """The discrete cost from u, u', ω, ω' at the Gauss nodes (weights ``wq`` = h·GW, any
    shape) and the node positions ``pn`` (..., 2):

        acceleration ½Σ wq (m u'² + m (ωu)² + J ω'²),  velocity ½σ Σ wq (m u² + J ω²),
        obstacle j   ½Σ wq τ_j/f_j,  f_j = |p − c_j|² − ρ_j²  (+∞ if some f_j ≤ 0).

    Returns (cost, terms, feasible, fs) with fs = [(p − c_j, f_j)] per obstacle."""
    sp = problem.space
    m, J, sig = sp.mass, sp.inertia_scalar, problem.sigma
    terms = {
        "acceleration": 0.5 * float(np.sum(wq * (m * u1**2 + m * (r * u) ** 2 + J * r1**2))),
        "velocity": 0.5 * sig * float(np.sum(wq * (m * u**2 + J * r**2))),
    }
    feasible = True
    fs = []
    for j, ob in enumerate(problem.obstacles):
        d = pn - ob.center
        f = np.sum(d * d, -1) - ob.radius**2
        fs.append((d, f))
        if np.any(f <= 0):
            feasible = False
            terms[f"obstacle {j}"] = np.inf
        else:
            terms[f"obstacle {j}"] = 0.5 * float(np.sum(wq * ob.tau / f))
    cost = float(sum(terms.values())) if feasible else np.inf
    return cost, terms, feasible, fs
