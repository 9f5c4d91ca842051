"""Knot meshes and the discrete energy of a C² Hermite curve, with its Galerkin gradient.

A :class:`Mesh` splits each segment [T_{i−1}, T_i] into an integer number of equal
steps near ``dt``. The unknowns are nodal data (x_k, v_k, a_k) at every knot (point,
body velocity, its derivative), interpolated by :mod:`planner.interpolation`. The energy

    J_h = Σ_k Σ_q ω_kq · ½ (‖w₂‖² + σ ‖v‖² + Σ_r V_r(x))

uses Gauss–Legendre quadrature on each knot interval (w₂ the covariant acceleration of
the interpolant, exact for the Rⁿ cubic-spline energy).

Variations are x → x·Exp(η) with η a quintic Hermite field given by nodal data
(η_k, η'_k, η''_k). Their first-order effect on the integrands is exact (Milnor's
lemma, in body coordinates, with D the covariant derivative along x):

    δ(D²x) = D²η + R(η, v) v,  D²η = η'' + 2 ∇_v η' + (∇_{v'} + ∇_v ∇_v) η,
    δ(dx/dt) = Dη = η' + ∇_v η,        δV = dV · η.

so the gradient assembled below is the first variation of J at the discrete curve tested
against the Hermite space (a Galerkin residual), and its Gauss–Newton matrix uses the
same linearisation (plus the PSD part of the potentials' Hessians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ProblemError
from .interpolation import chart_curve, chart_end_data, curve_state, hermite_basis
from .problem import Problem

GAUSS_POINTS = 5
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GAUSS_POINTS)
GAUSS_TAU = 0.5 * (_GL_X + 1.0)
GAUSS_WEIGHTS = 0.5 * _GL_W


@dataclass
class Mesh:
    """Knot times of a discretisation.

    Attributes:
        knots: knot times t_0 < … < t_M [s].
        h: interval lengths, shape (M,).
        waypoint_knots: index of the knot at each waypoint time, shape (N+1,).
        segment_of_interval: segment index of each interval, shape (M,).
    """

    knots: np.ndarray
    h: np.ndarray
    waypoint_knots: np.ndarray
    segment_of_interval: np.ndarray

    @classmethod
    def build(cls, times: np.ndarray, dt: float, min_steps: int = 2) -> Mesh:
        """Split every segment into round(T_i/dt) ≥ ``min_steps`` equal steps.

        Raises:
            ProblemError: if dt is not a positive number or too coarse for a segment.
        """
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ProblemError(f"dt: expected a positive number, got {dt!r}") from None
        if not np.isfinite(dt) or dt <= 0:
            raise ProblemError(f"dt: expected a positive number, got {dt!r}")
        durations = np.diff(times)
        steps = []
        for i, T in enumerate(durations):
            k = int(round(T / dt))
            if k < min_steps:
                raise ProblemError(
                    f"dt: {dt} s is too coarse for segment {i} ({times[i]} s to {times[i + 1]} s, "
                    f"{T:.4g} s long): it needs at least {min_steps} steps, use dt <= {T / min_steps:.4g}"
                )
            steps.append(k)
        return cls.from_steps(times, np.array(steps))

    @classmethod
    def from_steps(cls, times: np.ndarray, steps: np.ndarray) -> Mesh:
        """Segment i split into steps[i] equal intervals."""
        knots = [np.array([times[0]])]
        seg = []
        for i, k in enumerate(steps):
            knots.append(np.linspace(times[i], times[i + 1], int(k) + 1)[1:])
            seg.extend([i] * int(k))
        knots = np.concatenate(knots)
        wp = np.concatenate([[0], np.cumsum(steps)]).astype(int)
        knots[wp] = times  # exact waypoint times at the segment ends
        return cls(knots, np.diff(knots), wp, np.array(seg))

    def basis(self, tau: np.ndarray, order: int = 2) -> np.ndarray:
        """Hermite basis at local points tau of every interval, (order+1, M, Q, 6), cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), order)
        if key not in cache:
            cache[key] = hermite_basis(tau[None, :], self.h[:, None], order=order)
        return cache[key]

    @property
    def num_intervals(self) -> int:
        return self.h.size

    def locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interval index and local τ ∈ [0, 1] of times t (clipped to the mesh)."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, self.num_intervals - 1)
        tau = (t - self.knots[k]) / self.h[k]
        return k, np.clip(tau, 0.0, 1.0)


@dataclass
class CurveEvaluation:
    """The discrete curve at the quadrature points and its energy (and derivatives)."""

    cost: float
    cost_terms: dict
    feasible: bool
    x: np.ndarray
    v: np.ndarray
    w2: np.ndarray
    gradient: np.ndarray | None = None  # (M, 6n) local, per interval
    hessian: np.ndarray | None = None  # (M, 6n, 6n) local, per interval


def variation_matrices(metric, v: np.ndarray, a: np.ndarray):
    """Matrices of the linearisation under x → x·Exp(εη) (body coordinates, batched):

        δ(D²x) = η'' + A1 η' + A0 η,   A1 = 2Γ_v,  A0 = Γ_{v'} + Γ_v Γ_v + R(·, v)v,
        δ(dx/dt) = η' + Γ_v η,

    with Γ_u the matrix of z ↦ ∇_u z and a = v'. Returns (A0, A1, Γ_v).
    """
    Gv = metric.connection_matrix(v)
    Ga = metric.connection_matrix(a)
    Rv = metric.curvature_matrix_first(v)
    return Ga + Gv @ Gv + Rv, 2 * Gv, Gv


def evaluate_curve(
    problem: Problem,
    mesh: Mesh,
    X: np.ndarray,
    V: np.ndarray,
    A: np.ndarray,
    derivatives: bool = False,
    tau: np.ndarray = GAUSS_TAU,
    weights: np.ndarray = GAUSS_WEIGHTS,
) -> CurveEvaluation:
    """Energy of the Hermite curve with nodal data (X, V, A), optionally with the
    per-interval Galerkin gradient and Gauss–Newton matrix.
    """
    space = problem.space
    metric = space.metric
    n = space.dim
    h = mesh.h
    xih, d1, s1 = chart_end_data(space, X[:-1], X[1:], V[1:], A[1:])
    B = mesh.basis(tau)  # (3, M, Q, 6)
    xi, dxi, ddxi = chart_curve(
        space, B, V[:-1, None], A[:-1, None], xih[:, None], d1[:, None], s1[:, None]
    )
    x0 = X[:-1][:, None]
    x, v, a, w2 = curve_state(space, x0, xi, dxi, ddxi)
    om = h[:, None] * weights[None, :]  # (M, Q)
    acc = 0.5 * np.sum(om * metric.inner(w2, w2))
    vel = 0.5 * problem.sigma * np.sum(om * metric.inner(v, v))
    terms = {"acceleration": acc, "velocity": vel}
    feasible = True
    pot_total = 0.0
    for j, ob in enumerate(problem.obstacles):
        f = ob.level(space, x)
        if np.any(f <= 0):
            feasible = False
            terms[f"obstacle {j}"] = np.inf
            continue
        val = 0.5 * np.sum(om * ob.tau / f)
        terms[f"obstacle {j}"] = val
        pot_total += val
    cost = acc + vel + pot_total if feasible else np.inf
    ev = CurveEvaluation(cost, terms, feasible, x, v, w2)
    if not derivatives or not feasible:
        return ev

    A0, A1, Gv = variation_matrices(metric, v, a)
    eye = np.eye(n)
    B0, B1, B2 = B[0], B[1], B[2]  # (M, Q, 6)
    # Jacobians w.r.t. local nodal data c = (η_k, η'_k, η''_k, η_{k+1}, η'_{k+1}, η''_{k+1})
    Jw = (
        B2[..., :, None, None] * eye
        + B1[..., :, None, None] * A1[..., None, :, :]
        + B0[..., :, None, None] * A0[..., None, :, :]
    )  # (M, Q, 6, n, n): block j maps c_j to δw₂
    Jv = B1[..., :, None, None] * eye + B0[..., :, None, None] * Gv[..., None, :, :]
    M_, Q = om.shape
    Jw = np.transpose(Jw, (0, 1, 3, 2, 4)).reshape(M_, Q, n, 6 * n)
    Jv = np.transpose(Jv, (0, 1, 3, 2, 4)).reshape(M_, Q, n, 6 * n)
    C = metric.chol  # 𝕀 = C Cᵀ
    sq = np.sqrt(om)[..., None, None]
    Wj = (sq * np.swapaxes(C, 0, 1) @ Jw).reshape(M_, Q * n, 6 * n)  # √ω Cᵀ Jw
    rw = (np.sqrt(om)[..., None] * (w2 @ C)).reshape(M_, Q * n)  # √ω Cᵀ w₂
    grad = np.einsum("mia,mi->ma", Wj, rw)
    hess = np.swapaxes(Wj, 1, 2) @ Wj
    if problem.sigma > 0:
        Wv = (sq * np.swapaxes(C, 0, 1) @ Jv).reshape(M_, Q * n, 6 * n)
        rv = (np.sqrt(om)[..., None] * (v @ C)).reshape(M_, Q * n)
        grad += problem.sigma * np.einsum("mia,mi->ma", Wv, rv)
        hess += problem.sigma * (np.swapaxes(Wv, 1, 2) @ Wv)
    if problem.obstacles:
        dV = np.zeros(v.shape)
        HV = np.zeros(v.shape + (n,))
        for ob in problem.obstacles:
            dV += ob.differential(space, x)
            HV += ob.gauss_newton_hessian(space, x)
        # Jx block j = B0[j] I
        grad += np.einsum("mqj,mqi->mji", 0.5 * om[..., None] * B0, dV).reshape(M_, 6 * n)
        BB = np.einsum("mqj,mqk->mqjk", 0.5 * om[..., None] * B0, B0)
        hpos = np.einsum("mqjk,mqab->mjakb", BB, HV, optimize=True).reshape(M_, 6 * n, 6 * n)
        hess += hpos
    ev.gradient = grad
    ev.hessian = hess
    return ev


def fine_clearance(
    problem: Problem, mesh: Mesh, X, V, A, samples_per_interval: int = 8
) -> np.ndarray:
    """Minimum signed clearance to each obstacle on a grid finer than the knots."""
    if not problem.obstacles:
        return np.zeros(0)
    tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
    space = problem.space
    xih, d1, s1 = chart_end_data(space, X[:-1], X[1:], V[1:], A[1:])
    B = hermite_basis(tau[None, :], mesh.h[:, None], order=0)
    zero = np.zeros_like(xih)
    data = np.stack([zero, V[:-1], A[:-1], xih, d1, s1], axis=-2)
    xi = np.einsum("mqj,mjn->mqn", B[0], data)
    x = space.compose(X[:-1][:, None], space.exp(xi))
    return np.array([np.min(ob.clearance(space, x)) for ob in problem.obstacles])
