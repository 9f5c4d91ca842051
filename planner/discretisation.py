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

The Newton matrix (:func:`newton_point_matrices`, the default matrix) is the
symmetric part of the residual's derivative when the curve moves by x → x·Exp(εη) with
the same Hermite field η: exact at each quadrature point (tests/test_newton.py checks it
against finite differences on every group, with obstacles). The solver's retraction
moves the Hermite curve by a field equal to η to interpolation accuracy (exactly on Rⁿ;
on the groups to O(h²) in η, better on smooth curves), so Newton converges at a rate of
that order per step, not strictly quadratically; the dropped antisymmetric part
½ dJ[[η, φ]] is the residual tested against brackets, small near a solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import compiled
from .errors import ProblemError
from .evaluation import CurveEvaluation
from .interpolation import chart_end_data, chart_velocity_acceleration, hermite_basis
from .problem import Problem


GAUSS_POINTS = 5
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GAUSS_POINTS)
GAUSS_TAU = 0.5 * (_GL_X + 1.0)
GAUSS_WEIGHTS = 0.5 * _GL_W


#: meshes kept by :meth:`Mesh.from_steps` (least recently used dropped first), and the
#: most intervals they may hold together (their cached bases and kernel constants are
#: kept with them: the numpy path's bases take ~4 kB per interval)
MESH_CACHE = 16
MESH_CACHE_INTERVALS = 25_000
_MESHES: dict = {}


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
        """Segment i split into steps[i] equal intervals. The same (times, steps) give the
        same Mesh object (the last few are kept, :data:`MESH_CACHE`, with the quadrature
        bases and kernel constants they cache: a planner solving one problem over and over
        builds them once); so a Mesh and its arrays must never be modified in place."""
        key = (np.asarray(times, dtype=float).tobytes(), np.asarray(steps, dtype=np.int64).tobytes())
        mesh = _MESHES.pop(key, None)  # (re-inserted last: least recently used first out)
        if mesh is None:
            mesh = cls._from_steps(times, steps)
        _MESHES[key] = mesh
        while len(_MESHES) > 1 and (len(_MESHES) > MESH_CACHE
                                    or sum(m.num_intervals for m in _MESHES.values()) > MESH_CACHE_INTERVALS):
            _MESHES.pop(next(iter(_MESHES)))
        return mesh

    @classmethod
    def _from_steps(cls, times: np.ndarray, steps: np.ndarray) -> Mesh:
        knots = [np.array([times[0]])]
        seg = []
        for i, k in enumerate(steps):
            knots.append(np.linspace(times[i], times[i + 1], int(k) + 1)[1:])
            seg.extend([i] * int(k))
        knots = np.concatenate(knots)
        wp = np.concatenate([[0], np.cumsum(steps)]).astype(int)
        knots[wp] = times  # exact waypoint times at the segment ends
        return cls(knots, np.diff(knots), wp, np.array(seg))

    def refined(self, intervals: np.ndarray, parts: int = 4) -> Mesh:
        """This mesh with each of ``intervals`` split into ``parts`` equal intervals."""
        split = np.ones(self.num_intervals, dtype=int)
        split[np.asarray(intervals, dtype=int)] = int(parts)
        knots = [self.knots[:1]]
        for m in range(self.num_intervals):
            knots.append(np.linspace(self.knots[m], self.knots[m + 1], split[m] + 1)[1:])
        knots = np.concatenate(knots)
        first = np.concatenate([[0], np.cumsum(split)])  # new index of each old knot
        return Mesh(knots, np.diff(knots), first[self.waypoint_knots], np.repeat(self.segment_of_interval, split))

    def basis(self, tau: np.ndarray, order: int = 2) -> np.ndarray:
        """Hermite basis at local points tau of every interval, (order+1, M, Q, 6), cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), order)
        if key not in cache:
            cache[key] = hermite_basis(tau[None, :], self.h[:, None], order=order)
        return cache[key]

    def stacked_basis(self, tau: np.ndarray) -> np.ndarray:
        """The basis as (M, 3Q, 6) with rows (derivative, point), cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), "stacked")
        if key not in cache:
            B = self.basis(tau)
            cache[key] = np.ascontiguousarray(np.transpose(B, (1, 0, 2, 3)).reshape(self.num_intervals, -1, 6))
        return cache[key]

    def quadrature_basis(self, tau: np.ndarray) -> np.ndarray:
        """The basis as (M, Q, 6, 3): [m, q, j, d] = B[d, m, q, j], cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), "quadrature")
        if key not in cache:
            cache[key] = np.ascontiguousarray(np.transpose(self.basis(tau), (1, 2, 3, 0)))
        return cache[key]

    def gradient_basis(self, tau: np.ndarray) -> np.ndarray:
        """The basis as (M, 6, 3Q): [m, j, 3q + d] = B[d, m, q, j], cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), "gradient")
        if key not in cache:
            B = self.basis(tau)
            cache[key] = np.ascontiguousarray(np.transpose(B, (1, 3, 2, 0)).reshape(self.num_intervals, 6, -1))
        return cache[key]

    def half_weighted_b0(self, tau: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """½ ω B0, (M, Q, 6), cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), weights.tobytes(), "hb0")
        if key not in cache:
            om = self.h[:, None] * weights[None, :]
            cache[key] = 0.5 * om[..., None] * self.basis(tau)[0]
        return cache[key]

    def b0_outer(self, tau: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """½ ω B0_j B0_k as (M, 36, Q), cached."""
        cache = self.__dict__.setdefault("_basis_cache", {})
        key = (tau.tobytes(), weights.tobytes(), "b0b0")
        if key not in cache:
            B0 = self.basis(tau)[0]
            hb = self.half_weighted_b0(tau, weights)
            BB = np.einsum("mqj,mqk->mjkq", hb, B0).reshape(self.num_intervals, 36, -1)
            cache[key] = np.ascontiguousarray(BB)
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
    ev = _evaluate(problem, mesh, X, V, A, derivatives, derivatives, tau, weights)
    if ev.hessian is not None:
        ev.hessian = ev.hessian.copy()  # the solver's is a reused buffer
    if ev.gauss_newton is not None:
        gn = ev.gauss_newton().copy()
        ev.gauss_newton = lambda: gn
    return ev


def _sphere_terms(space, x, spheres, om, want, t=None, full=False, with_psd=False):
    """Feasibility, potential energy and (optionally) the summed body differential and PSD
    Hessian of sphere potentials V = τ/(|p − c(t)|² − ρ²), all spheres at once (chunked).
    Same formulas as :class:`~planner.obstacles.Sphere`; ``t`` (M, Q): the points' times
    since T_0 (moving centres). Returns (feasible, values, dV, HV).

    ``full``: HV is the whole Hessian of ζ ↦ Σ V(x·Exp(ζ)) at ζ = 0 (symmetric; see
    :func:`_position_second_variation`) instead of its PSD part:
    8 Pᵀ(Σ τ d dᵀ/f³)P − 2 (Σ τ/f²) PᵀP − 2 ∂²p[Σ τ d/f²]. ``with_psd``: the PSD part too,
    as a fifth element (None where HV is)."""
    p = space.position(x)  # (M, Q, 3)
    centers = np.array([ob.center for ob in spheres])
    velocities = np.array([ob.velocity for ob in spheres])
    moving = t is not None and bool(np.any(velocities))
    r2 = np.array([ob.radius**2 for ob in spheres])
    taus = np.array([ob.tau for ob in spheres])
    pd = p.shape[-1]
    vals = np.empty(len(spheres))
    gsum = np.zeros(p.shape) if want else None  # Σ τ d / f²
    hsum = np.zeros(p.shape + (pd,)) if want else None  # Σ τ d dᵀ / f³
    wsum = np.zeros(p.shape[:-1]) if want and full else None  # Σ τ / f²
    chunk = max(1, int(4e6 // max(p[..., 0].size * pd, 1)))
    feasible = True
    for s0 in range(0, len(spheres), chunk):
        sl = slice(s0, s0 + chunk)
        d = p[..., None, :] - centers[sl]  # (M, Q, S, pd)
        if moving:
            d = d - t[..., None, None] * velocities[sl]
        f = np.einsum("...i,...i->...", d, d) - r2[sl]
        if np.any(f <= 0):
            bad = np.nonzero(np.any(f.reshape(-1, f.shape[-1]) <= 0, axis=0))[0]
            vals[s0 + bad] = np.inf
            feasible = False
            ok = np.ones(f.shape[-1], dtype=bool)
            ok[bad] = False
            f = np.where(ok, f, 1.0)
        else:
            ok = None
        inv = 1.0 / f
        vals[sl] = 0.5 * np.einsum("mq,mqs->s", om, inv) * taus[sl]
        if ok is not None:
            vals[s0 + np.nonzero(~ok)[0]] = np.inf
        if want and feasible:
            wt = taus[sl] * inv * inv  # τ / f²
            gsum += np.einsum("...s,...si->...i", wt, d)
            hsum += np.swapaxes((wt * inv)[..., None] * d, -1, -2) @ d
            if wsum is not None:
                wsum += np.sum(wt, axis=-1)
    if not want or not feasible:
        return (feasible, vals, None, None) + ((None,) if with_psd else ())
    P = space.position_jacobian(x)  # (M, Q, pd, n)
    dV = -2.0 * np.einsum("...i,...ij->...j", gsum, P)
    HV = 8.0 * np.swapaxes(P, -1, -2) @ hsum @ P
    psd = HV.copy() if with_psd else None
    if full:
        HV -= 2.0 * wsum[..., None, None] * (np.swapaxes(P, -1, -2) @ P)
        HV -= 2.0 * _position_second_variation(space, P, gsum)
    return (feasible, vals, dV, HV) + ((psd,) if with_psd else ())


def _position_second_variation(space, P, g):
    """The symmetric matrix Hp (..., n, n) with gᵀ ∂²p(u, w) = wᵀ Hp u, ∂²p the second
    derivative of the position along the exponential, p(x·Exp(ζ)) = p + Pζ + ½∂²p(ζ, ζ) + …:
    SE(3) (ζ = (ρ, ω)): p + R(ρ + ½ ω×ρ + …), so ∂²p(u, w) = ½R(u_ω×w_ρ + w_ω×u_ρ);
    SE(2) (ζ = (v, ω)): p + R(v + ½ω J v + …), J the rotation by +90°; Rⁿ: 0."""
    from .groups import SE2, SE3, hat3

    n = P.shape[-1]
    out = np.zeros(g.shape[:-1] + (n, n))
    if isinstance(space, SE3):
        r = np.einsum("...ij,...i->...j", P[..., :3], g)  # Rᵀg
        rh = 0.5 * hat3(r)
        out[..., :3, 3:] = rh  # wᵀ Hp u ∋ ½ w_ρᵀ r̂ u_ω
        out[..., 3:, :3] = np.swapaxes(rh, -1, -2)
    elif isinstance(space, SE2):
        r = np.einsum("...ij,...i->...j", P[..., :2], g)
        jr = 0.5 * np.stack([r[..., 1], -r[..., 0]], axis=-1)  # ½ Jᵀ r
        out[..., :2, 2] = jr
        out[..., 2, :2] = jr
    return out


def _orientation_hessian(space, ob, x, f):
    """Whole Hessian of ζ ↦ V(x·Exp(ζ)) of a ForbiddenOrientation V = τ/f, f = |φ|² − ρ²,
    φ = Log(QᵀR): on the rotation coordinates 8τ/f³ φφᵀ − 2τ/f² (I + β(θ) φ̂²), the second
    term from the Hessian of ½|φ|² along the exponential, the symmetric part of
    J_r(φ)⁻¹ = I + ½φ̂ + βφ̂² (β of Pinocchio's Jlog3)."""
    from .groups import _jinv_coeffs, hat3, so3_log

    R = space.rotation(x)
    phi = so3_log(np.einsum("ji,...jk->...ik", ob.Q, R))
    beta = _jinv_coeffs(np.sum(phi * phi, axis=-1))[0]
    W = hat3(phi)
    tau = ob.tau
    H3 = (8 * tau / f**3)[..., None, None] * phi[..., :, None] * phi[..., None, :]
    H3 -= (2 * tau / f**2)[..., None, None] * (np.eye(3) + beta[..., None, None] * (W @ W))
    out = np.zeros(f.shape + (space.dim, space.dim))
    sl = space.rotation_slice
    out[..., sl, sl] = H3
    return out


def _evaluate(problem, mesh, X, V, A, gradient, hessian, tau=GAUSS_TAU, weights=GAUSS_WEIGHTS):
    """:func:`evaluate_curve` with the gradient and the Gauss–Newton matrix optional
    separately (the solver reuses a matrix across iterations): the compiled kernels of
    :mod:`planner.kernels` where they apply, else :func:`_evaluate_reference`."""
    custom = problem.space.transcription
    if custom is not None:
        return custom.evaluate(problem, mesh, X, V, A, gradient, hessian, tau, weights)
    if compiled.supports(problem):
        return compiled.evaluate(problem, mesh, X, V, A, gradient, hessian, tau, weights)
    return _evaluate_reference(problem, mesh, X, V, A, gradient, hessian, tau, weights)


def _evaluate_reference(problem, mesh, X, V, A, gradient, hessian, tau=GAUSS_TAU, weights=GAUSS_WEIGHTS):
    """The numpy reference of :func:`_evaluate` (batched over all quadrature points; any
    group, any obstacle type)."""
    from .obstacles import ForbiddenOrientation, Sphere

    space = problem.space
    metric = space.metric
    n = space.dim
    h = mesh.h
    M_ = h.size
    xih, d1, s1 = chart_end_data(space, X[:-1], X[1:], V[1:], A[1:])
    Bs = mesh.stacked_basis(tau)  # (M, 3Q, 6): rows (d, q)
    Q = tau.size
    data = np.stack([np.zeros_like(xih), V[:-1], A[:-1], xih, d1, s1], axis=1)  # (M, 6, n)
    D = (Bs @ data).reshape(M_, 3, Q, n)
    xi, dxi, ddxi = D[:, 0], D[:, 1], D[:, 2]
    spheres = [ob for ob in problem.obstacles if isinstance(ob, Sphere)]
    others = [(j, ob) for j, ob in enumerate(problem.obstacles) if not isinstance(ob, Sphere)]
    tq = quadrature_times(problem, mesh, tau)  # (M, Q) since T_0
    if problem.obstacles:
        x = space.compose(X[:-1][:, None], space.exp(xi))
    else:
        x = None
    v, a = chart_velocity_acceleration(space, xi, dxi, ddxi)
    Gv = metric.connection_matrix(v)
    w2 = a + (Gv @ v[..., None])[..., 0]
    om = h[:, None] * weights[None, :]  # (M, Q)
    acc = 0.5 * np.einsum("mq,mqi,mqi->", om, w2 @ metric.inertia, w2)
    vel = 0.5 * problem.sigma * np.einsum("mq,mqi,mqi->", om, v @ metric.inertia, v)
    terms = {"acceleration": acc, "velocity": vel}
    want = gradient or hessian
    feasible = True
    dV = HV = None
    HVp = None  # with Newton's matrix: the potentials' PSD Hessians (the Gauss–Newton fallback)
    pot = {}
    kind = hessian if isinstance(hessian, str) else "newton"
    newton = kind == "newton"
    if spheres:
        feas_s, vals, dV, HV, HVp = _sphere_terms(space, x, spheres, om, want, tq, full=newton, with_psd=True)
        feasible &= feas_s
        it = iter(vals)
        for j, ob in enumerate(problem.obstacles):
            if isinstance(ob, Sphere):
                pot[j] = float(next(it))
    for j, ob in others:
        f = ob.level(space, x, tq)
        if np.any(f <= 0):
            feasible = False
            pot[j] = np.inf
            continue
        pot[j] = 0.5 * np.sum(om * ob.tau / f)
        if want:
            dVj = ob.differential(space, x, tq)
            HVpj = ob.gauss_newton_hessian(space, x, tq)
            if newton and isinstance(ob, ForbiddenOrientation):
                HVj = _orientation_hessian(space, ob, x, f)
            else:  # other obstacle types: the PSD part only (the matrix is then not exact)
                HVj = HVpj
            dV = dVj if dV is None else dV + dVj
            HV = HVj if HV is None else HV + HVj
            HVp = HVpj if HVp is None else HVp + HVpj
    pot_total = 0.0
    for j in range(len(problem.obstacles)):
        terms[f"obstacle {j}"] = pot[j]
        if np.isfinite(pot[j]):
            pot_total += pot[j]
    cost = acc + vel + pot_total if feasible else np.inf
    ev = CurveEvaluation(cost, terms, feasible, x, v, w2, chart=(xih, d1, s1))
    if not want or not feasible:
        return ev

    # Linearisation at each quadrature point in the variables u = (η, η', η'') there:
    # δw₂ = A0 u0 + A1 u1 + u2, δv = Γ_v u0 + u1, δx = u0 (variation_matrices), and
    # u_d = Σ_j B[d, j] c_j for the interval's local nodal data c (6 blocks of n).
    Ga = metric.connection_matrix(a)
    A0 = Ga + Gv @ Gv + metric.curvature_matrix_first(v)
    sig = problem.sigma
    # gradient in u at each point: (A0ᵀ, A1ᵀ, I) ω𝕀w₂ + σ (Γ_vᵀ, I, 0) ω𝕀v + (½ω dV, 0, 0)
    gu = np.empty((M_, Q, 3, n))
    ew = om[..., None] * (w2 @ metric.inertia)
    gu[:, :, 0] = (ew[..., None, :] @ A0)[..., 0, :]
    gtv = ew
    if sig > 0:
        evv = (sig * om)[..., None] * (v @ metric.inertia)
        gu[:, :, 1] = 2.0 * (ew[..., None, :] @ Gv)[..., 0, :] + evv
        gu[:, :, 0] += (evv[..., None, :] @ Gv)[..., 0, :]
    else:
        gu[:, :, 1] = 2.0 * (ew[..., None, :] @ Gv)[..., 0, :]
    gu[:, :, 2] = gtv
    if dV is not None:
        gu[:, :, 0] += (0.5 * om)[..., None] * dV
    grad = (mesh.gradient_basis(tau) @ gu.reshape(M_, 3 * Q, n)).reshape(M_, 6 * n)
    ev.gradient = grad
    if newton:
        # (symmetric=False: the whole second variation, for the tests)
        ev.matrix_builder = lambda symmetric=True: _newton_reference(problem, mesh, v, a, w2, Gv, A0, om, dV, HV,
                                                                     tau, symmetric)
        ev.matrix_kind = "newton"
    else:
        ev.matrix_builder = lambda: _hessian_reference(problem, mesh, A0, Gv, HV, om, tau, weights)
    if hessian:
        ev.hessian = ev.matrix_builder()
        if newton:  # the fallback: Gauss–Newton's from this evaluation's point data
            ev.gauss_newton = lambda: _hessian_reference(problem, mesh, A0, Gv, HVp, om, tau, weights)
    return ev


_CHUNK = 32  # intervals per block of the Gauss–Newton matrix (bounded temporaries)


def newton_point_matrices(metric, sigma, v, a, w2, Gv, A0, om, dV, HV, symmetric=True):
    """The second variation of J at the quadrature points: K (..., 3n, 3n) with rows the
    test field's (φ, φ', φ'') and columns the variation's (u, u', u'') at the point, such
    that the directional derivative of the Galerkin gradient's density

        r(φ) = ω (⟨𝕀w₂, φ'' + 2Γ_v φ' + A0 φ⟩ + σ⟨𝕀v, φ' + Γ_v φ⟩ + ½ dV·φ)

    when the curve moves as x → x·Exp(εu(t)) is φᵀ K u. The body quantities move as
    δv = u' + [v, u], δv' = u'' + [v', u] + [v, u'] (plain derivatives, as in the
    solver's retraction), so δw₂ = δv' + (2Γ_v − ad_v) δv, and A0, Γ_v move with v, v'
    (the ⟨𝕀w₂, δ²w₂⟩ and σ⟨𝕀v, δ²v⟩ terms); the potentials give ½ω(Hess V + ½ dV∘ad)
    with Hess V the (symmetric) second derivative along the exponential (``HV``, see
    :func:`_sphere_terms`).

    K = D²J + ½ dJ[[u, φ]]: the second derivative along the exponential chart of the curve
    (symmetric) plus the first variation in the direction of the bracket of the two
    fields (antisymmetric; it vanishes where the Euler–Lagrange residual does pointwise,
    and on Rⁿ). ``symmetric``: return the symmetric part D²J only (what the solver
    factors: at a critical point of the Galerkin system the antisymmetric part is the
    residual tested against [u, φ], of the order of the discretisation error).

    Args: v, a = v', w2, Gv = Γ_v, A0 (..., n[, n]) at the points, om (...) the weights,
        dV, HV (..., n[, n]) the potentials' summed body differential and Hessian (or None).
    """
    n = v.shape[-1]
    shp = v.shape[:-1]
    eye = np.broadcast_to(np.eye(n), shp + (n, n))
    zero = np.zeros(shp + (n, n))
    ad_v = metric.ad_matrix(v)
    Dv = np.concatenate([ad_v, eye, zero], axis=-1)  # δv = Dv u
    Da = np.concatenate([metric.ad_matrix(a), ad_v, eye], axis=-1)  # δv' = Da u
    Dw = Da + (2 * Gv - ad_v) @ Dv  # δw₂
    Iw = om[..., None, None] * metric.inertia
    Lmat = np.concatenate([A0, 2 * Gv, eye], axis=-1)  # φ ↦ δw₂[φ] (covariant)
    K = np.swapaxes(Lmat, -1, -2) @ Iw @ Dw
    e = om[..., None] * (w2 @ metric.inertia)  # ω𝕀w₂
    ev = (sigma * om)[..., None] * (v @ metric.inertia)  # σω𝕀v
    G = metric.gamma  # G[i, j, k]: (∇_{e_i} e_j)_k

    def C(y):  # C_y[i, j] = Σ_k Γ[i, j, k] y_k: yᵀ Γ_z w = zᵀ C_y w
        return np.einsum("ijk,...k->...ij", G, y)

    Rt = metric.curvature_tensor  # R(e_i, e_j) e_l = Σ_k Rt[i, j, l, k] e_k
    Ce = C(e)
    GvTe = (np.swapaxes(Gv, -1, -2) @ e[..., None])[..., 0]
    Fv0 = Ce @ Gv + C(GvTe) + C(ev)
    Fv0 = Fv0 + np.einsum("ijlk,...l,...k->...ji", Rt, v, e) + np.einsum("ijlk,...j,...k->...li", Rt, v, e)
    Fv = np.concatenate([Fv0, 2 * Ce, zero], axis=-1)  # δ(A0, Γ_v) terms: δvᵀ Fv φ
    Fa = np.concatenate([Ce, zero, zero], axis=-1)  # δvᵀ' Fa φ (Γ_{δv'})
    K += np.swapaxes(Fv, -1, -2) @ Dv + np.swapaxes(Fa, -1, -2) @ Da
    if sigma > 0:
        Gs = np.concatenate([Gv, eye, zero], axis=-1)  # φ ↦ φ' + Γ_v φ
        K += np.swapaxes(Gs, -1, -2) @ (sigma * Iw) @ Dv
    if HV is not None:
        K[..., :n, :n] += 0.5 * om[..., None, None] * HV
        if not symmetric:  # ½ dV·[u, φ]: Cb[j, i] = Σ_k c[i, j, k] dV_k
            K[..., :n, :n] += 0.25 * om[..., None, None] * np.einsum("ijk,...k->...ji", metric.structure, dV)
    if symmetric:
        K = 0.5 * (K + np.swapaxes(K, -1, -2))
    return K


def _newton_reference(problem, mesh, v, a, w2, Gv, A0, om, dV, HV, tau, symmetric=True):
    """Newton matrix per interval (M, 6n, 6n): Σ_q Bᵀ K_q B with K_q of
    :func:`newton_point_matrices` and B the Hermite basis at the point."""
    n = problem.space.dim
    M_, Q = om.shape
    K = newton_point_matrices(problem.space.metric, problem.sigma, v, a, w2, Gv, A0, om, dV, HV, symmetric)
    Bq = mesh.quadrature_basis(tau)  # [m, q, j, d]
    H = np.einsum("mqjd,mqdbec,mqke->mjbkc", Bq, K.reshape(M_, Q, 3, n, 3, n), Bq, optimize=True)
    return np.ascontiguousarray(H.reshape(M_, 6 * n, 6 * n))


def _hessian_reference(problem, mesh, A0, Gv, HV, om, tau, weights):
    """Gauss–Newton matrix per interval from the linearisation of :func:`_evaluate_reference`,
    built in blocks of intervals so that the temporaries stay small (cache-sized)."""
    n = problem.space.dim
    M_ = om.shape[0]
    out = np.empty((M_, 6 * n, 6 * n))
    Bq = mesh.quadrature_basis(tau)
    BB = mesh.b0_outer(tau, weights) if HV is not None else None
    for s0 in range(0, M_, _CHUNK):
        sl = slice(s0, min(s0 + _CHUNK, M_))
        _hessian_block(problem, A0[sl], Gv[sl], None if HV is None else HV[sl], om[sl],
                       Bq[sl], None if BB is None else BB[sl], out[sl])
    return out


def _hessian_block(problem, A0, Gv, HV, om, Bq, BB, out):
    """Write the Gauss–Newton matrices of a block of intervals into ``out`` (M, 6n, 6n)."""
    metric = problem.space.metric
    n = problem.space.dim
    M_, Q = om.shape
    sig = problem.sigma
    sq = np.sqrt(om)[..., None, None]
    Ct = metric.chol.T  # 𝕀 = C Cᵀ, ‖u‖² = |Cᵀ u|²
    rows = 2 * n if sig > 0 else n
    # weighted residual Jacobian in u, stored [m, q, r, b, d] (d innermost, the
    # derivative order contracted with the basis below)
    S = np.zeros((M_, Q, rows, n, 3))
    S[:, :, :n, :, 0] = Ct @ A0
    S[:, :, :n, :, 1] = Ct @ (2 * Gv)
    S[:, :, :n, :, 2] = Ct
    if sig > 0:
        ss = np.sqrt(sig)
        S[:, :, n:, :, 0] = ss * (Ct @ Gv)
        S[:, :, n:, :, 1] = ss * Ct
    S *= sq[..., None]
    return gauss_newton_blocks(S, Bq, HV, BB, out)


def gauss_newton_blocks(S: np.ndarray, Bq: np.ndarray, HV, BB, out: np.ndarray) -> np.ndarray:
    """Per-interval Gauss–Newton matrices WᵀW (+ the potentials' PSD Hessians) from the
    weighted residual Jacobians at the quadrature points.

    Args:
        S: (M, Q, rows, n, 3): √ω ∂r/∂u_d at each point, u = (η, η', η'') there.
        Bq: (M, Q, 6, 3) Hermite basis (:meth:`Mesh.quadrature_basis`).
        HV: (M, Q, n, n) PSD Hessian of Σ V at the points (body / tangent coordinates), or None.
        BB: (M, 36, Q) ½ω B0_j B0_k (:meth:`Mesh.b0_outer`), with HV.
        out: (M, 6n, 6n), written.
    """
    M_, Q, rows, n, _ = S.shape
    # Jacobian of the weighted residuals w.r.t. c: W[m, q, r, b, j] = Σ_d S[r, b, d] B[d, j]
    # (Bq[m, q, j, d] = B[d, m, q, j]); rows (q, r), columns (b, j)
    Wj = (S.reshape(M_, Q, rows * n, 3) @ np.swapaxes(Bq, -1, -2)).reshape(M_, Q * rows, n * 6)
    hess = np.swapaxes(Wj, 1, 2) @ Wj  # [(b, j), (c, k)]
    o = out.reshape(M_, 6, n, 6, n)
    o[...] = hess.reshape(M_, n, 6, n, 6).transpose(0, 2, 1, 4, 3)  # to [(j, b), (k, c)]
    if HV is not None:
        hp = (BB @ HV.reshape(M_, Q, n * n)).reshape(M_, 6, 6, n, n)
        o += hp.transpose(0, 1, 3, 2, 4)
    return out


def fine_clearance(
    problem: Problem, mesh: Mesh, X, V, A, samples_per_interval: int = 8, chart=None
) -> np.ndarray:
    """Minimum signed clearance to each obstacle on a grid finer than the knots.

    ``chart``: the far-end chart data of (X, V, A) if already known
    (:attr:`CurveEvaluation.chart`), else computed here."""
    if not problem.obstacles:
        return np.zeros(0)
    tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
    space = problem.space
    if space.transcription is not None:
        return space.transcription.clearance(problem, mesh, X, V, A, samples_per_interval, chart)
    if chart is None:
        chart = chart_end_data(space, X[:-1], X[1:], V[1:], A[1:])
    if compiled.supports(problem):
        return compiled.clearance(problem, mesh, X, V, A, samples_per_interval, chart)
    xih, d1, s1 = chart
    B0 = mesh.basis(tau, order=0)[0]  # (M, Q, 6), cached
    zero = np.zeros_like(xih)
    data = np.stack([zero, V[:-1], A[:-1], xih, d1, s1], axis=-2)
    xi = B0 @ data
    x = space.compose(X[:-1][:, None], space.exp(xi))
    t = quadrature_times(problem, mesh, tau)
    return np.array([np.min(ob.clearance(space, x, t)) for ob in problem.obstacles])


def quadrature_times(problem: Problem, mesh: Mesh, tau: np.ndarray) -> np.ndarray:
    """Times t_k + τ h_k − T_0 [s] of local points τ on every interval, (M, len(τ)): the
    time argument of the obstacles."""
    return (mesh.knots[:-1, None] - problem.times[0]) + mesh.h[:, None] * np.asarray(tau)[None, :]


def nodal_from_points(space, knots: np.ndarray, X: np.ndarray):
    """Body velocity and its derivative at knots from the points alone (finite
    differences in exponential coordinates, second order on non-uniform knots)."""
    V = np.zeros((X.shape[0], space.dim))
    A = np.zeros_like(V)
    hm = knots[1:-1] - knots[:-2]
    hp = knots[2:] - knots[1:-1]
    dm = space.difference(X[1:-1], X[:-2])  # ≈ −hm v + hm²/2 a
    dp = space.difference(X[1:-1], X[2:])  # ≈ hp v + hp²/2 a
    V[1:-1] = (dp * (hm**2)[:, None] - dm * (hp**2)[:, None]) / (hm * hp * (hm + hp))[:, None]
    A[1:-1] = 2 * (dp * hm[:, None] + dm * hp[:, None]) / (hm * hp * (hm + hp))[:, None]
    return V, A
