"""Clearance of a Hermite curve proved between its knots, from a bound on its speed.

On the free bodies an obstacle's clearance c(t) changes no faster than the body velocity's
norm |v| plus the obstacle's own speed (``space.clearance_follows_speed``: a sphere's
|p − c(t)| − ρ has rate ≤ |ṗ| + |ċ| ≤ |v| + |ċ|, a forbidden orientation's |Log(QᵀR)| − ρ
rate ≤ |ω| ≤ |v|). With L a bound on that rate over a knot interval [a, b],

    c(t) ≥ max(c_a − L(t − a), c_b − L(b − t)) ≥ (c_a + c_b)/2 − L(b − a)/2,

so a curve whose knot clearances pass that test on every interval is outside every
obstacle at every t, not only at samples (and on an interval that fails it, the same test
between the samples of a finer grid). L comes from the nodal data alone
(:func:`speed_bound`), c_a and c_b from the knots' points, which are the nodal points
themselves: the test costs one clearance per knot and obstacle, where a sampled check
costs one per sample.
"""

from __future__ import annotations

from math import comb

import numpy as np

from . import compiled
from .interpolation import hermite_basis

#: :func:`proven_clear` samples the intervals its knot test leaves open only while they are
#: at most this share of the mesh (beyond it the callers' own grids are as cheap)
SAMPLED_SHARE = 0.25


def _basis_maxima() -> tuple[np.ndarray, np.ndarray]:
    """max over τ ∈ [0, 1] of |B'_j| and |B_j| at h = 1 for the data (v0, a0, p1, v1, a1)
    (p0 = 0 in the chart), on a fine grid, 1 % added for the grid."""
    B = hermite_basis(np.linspace(0.0, 1.0, 2001), 1.0, order=1)
    cols = [1, 2, 3, 4, 5]
    return 1.01 * np.abs(B[1][:, cols]).max(axis=0), 1.01 * np.abs(B[0][:, cols]).max(axis=0)


def _bernstein_speed(degree: int = 8) -> np.ndarray:
    """(degree + 1, 5): the Bernstein coefficients on [0, 1] of B'_j for the data (v0, a0,
    p1, v1, a1) at h = 1 (quartics, from their values at five points), raised to
    ``degree`` (each raise moves the coefficients towards the polynomial's values). The
    derivative ξ'(τ) = Σ_i b_i β_i(τ) with b_i = Σ_j C[i, j] data_j is a convex
    combination of the b_i, so |ξ'(τ)| ≤ max_i |b_i|: near |ξ'| itself where ξ' is smooth
    across the interval (measured 1.07× on the paper's example, where the basis maxima
    give 4.2×)."""
    tau = np.linspace(0.0, 1.0, 5)
    E = np.array([[comb(4, i) * t**i * (1.0 - t) ** (4 - i) for i in range(5)] for t in tau])
    C = np.linalg.solve(E, hermite_basis(tau, 1.0, order=1)[1][:, 1:6])
    for d in range(4, degree):  # degree d → d + 1: c'_i = (i c_{i−1} + (d + 1 − i) c_i)/(d + 1)
        up = np.zeros((d + 2, 5))
        up[1:] += (np.arange(1, d + 2) / (d + 1))[:, None] * C
        up[:-1] += (1.0 - np.arange(0, d + 1) / (d + 1))[:, None] * C
        C = up
    return C


BASIS_SPEED, BASIS_REACH = _basis_maxima()
BERNSTEIN_SPEED = _bernstein_speed()


def speed_bound(h: np.ndarray, V: np.ndarray, A: np.ndarray, chart, compiled_kernel: bool = False) -> np.ndarray:
    """A bound on the body velocity's norm |v| on each knot interval [m/s, rad/s], shape
    (M,), from the nodal data (V, A: (M + 1, n)) and the chart's far-end data ``chart`` =
    (ξ, ξ', ξ'') of each interval (each (M, n)); h: the interval lengths [s]. The chart
    curve ξ(τ) = Σ_j B_j(τ) data_j (data 0, V_k, A_k, ξ_k, ξ'_k, ξ''_k as τ-derivatives)
    has |ξ'| below both Σ_j max|B'_j| |data_j| (the quintic Hermite basis' maxima,
    :data:`BASIS_SPEED`) and the largest of its Bernstein coefficients
    (:data:`BERNSTEIN_SPEED`, a factor 1 + 1e-9 for their rounding), and v = dexp(ξ)ξ'
    adds at most the factor 1 + |ξ| (:data:`BASIS_REACH` bounds |ξ| alike).
    ``compiled_kernel``: by the compiled kernel (the same sums, interval by interval;
    where the space's kernels are ready, :func:`planner.compiled.supports_space`)."""
    if compiled_kernel:
        return compiled.speed_bound(h, V, A, chart, BERNSTEIN_SPEED, BASIS_SPEED, BASIS_REACH)
    scale = np.stack([h, h * h, np.ones_like(h), h, h * h])
    data = np.stack([V[:-1], A[:-1], *chart]) * scale[:, :, None]  # (5, M, n) τ-derivative data
    norms = np.sqrt(np.einsum("jmi,jmi->jm", data, data))
    coeffs = np.einsum("kj,jmi->kmi", BERNSTEIN_SPEED, data)
    hull = (1.0 + 1e-9) * np.sqrt(np.einsum("kmi,kmi->km", coeffs, coeffs)).max(axis=0)
    return np.minimum(BASIS_SPEED @ norms, hull) / h * (1.0 + BASIS_REACH @ norms)


def obstacle_drift(problem) -> float:
    """The fastest obstacle's speed [m/s] (0 where none moves)."""
    return max((float(np.linalg.norm(ob.velocity)) if getattr(ob, "moving", False) else 0.0
                for ob in problem.obstacles), default=0.0)


def proven_clear(problem, mesh, X, V, A, chart, samples_per_interval: int = 16) -> bool:
    """True if the Hermite curve of the nodal data (X, V, A) on ``mesh`` (with its chart
    data ``chart``, see :func:`speed_bound`) is outside every obstacle of ``problem`` at
    every t: by the knot test of the module docstring, and on the intervals it leaves
    open (at most :data:`SAMPLED_SHARE` of them) by the same test between the samples of
    a grid ``samples_per_interval`` times finer than the knots (compiled, where the
    problem has kernels). False where the tests do not prove it (the curve may still be
    clear) or do not apply (a space whose clearances do not follow the body velocity, a
    robot's; a transcription's own curve)."""
    if not problem.obstacles:
        return True
    space = problem.space
    if not space.clearance_follows_speed or space.transcription is not None or chart is None or len(chart) != 3:
        return False
    L = speed_bound(mesh.h, V, A, chart, compiled.supports_space(space)) + obstacle_drift(problem)
    reach = L * mesh.h  # (M,) how far the clearance can move over an interval
    c = space.obstacle_clearances(problem.obstacles, X, mesh.knots - problem.times[0])  # (O, M + 1)
    low = 0.5 * (c[:, :-1] + c[:, 1:]) - 0.5 * reach[None, :]
    open_ = np.nonzero(~np.all(low > 0, axis=0))[0]
    if open_.size == 0:
        return True
    if open_.size > SAMPLED_SHARE * mesh.num_intervals or not compiled.supports(problem):
        return False
    mins = compiled.interval_clearance(problem, mesh, X, V, A, samples_per_interval, chart, open_)
    return bool(np.all(mins - 0.5 * reach[open_][None, :] / samples_per_interval > 0))
