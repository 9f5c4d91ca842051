"""Backtracking line search on the ℓ1 merit function φ(z) = J(z) + ρ Σ|c(z)| shared by the
unicycle's SQP solvers (banded and dense)."""

from __future__ import annotations

import numpy as np


def merit_line_search(evaluate, z: np.ndarray, free: np.ndarray, d: np.ndarray, ev, rho: float,
                      min_alpha: float = 1e-12):
    """Largest α = 1, ½, ¼, … ≥ min_alpha with z + α d (on the free unknowns) feasible and
    φ(z + αd) ≤ φ(z) + 10⁻⁴ α φ'(z; d) (+ a 1e-12 relative rounding slack), where
    φ'(z; d) = ∇J·d − ρ Σ|c| (d solves the linearised constraints).

    Args:
        evaluate: z ↦ evaluation with ``feasible``, ``cost`` and ``cons``.
        ev: the evaluation at z, with its gradient ``grad``.

    Returns:
        (accepted, alpha, z_trial).
    """
    gl1 = float(np.sum(np.abs(ev.cons)))
    phi = ev.cost + rho * gl1
    dphi = float(ev.grad @ d) - rho * gl1
    alpha = 1.0
    zt = z
    while alpha > min_alpha:
        zt = z.copy()
        zt[free] += alpha * d
        et = evaluate(zt)
        if et.feasible:
            phit = et.cost + rho * float(np.sum(np.abs(et.cons)))
            if phit <= phi + 1e-4 * alpha * dphi + 1e-12 * abs(phi):
                return True, alpha, zt
        alpha *= 0.5
    return False, alpha, zt
