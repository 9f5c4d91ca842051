"""The unicycle (knife edge) on SE(2): sub-Riemannian dynamic interpolation (Problem 3).

Space. :class:`Unicycle` is :class:`~planner.groups.SE2` (points (x, y, θ), θ unwrapped;
body velocities (vx, vy, ω); metric 𝕀 = diag(m, m, J)) whose velocities are restricted to
the distribution vy = 0: the one-form is ω_c = e^y (the body lateral velocity), so
⟨Y, v⟩ = vy with Y = 𝕀⁻¹e^y = (0, 1/m, 0).

Necessary conditions (Theorem 4.1 / Corollary 4.4, derived here from the first variation).
For variations x → x·Exp(εη), δv = η' + [v, η]. Stationarity of ∫ (L + λ vy) dt with
δJ = ∫ ⟨E, η⟩ dt, E = D⁴x + R(D²x, v)v − σ D²x + ½ Σ grad V_r, gives

    E = λ' Y + λ S(v),   S(v) = −𝕀⁻¹ ad_vᵀ e^y,   ⟨S(u), z⟩ = −e^y([u, z]) = dω_c(u, z),

(dω_c(u, z) = −ω_c([u, z]) for left-invariant fields; the paper's 𝔖 has the opposite sign,
i.e. its λ is −λ here). On SE(2), [v, z]_y = ω_v z_x − ω_z v_x, so with v = (u, 0, ω)

    Y = (0, 1/m, 0),     S(v) = (−ω/m, 0, u/J),

and E = (−λω/m, λ'/m, λu/J) in body coordinates (x, y, θ). The metric diag(m, m, J) is the
flat metric m|ṗ|² + Jθ̇² of R² × S¹ (∇_a b = (−ω_a b_y, ω_a b_x, 0), R = 0), so in the world
frame E = (p'''' − σp'' + ∇_pV/(2m), θ'''' − σθ''), whose body components are

    E_x = u''' − 3u'ω² − 3uωω' − σu' + e·∇V/(2m)          = −λω/m
    E_y = 3u''ω + 3u'ω' + uω'' − uω³ − σuω + e⊥·∇V/(2m)   =  λ'/m
    E_θ = ω''' − σω'                                      =  λu/J

(e = (cos θ, sin θ), e⊥ = (−sin θ, cos θ), ∇V = Σ_r ∇_p V_r). Against the paper's
printed system (with λ_paper = −λ): the equation for a''' = ω''' and the first component
of b''' agree; in the second component of b''' (which, as b₂ ≡ 0, is the equation for λ',
not an ODE for b₂) the λ'-term has the wrong sign relative to the λa-term, and the force
of V₂ is printed with Rᵀr instead of Rᵀ(r − p). :func:`body_residual` computes E from the
general formulas of :mod:`planner.metric`; the tests check it against the world-frame
expressions above and check the multiplier terms against finite differences of
δ∫λ vy dt.

Direct method (:func:`solve_unicycle_direct`). Unknowns are the forward speed u(t) and the
yaw rate ω(t), each a C¹ piecewise quintic Hermite polynomial (nodal value, first and
second derivative; the second derivative is doubled at interior waypoints, where D³x of a
minimiser may jump). Then θ = θ0 + ∫ω is an exact polynomial and p = p0 + ∫u e(θ) is
computed by 8-point Gauss quadrature per knot interval (and on [t_k, t] for evaluation), so
the velocity of the returned curve is (u, 0, ω) at every t: the knife-edge constraint holds
identically, not only at knots. v' = (u', 0, ω') is continuous, hence so is the covariant
acceleration (u', ωu, ω'). The cost is integrated by the same Gauss rule; waypoints are
equality constraints (3 per waypoint) handled by SQP: Newton–KKT steps with the exact
Hessian of the Lagrangian (including the curvature of z ↦ p(z) weighted by the waypoint
multipliers and the potentials' forces) whenever it is positive definite on the
constraints' null space, else the Gauss–Newton Hessian; an ℓ1 merit function; a line
search that rejects any step putting a quadrature point inside a disk. End velocities are
fixed in the nodal data. Below dt = 0.04 s the solve is two-level (coarse solve, then a
few Newton steps on the fine mesh).

Banded formulation (the default, :func:`solve_unicycle_direct`): the same discrete
problem with the knot poses x_k = (x, y, θ) as extra unknowns and one defect constraint per
knot interval, x_{k+1} = x_k ∘ ∫(u, 0, ω) (θ exact, p by the same Gauss rule in the
interval's local frame); every cost term and constraint couples two neighbouring knots, so
the KKT matrix (multipliers interleaved between the knots) is banded and is solved by
LAPACK's banded LU: time linear in the knots (paper example: 0.2 s at dt = 0.01, 1.4 s at
dt = 0.001; the dense reference :func:`solve_unicycle_direct_dense` takes 4 s at dt = 0.01,
its Hessian being dense because p and θ are running integrals from t = 0). On [t_k, t] the
returned curve integrates from the knot pose x_k, so vy ≡ 0 still holds at every t; the
defects are at round-off (~1e-15).

Why velocities as unknowns rather than knot poses plus multipliers: the constraint then
holds identically in t on the returned curve (not only at knots or quadrature points), and
the trajectory's derivatives are exact derivatives of one C² curve.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import sparse

from .discretisation import Mesh
from .errors import ProblemError, SolverDiagnostics, SolverError
from .groups import SE2, _as_float_array
from .interpolation import hermite_basis
from .obstacles import Sphere
from .problem import Problem

GAUSS_NODES = 8
_GX, _GW = np.polynomial.legendre.leggauss(GAUSS_NODES)
GTAU = 0.5 * (_GX + 1.0)
GW = 0.5 * _GW

#: knot spacing of the coarse level of the direct method's two-level solve [s]
COARSE_DT = 0.04

#: velocity tolerance below which a boundary vy is taken as 0 (and set to exactly 0)
VY_TOL = 1e-12


class Unicycle(SE2):
    """The unicycle / knife edge: SE(2) with metric diag(m, m, J) and the nonholonomic
    constraint vy = 0 on the body velocity (vx, vy, ω).

    Points are (x [m], y [m], θ [rad]) with θ unwrapped; velocities (vx [m/s], vy = 0,
    ω [rad/s]). ``planner.solve`` dispatches to :meth:`solve_methods` (``"direct"`` and
    ``"shooting"``).

    Args:
        mass: m [kg] > 0.
        inertia: J [kg m²] > 0, about the vertical axis.
    """

    name = "Unicycle"
    #: the constrained body-velocity component (the one-form e^y)
    constraint_index = 1
    methods = ("direct", "shooting")

    def parse_velocity(self, v, name):
        arr = super().parse_velocity(v, name)
        vy = arr[1]
        if abs(vy) > VY_TOL * (1.0 + np.max(np.abs(arr))):
            raise ProblemError(
                f"{name}: lateral velocity vy = {vy:g} violates the knife-edge constraint vy = 0 "
                f"(a unicycle velocity is (vx, 0, omega))"
            )
        arr = arr.copy()
        arr[1] = 0.0
        return arr

    # ---- constraint geometry (body coordinates) ------------------------------------------
    def constraint_covector(self) -> np.ndarray:
        """e^y: the constraint is e^y · v = vy = 0."""
        return np.array([0.0, 1.0, 0.0])

    def constraint_field(self) -> np.ndarray:
        """Y = 𝕀⁻¹ e^y, with ⟨Y, v⟩ = vy."""
        return self.metric.sharp(self.constraint_covector())

    def constraint_tensor(self, v: np.ndarray) -> np.ndarray:
        """S(v) = −𝕀⁻¹ ad_vᵀ e^y (so ⟨S(v), z⟩ = −e^y([v, z]) = dω(v, z)), batched."""
        ad = self.metric.ad_matrix(np.asarray(v, float))
        cov = -np.einsum("...ji,j->...i", ad, self.constraint_covector())
        return self.metric.sharp(cov)

    def solve_methods(self, problem: Problem, method: str = "direct", dt: float = 0.01, **options):
        """``planner.solve`` hook: the unicycle's own solvers."""
        if method == "direct":
            return solve_unicycle_direct(problem, dt=dt, **options)
        if method == "shooting":
            from .unicycle_shooting import solve_unicycle_shooting

            return solve_unicycle_shooting(problem, dt=dt, **options)
        raise ProblemError(
            f"method: {method!r} is not available for the Unicycle (knife-edge constraint); "
            f"valid methods: {', '.join(self.methods)}"
        )

    def __repr__(self):
        return f"Unicycle(mass={self.mass}, inertia={self.inertia_scalar})"


def check_unicycle_problem(problem: Problem) -> None:
    """Raise ProblemError unless ``problem`` is a Unicycle problem with disk obstacles."""
    if not isinstance(problem, Problem):
        raise ProblemError(f"problem: expected a planner.Problem, got {type(problem).__name__}")
    if not isinstance(problem.space, Unicycle):
        raise ProblemError(f"problem.space: expected a planner.Unicycle, got {problem.space!r}")
    for j, ob in enumerate(problem.obstacles):
        if not isinstance(ob, Sphere):
            raise ProblemError(f"obstacles[{j}]: the unicycle solvers support Sphere (disk) obstacles only, got {ob!r}")
    for label, v in (("v0", problem.v0), ("vT", problem.vT)):
        if v[1] != 0.0:  # problems built with another space then re-tagged
            raise ProblemError(f"{label}: lateral velocity vy = {v[1]:g} violates the knife-edge constraint vy = 0")


# ======================================================================================
# E, the Riemannian residual, from the general formulas (body coordinates)
# ======================================================================================
def potential_gradient_world(problem: Problem, p: np.ndarray) -> np.ndarray:
    """Σ_r ∇_p V_r at positions p (..., 2): V = τ/(|p − c|² − ρ²)."""
    g = np.zeros(np.shape(p))
    for ob in problem.obstacles:
        d = p - ob.center
        f = np.sum(d * d, axis=-1) - ob.radius**2
        g = g - (2 * ob.tau / f**2)[..., None] * d
    return g


def _rot2(th):
    c, s = np.cos(th), np.sin(th)
    return c, s


def body_potential_gradient(problem: Problem, p: np.ndarray, th: np.ndarray) -> np.ndarray:
    """grad V = 𝕀⁻¹ dV in body coordinates, (..., 3)."""
    gw = potential_gradient_world(problem, p)
    c, s = _rot2(th)
    dv = np.stack([c * gw[..., 0] + s * gw[..., 1], -s * gw[..., 0] + c * gw[..., 1], np.zeros_like(th)], -1)
    return problem.space.metric.sharp(dv)


def covariant_derivatives(metric, v, v1, v2, v3):
    """(D²x, D³x, D⁴x) in body coordinates from v and its t-derivatives v', v'', v'''
    (nested W ↦ W' + ∇_v W, product rule on the bilinear connection), batched."""
    con = metric.connection
    w2 = v1 + con(v, v)
    w2d = v2 + con(v1, v) + con(v, v1)
    w3 = w2d + con(v, w2)
    w2dd = v3 + con(v2, v) + 2 * con(v1, v1) + con(v, v2)
    w3d = w2dd + con(v1, w2) + con(v, w2d)
    w4 = w3d + con(v, w3)
    return w2, w3, w4


def body_residual(problem: Problem, p, th, v, v1, v2, v3) -> np.ndarray:
    """E = D⁴x + R(D²x, v)v − σ D²x + ½ Σ grad V_r, body coordinates, batched."""
    metric = problem.space.metric
    w2, _, w4 = covariant_derivatives(metric, v, v1, v2, v3)
    E = w4 - problem.sigma * w2
    if np.any(metric.curvature_tensor):  # SE(2) with diag(m, m, J) is flat: R = 0
        E = E + metric.curvature(w2, v, v)
    if problem.obstacles:
        E = E + 0.5 * body_potential_gradient(problem, p, th)
    return E


def multiplier_least_squares(space: Unicycle, E: np.ndarray, v: np.ndarray) -> np.ndarray:
    """λ minimising ‖E_⊥ − λ S(v)‖ (metric norm) over the components of E normal to Y:
    λ = ⟨E, S(v)⟩/⟨S(v), S(v)⟩ (S(v) ⟂ Y). NaN where S(v) = 0 (u = ω = 0)."""
    S = space.constraint_tensor(v)
    num = space.metric.inner(E, S)
    den = space.metric.inner(S, S)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


# ======================================================================================
# Direct method
# ======================================================================================
@lru_cache(maxsize=None)
def _monomial_coeffs() -> np.ndarray:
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


def integrated_basis(tau, h) -> np.ndarray:
    """∫_0^{τh} B0 dt for the quintic Hermite basis (data as t-derivatives), (..., 6)."""
    tau, h = np.broadcast_arrays(np.asarray(tau, float), np.asarray(h, float))
    C = _monomial_coeffs()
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


class UnicycleDiscretisation:
    """Index maps and linear operators of the piecewise quintic Hermite (u, ω)."""

    def __init__(self, problem: Problem, mesh: Mesh):
        self.problem = problem
        self.mesh = mesh
        M = mesh.num_intervals
        K = M + 1
        self.M = M
        # slots: knot k -> u, u', u''(left limit), ω, ω', ω''(left limit); then extra
        # right-limit second derivatives at interior waypoints
        base = 6 * np.arange(K)
        iu, iu1, iu2 = base, base + 1, base + 2
        ir, ir1, ir2 = base + 3, base + 4, base + 5
        iu2r, ir2r = iu2.copy(), ir2.copy()
        nz = 6 * K
        for k in mesh.waypoint_knots[1:-1]:
            iu2r[k] = nz
            ir2r[k] = nz + 1
            nz += 2
        self.nz = nz
        ks = np.arange(M)
        self.idx_u = np.stack([iu[ks], iu1[ks], iu2r[ks], iu[ks + 1], iu1[ks + 1], iu2[ks + 1]], -1)
        self.idx_r = np.stack([ir[ks], ir1[ks], ir2r[ks], ir[ks + 1], ir1[ks + 1], ir2[ks + 1]], -1)
        self.slots = dict(u=iu, u1=iu1, u2=iu2, r=ir, r1=ir1, r2=ir2, u2r=iu2r, r2r=ir2r)
        free = np.ones(nz, dtype=bool)
        free[[iu[0], ir[0], iu[-1], ir[-1]]] = False
        self.free = free
        h = mesh.h
        B = hermite_basis(GTAU[None, :], h[:, None], order=1)  # (2, M, G, 6)
        self.B0, self.B1 = B[0], B[1]
        self.IB = integrated_basis(GTAU[None, :], h[:, None])  # (M, G, 6)
        self.IB1 = integrated_basis(np.ones(1)[None, :], h[:, None])[:, 0]  # (M, 6)
        self.A = _gauss_integration_matrix()
        self.wq = h[:, None] * GW[None, :]  # (M, G)
        # dense linear operators on the full z
        G = GAUSS_NODES

        def scatter(Bm, idx):
            out = np.zeros((M, G, nz))
            for j in range(6):
                out[np.arange(M)[:, None], np.arange(G)[None, :], idx[:, j][:, None]] += Bm[..., j]
            return out

        self.U = scatter(self.B0, self.idx_u)
        self.U1 = scatter(self.B1, self.idx_u)
        self.R = scatter(self.B0, self.idx_r)
        self.R1 = scatter(self.B1, self.idx_r)
        inc = np.zeros((M, nz))
        for j in range(6):
            inc[np.arange(M), self.idx_r[:, j]] += self.IB1[:, j]
        self.ThK = np.concatenate([np.zeros((1, nz)), np.cumsum(inc, axis=0)], axis=0)  # (K, nz)
        self.Th = self.ThK[:-1, None, :] + scatter(self.IB, self.idx_r)
        Q = M * G
        self.sparse = {
            k: sparse.csr_matrix(getattr(self, k).reshape(Q, nz)[:, self.free]) for k in ("U", "U1", "R", "R1")
        }

    # ---- the position integral and its adjoint ---------------------------------------------
    def pmul(self, X: np.ndarray):
        """Nodes and knots of ∫ X: X (M, G, ...) -> (nodes (M, G, ...), knots (M+1, ...))."""
        h = self.mesh.h.reshape((-1,) + (1,) * (X.ndim - 2))
        full = h * np.einsum("g,mg...->m...", GW, X)
        cum = np.concatenate([np.zeros((1,) + full.shape[1:]), np.cumsum(full, axis=0)], axis=0)
        loc = h[:, None] * np.einsum("ag,mg...->ma...", self.A, X)
        return cum[:-1, None] + loc, cum

    def ptmul(self, bn: np.ndarray, bk: np.ndarray) -> np.ndarray:
        """Adjoint of :meth:`pmul`."""
        h = self.mesh.h.reshape((-1,) + (1,) * (bn.ndim - 2))
        loc = h[:, None] * np.einsum("ag,ma...->mg...", self.A, bn)
        per = np.sum(bn, axis=1)  # (M, ...)
        # s[m] = Σ_{m' > m} per[m'] + Σ_{k > m} bk[k]
        tail_n = np.cumsum(per[::-1], axis=0)[::-1]
        tail_n = np.concatenate([tail_n[1:], np.zeros((1,) + per.shape[1:])], axis=0)
        tail_k = np.cumsum(bk[::-1], axis=0)[::-1][1:]
        s = tail_n + tail_k
        return loc + h[:, None] * GW[None, :].reshape((1, -1) + (1,) * (bn.ndim - 2)) * s[:, None]


@dataclass
class _Eval:
    cost: float
    terms: dict
    feasible: bool
    cons: np.ndarray
    grad: np.ndarray | None = None
    jac: np.ndarray | None = None
    hess_exact: np.ndarray | None = None
    hess_diag: np.ndarray | None = None
    gn: object = None  # callable: the Gauss–Newton Hessian (computed on demand)


def _evaluate(disc: UnicycleDiscretisation, z, targets, derivatives=False, mu=None) -> _Eval:
    """Cost, waypoint constraints and (optionally) gradient, Gauss–Newton Hessian, the
    Hessian of the Lagrangian J + μᵀc (in ``ev.hess_exact``) and the constraint Jacobian."""
    problem = disc.problem
    sp = problem.space
    m, J, sig = sp.mass, sp.inertia_scalar, problem.sigma
    wq = disc.wq
    u = disc.U @ z
    u1 = disc.U1 @ z
    r = disc.R @ z
    r1 = disc.R1 @ z
    th0, p0 = problem.waypoints[0, 2], problem.waypoints[0, :2]
    th = th0 + disc.Th @ z
    thK = th0 + disc.ThK @ z
    c, s = np.cos(th), np.sin(th)
    X = np.stack([u * c, u * s], -1)
    pn, pk = disc.pmul(X)
    pn = pn + p0
    pk = pk + p0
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
    wk = disc.mesh.waypoint_knots[1:]
    cons = np.concatenate([thK[wk] - targets[1:, 2], (pk[wk] - targets[1:, :2]).reshape(-1)])
    ev = _Eval(cost, terms, feasible, cons)
    if not derivatives or not feasible:
        return ev
    fr = disc.free
    nf = int(fr.sum())
    Q = wq.size
    U, U1, R, R1 = (disc.sparse[k] for k in ("U", "U1", "R", "R1"))
    Th = disc.Th[..., fr].reshape(Q, nf)
    uq, rq, wf = u.reshape(-1), r.reshape(-1), wq.reshape(-1)
    diag = lambda x: sparse.diags(x.reshape(-1))  # noqa: E731
    sw = np.sqrt(wf)
    Jr = sparse.vstack(
        [diag(np.sqrt(m) * sw) @ U1, diag(np.sqrt(m) * sw) @ (diag(rq) @ U + diag(uq) @ R), diag(np.sqrt(J) * sw) @ R1]
        + ([diag(np.sqrt(sig * m) * sw) @ U, diag(np.sqrt(sig * J) * sw) @ R] if sig > 0 else [])
    ).tocsr()
    rr = np.concatenate(
        [np.sqrt(m) * sw * u1.reshape(-1), np.sqrt(m) * sw * rq * uq, np.sqrt(J) * sw * r1.reshape(-1)]
        + ([np.sqrt(sig * m) * sw * uq, np.sqrt(sig * J) * sw * rq] if sig > 0 else [])
    )
    grad = Jr.T @ rr
    H_loc = (Jr.T @ Jr).toarray()
    cf, sf = c.reshape(-1), s.reshape(-1)
    # dX/dz (dense through θ)
    dXx = (U.multiply(cf[:, None])).toarray() - (uq * sf)[:, None] * Th
    dXy = (U.multiply(sf[:, None])).toarray() + (uq * cf)[:, None] * Th
    M_, G_ = wq.shape
    dpx, dpkx = disc.pmul(dXx.reshape(M_, G_, nf))
    dpy, dpky = disc.pmul(dXy.reshape(M_, G_, nf))
    dpx, dpy = dpx.reshape(Q, nf), dpy.reshape(Q, nf)
    a = np.zeros(pn.shape)
    # potentials: Σ_r ½wτ/f; ∂²/∂p² = Σ ½w(2τ/f³ ∇f∇fᵀ − τ/f² ∇²f), ∇f = 2d, ∇²f = 2I
    Axx, Axy, Ayy, Nn = (np.zeros(Q) for _ in range(4))
    if problem.obstacles:
        for ob, (d, f) in zip(problem.obstacles, fs):
            a += (0.5 * wq * (-ob.tau / f**2))[..., None] * 2 * d
            dd, ff = d.reshape(-1, 2), f.reshape(-1)
            wgt = 4 * wf * ob.tau / ff**3
            Axx += wgt * dd[:, 0] ** 2
            Axy += wgt * dd[:, 0] * dd[:, 1]
            Ayy += wgt * dd[:, 1] ** 2
            Nn += wf * ob.tau / ff**2
        bz = disc.ptmul(a, np.zeros((disc.M + 1, 2))).reshape(Q, 2)
        grad = grad + dXx.T @ bz[:, 0] + dXy.T @ bz[:, 1]
        Pxy = dpx.T @ (Axy[:, None] * dpy)
    jc = np.concatenate(
        [disc.ThK[wk][:, fr], np.stack([dpkx[wk], dpky[wk]], axis=1).reshape(-1, nf)], axis=0
    )
    ev.grad, ev.jac = grad, jc
    ev.hess_diag = np.diag(H_loc) + Axx @ dpx**2 + 2 * Axy @ (dpx * dpy) + Ayy @ dpy**2

    def gauss_newton():
        if not problem.obstacles:
            return H_loc
        return H_loc + dpx.T @ (Axx[:, None] * dpx) + Pxy + Pxy.T + dpy.T @ (Ayy[:, None] * dpy)

    ev.gn = gauss_newton
    if mu is None:
        return ev
    # Hessian of the Lagrangian J + μᵀc: curvature of ωu, of the potentials, of z -> p
    Nw = wk.size
    bk = np.zeros((disc.M + 1, 2))
    bk[wk] = np.asarray(mu)[Nw:].reshape(Nw, 2)
    b = disc.ptmul(a, bk).reshape(Q, 2)
    beta = -b[:, 0] * sf + b[:, 1] * cf
    gamma = uq * (b[:, 0] * cf + b[:, 1] * sf)
    UtB = U.T @ (beta[:, None] * Th)
    cu = (U.T @ diag(m * wf * rq * uq) @ R).toarray()
    H = H_loc + UtB + UtB.T - Th.T @ (gamma[:, None] * Th) + cu + cu.T
    if problem.obstacles:
        H += dpx.T @ ((Axx - Nn)[:, None] * dpx) + Pxy + Pxy.T + dpy.T @ ((Ayy - Nn)[:, None] * dpy)
    ev.hess_exact = H
    return ev


def unicycle_targets(problem: Problem, theta_path=None) -> np.ndarray:
    """Waypoints with unwrapped headings: each segment turns the short way (default)."""
    W = problem.waypoints.copy()
    th = W[:, 2].copy()
    for i in range(1, th.size):
        th[i] = th[i - 1] + wrap(W[i, 2] - th[i - 1])
    W[:, 2] = th
    return W


def _planar_guess(problem: Problem, disc: UnicycleDiscretisation, targets, speed_scale=1.0):
    """Nodal data of a C² planar curve through the waypoints, tangent to the headings:
    per segment a quintic with p' = s_i e(θ_i) at the ends (s_i from the chords), p'' from
    the end velocities at T_0, T_N and 0 in between."""
    mesh = disc.mesh
    T = problem.times
    P = targets[:, :2]
    th = targets[:, 2]
    N = problem.num_segments
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.diff(T)
    s = np.empty(N + 1)
    s[0], s[-1] = problem.v0[0], problem.vT[0]
    for i in range(1, N):
        s[i] = speed_scale * 0.5 * (chord[i - 1] + chord[i])
    # reversing ends (u < 0) keep their sign; a zero end speed gets a small forward speed
    e = np.stack([np.cos(th), np.sin(th)], -1)
    en = np.stack([-np.sin(th), np.cos(th)], -1)
    acc = np.zeros((N + 1, 2))
    acc[0] = problem.v0[0] * problem.v0[2] * en[0]
    acc[-1] = problem.vT[0] * problem.vT[2] * en[-1]
    z = np.zeros(disc.nz)
    sl = disc.slots
    for i in range(N):
        k0, k1 = mesh.waypoint_knots[i], mesh.waypoint_knots[i + 1]
        hseg = T[i + 1] - T[i]
        s0 = s[i] if abs(s[i]) > 1e-9 else 1e-3 * chord[i]
        s1 = s[i + 1] if abs(s[i + 1]) > 1e-9 else 1e-3 * chord[i]
        ks = np.arange(k0, k1 + 1)
        tau = (mesh.knots[ks] - T[i]) / hseg
        Bq = hermite_basis(tau, np.full(tau.shape, hseg), order=2)  # (3, n, 6)
        # derivatives up to 4 via monomials: finite difference of order-2 basis is enough? no:
        B4 = _hermite_higher(tau, hseg)
        data = np.stack([P[i], s0 * e[i], acc[i], P[i + 1], s1 * e[i + 1], acc[i + 1]], 0)  # (6, 2)
        d1 = Bq[1] @ data
        d2 = Bq[2] @ data
        d3 = B4[0] @ data
        d4 = B4[1] @ data
        sgn = np.sign(s0) if s0 != 0 else 1.0
        uu = sgn * np.linalg.norm(d1, axis=-1)
        old_err = np.seterr(all="ignore")
        cr = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
        dot = lambda a, b: np.sum(a * b, -1)  # noqa: E731
        u1 = dot(d1, d2) / uu
        u2 = (dot(d2, d2) + dot(d1, d3) - u1**2) / uu
        Nn, N1, N2 = cr(d1, d2), cr(d1, d3), cr(d2, d3) + cr(d1, d4)
        u2s = uu**2
        r = Nn / u2s
        r1 = N1 / u2s - 2 * Nn * u1 / uu**3
        r2 = N2 / u2s - 4 * N1 * u1 / uu**3 - 2 * Nn * u2 / uu**3 + 6 * Nn * u1**2 / uu**4
        np.seterr(**old_err)
        if not np.all(np.isfinite([u1, u2, r, r1, r2])) or np.min(np.abs(uu)) < 1e-6 * (1 + chord[i]):
            # no usable tangent (turning on the spot, cusps): θ a quintic with θ' = ω at the
            # ends, u a quintic between the end speeds; the SQP moves the positions in place
            d0 = th[i + 1] - th[i]
            wa = problem.v0[2] if i == 0 else d0 / hseg
            wb = problem.vT[2] if i == N - 1 else d0 / hseg
            dth = np.array([th[i], wa, 0.0, th[i + 1], wb, 0.0])
            Bu = hermite_basis(tau, np.full(tau.shape, hseg), order=2)
            dsp = np.array([s[i], 0.0, 0.0, s[i + 1], 0.0, 0.0])
            uu, u1, u2 = Bu[0] @ dsp, Bu[1] @ dsp, Bu[2] @ dsp
            r, r1, r2 = Bu[1] @ dth, Bu[2] @ dth, B4[0] @ dth
        z[sl["u"][ks]] = uu
        z[sl["u1"][ks]] = u1
        z[sl["r"][ks]] = r
        z[sl["r1"][ks]] = r1
        # second derivatives: left limit at k1 from this segment, right limit at k0
        z[sl["u2"][ks[1:]]] = u2[1:]
        z[sl["r2"][ks[1:]]] = r2[1:]
        z[sl["u2r"][k0]] = u2[0]
        z[sl["r2r"][k0]] = r2[0]
    z[sl["u"][0]], z[sl["r"][0]] = problem.v0[0], problem.v0[2]
    z[sl["u"][-1]], z[sl["r"][-1]] = problem.vT[0], problem.vT[2]
    return z


def _hermite_higher(tau, h):
    """Third and fourth t-derivatives of the quintic Hermite basis, (2, ..., 6)."""
    tau, h = np.broadcast_arrays(np.asarray(tau, float), np.asarray(h, float))
    C = _monomial_coeffs()
    one = np.ones_like(h)
    scale = np.stack([one, h, h**2, one, h, h**2], -1)
    out = []
    for d in (3, 4):
        P = np.stack(
            [np.zeros_like(tau) if k < d else np.prod(np.arange(k - d + 1, k + 1)) * tau ** (k - d) for k in range(6)], -1
        )
        out.append(np.einsum("...k,kj->...j", P, C) * scale / h[..., None] ** d)
    return np.stack(out, 0)


@dataclass
class UnicycleSolverInfo:
    """What a unicycle solver did."""

    method: str
    iterations: int = 0
    residual: float = float("nan")
    cost_history: list = field(default_factory=list)
    solve_time: float = float("nan")
    converged: bool = True
    notes: dict = field(default_factory=dict)


def kkt_step(H, G, grad, cons, c: float = 1e3):
    """Solve H d + Gᵀμ = −grad, G d = −cons through the augmented matrix H + c·GᵀG
    (G's rows normalised). Its Cholesky factorisation exists iff H is positive definite on
    the null space of G (for c large enough), so a LinAlgError means "not a descent
    model". Rank-deficient G (LICQ fails at rest for a nonholonomic system) is handled by
    least squares on the small multiplier system. Returns (d, μ)."""
    from scipy.linalg import cho_factor, cho_solve

    rn = np.linalg.norm(G, axis=1)
    rn = np.where(rn > 0, rn, 1.0)
    Gn = G / rn[:, None]
    gn = cons / rn
    Hc = H + c * (Gn.T @ Gn)
    L = cho_factor(Hc, lower=True, check_finite=False)
    b = -grad - c * (Gn.T @ gn)
    y = cho_solve(L, b, check_finite=False)
    Z = cho_solve(L, Gn.T, check_finite=False)
    S = Gn @ Z
    mun = np.linalg.lstsq(S, Gn @ y + gn, rcond=1e-13)[0]
    d = y - Z @ mun
    return d, mun / rn


def sqp(disc: UnicycleDiscretisation, z, targets, tol=1e-9, max_iter=100, verbose=False, mu0=None):
    """SQP on the discrete problem: Newton–KKT steps with the exact Hessian of the
    Lagrangian when it is positive definite on the constraints' null space (else the
    Gauss–Newton Hessian), an ℓ1 merit function and an obstacle-respecting line search.
    Returns (z, info, mu)."""
    fr = disc.free
    nf = int(fr.sum())
    mu = mu0
    ev = _evaluate(disc, z, targets, derivatives=True, mu=mu)
    if not ev.feasible:
        raise SolverError(
            "unicycle direct: the initial guess enters an obstacle",
            SolverDiagnostics(method="unicycle direct", message="infeasible start"),
        )
    nc = ev.cons.size
    rho = 1.0
    history = [ev.cost]
    step = np.inf
    kkt = np.inf
    it = 0
    converged = False
    newton_steps = 0
    last_alpha = 0.0 if mu0 is None else 1.0
    for it in range(1, max_iter + 1):
        dg = np.sqrt(np.maximum(np.abs(ev.hess_diag), 1e-300))
        sc = 1.0 / dg
        Gs = ev.jac * sc[None, :]
        rhs = np.concatenate([-sc * ev.grad, -ev.cons])
        # Newton step on the exact Lagrangian Hessian when it curves upwards along the
        # step (a cheap stand-in for positive definiteness on the null space); otherwise
        # the Gauss–Newton step
        near = mu is not None
        exact = False
        if near:
            try:
                Hs = ev.hess_exact * sc[:, None] * sc[None, :]
                ds, mu_s = kkt_step(Hs, Gs, sc * ev.grad, ev.cons)
                exact = True
            except np.linalg.LinAlgError:
                pass
        if not exact:
            Hs = ev.gn() * sc[:, None] * sc[None, :] + 1e-12 * np.eye(nf)
            ds, mu_s = kkt_step(Hs, Gs, sc * ev.grad, ev.cons)
        newton_steps += exact
        d = sc * ds
        mu_new = mu_s
        kkt = float(np.max(np.abs(ev.grad + ev.jac.T @ mu_new)))
        rho = max(rho, 2.0 * float(np.max(np.abs(mu_new), initial=0.0)))
        gl1 = float(np.sum(np.abs(ev.cons)))
        phi = ev.cost + rho * gl1
        dphi = float(ev.grad @ d) - rho * gl1
        alpha = 1.0
        accepted = False
        while alpha > 1e-12:
            zt = z.copy()
            zt[fr] += alpha * d
            et = _evaluate(disc, zt, targets)
            if et.feasible:
                phit = et.cost + rho * float(np.sum(np.abs(et.cons)))
                if phit <= phi + 1e-4 * alpha * dphi + 1e-12 * abs(phi):
                    accepted = True
                    break
            alpha *= 0.5
        if not accepted:
            step = float(np.max(np.abs(d) / (1 + np.abs(z[fr]))))
            break
        z = zt
        mu = mu_new
        last_alpha = alpha
        step = float(np.max(np.abs(alpha * d) / (1 + np.abs(z[fr]))))
        ev = _evaluate(disc, z, targets, derivatives=True, mu=mu)
        history.append(ev.cost)
        if verbose:
            print(f"[unicycle direct] it {it:3d} J = {ev.cost:.12g} |c| = {np.max(np.abs(ev.cons)):.2e} "
                  f"kkt = {kkt:.2e} step = {step:.2e} alpha = {alpha:g} {'newton' if exact else 'gauss-newton'}")
        if step < tol and np.max(np.abs(ev.cons)) < 1e-11:
            converged = True
            break
    cmax = float(np.max(np.abs(ev.cons)))
    if not converged and step < 1e-7 and cmax < 1e-10:
        converged = True
    info = UnicycleSolverInfo("unicycle direct", it, kkt, history, converged=converged)
    info.notes.update(constraint_violation=cmax, step=step, newton_steps=newton_steps)
    return z, info, (np.zeros(nc) if mu is None else mu)


def solve_unicycle_direct_dense(problem: Problem, dt: float = 0.02, tol: float = 1e-9, max_iter: int = 100,
                                verbose: bool = False, guess=None) -> "UnicycleTrajectory":
    """The dense reference formulation of the direct method (velocities only; see the
    module docstring): the same discrete problem as :func:`solve_unicycle_direct`, whose
    cost per iteration grows like dt⁻³. Kept as a cross-check and for benchmarks.

    Args:
        dt: knot spacing [s] (each segment gets round(T_i/dt) ≥ 2 steps). The quintic
            Hermite speeds are accurate at dt = 0.02–0.05; the cost grows as dt⁻³ (dense
            linear algebra), so dt = 0.01 takes seconds.
        tol: relative step tolerance.
        guess: optional UnicycleTrajectory to start from.

    Raises:
        ProblemError: not a Unicycle problem, bad dt.
        SolverError: no collision-free start, no convergence, clearance lost.
    """
    t0 = time.perf_counter()
    check_unicycle_problem(problem)
    mesh = Mesh.build(problem.times, dt)
    disc = UnicycleDiscretisation(problem, mesh)
    if guess is not None:
        if not isinstance(guess, UnicycleTrajectory):
            raise ProblemError(f"guess: expected a UnicycleTrajectory, got {type(guess).__name__}")
        targets = unicycle_targets(problem)
        th_guess = guess.state_arrays(problem.times)["theta"]
        targets[:, 2] = targets[:, 2] + 2 * np.pi * np.round((th_guess - targets[:, 2]) / (2 * np.pi))
        z = _nodal_from_trajectory(disc, guess)
    else:
        targets = unicycle_targets(problem)
        z = None
        for scale in (1.0, 0.7, 1.4, 0.5, 2.0):
            zc = _planar_guess(problem, disc, targets, scale)
            if _evaluate(disc, zc, targets).feasible:
                z = zc
                break
        if z is None:
            raise SolverError(
                "unicycle direct: could not build a collision-free initial guess (planar curves "
                "tangent to the waypoint headings all cross an obstacle); pass guess=",
                SolverDiagnostics(method="unicycle direct", message="no collision-free guess"),
            )
    mu0 = None
    if guess is None and dt < COARSE_DT and min(np.diff(problem.times)) >= 2 * COARSE_DT:
        # two levels: solve on a coarse mesh, then refine (Newton from the start, with the
        # coarse waypoint multipliers)
        coarse = solve_unicycle_direct_dense(problem, dt=COARSE_DT, tol=tol, max_iter=max_iter, verbose=verbose)
        z = _nodal_from_trajectory(disc, coarse)
        targets = coarse.targets
        mu0 = coarse.info.notes["waypoint_multipliers"]
    z, info, mu = sqp(disc, z, targets, tol=tol, max_iter=max_iter, verbose=verbose, mu0=mu0)
    if mu0 is not None:
        info.notes["coarse_level"] = {"dt": COARSE_DT, "iterations": coarse.info.iterations}
    info.solve_time = time.perf_counter() - t0
    diag = SolverDiagnostics("unicycle direct", info.iterations, info.residual, info.cost_history)
    if not info.converged:
        diag.message = "not converged"
        raise SolverError(
            f"unicycle direct method did not converge (waypoint constraint violation "
            f"{info.notes['constraint_violation']:.2e}, last step {info.notes['step']:.2e})", diag)
    info.notes["waypoint_multipliers"] = mu
    traj = DirectUnicycleTrajectory(problem, disc, z, targets, info)
    if problem.obstacles:
        clr = traj.clearance()
        if np.any(clr <= 0):
            j = int(np.argmin(clr))
            raise SolverError(f"unicycle direct: trajectory touches obstacle {j} (clearance {clr[j]:.3g} m)", diag)
    return traj


def _nodal_from_trajectory(disc: UnicycleDiscretisation, traj) -> np.ndarray:
    mesh = disc.mesh
    z = np.zeros(disc.nz)
    sl = disc.slots
    t = mesh.knots
    eps = 1e-12 * max(1.0, abs(t[-1]))
    left = traj.state_arrays(np.clip(t - eps, t[0], t[-1]))
    right = traj.state_arrays(np.clip(t + eps, t[0], t[-1]))
    z[sl["u"]], z[sl["u1"]], z[sl["u2"]] = left["u"][:, 0], left["u"][:, 1], left["u"][:, 2]
    z[sl["r"]], z[sl["r1"]], z[sl["r2"]] = left["r"][:, 0], left["r"][:, 1], left["r"][:, 2]
    z[sl["u2r"]] = np.where(sl["u2r"] != sl["u2"], right["u"][:, 2], z[sl["u2r"]])
    z[sl["r2r"]] = np.where(sl["r2r"] != sl["r2"], right["r"][:, 2], z[sl["r2r"]])
    pr = disc.problem
    z[sl["u"][0]], z[sl["r"][0]] = pr.v0[0], pr.v0[2]
    z[sl["u"][-1]], z[sl["r"][-1]] = pr.vT[0], pr.vT[2]
    return z


# ======================================================================================
# Trajectories
# ======================================================================================
class UnicycleTrajectory:
    """A unicycle trajectory: speeds (u, ω) as functions of t, θ = ∫ω, p = ∫u e(θ).

    Same interface as :class:`planner.Trajectory` (``traj(t)``, ``velocity``,
    ``covariant_acceleration``, ``state``, ``sample``, ``clearance``, ``summary``, ``cost``,
    ``cost_terms``, ``times``, ``info``) plus :meth:`multiplier` λ(t) and
    :meth:`state_arrays` (u, ω and their derivatives up to the third). The body velocity
    is (u, 0, ω) at every t by construction: the knife-edge constraint holds identically.
    """

    problem: Problem
    info: UnicycleSolverInfo

    # subclasses implement state_arrays(t) -> dict(p (...,2), theta (...), u (...,4), r (...,4))
    def state_arrays(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def space(self):
        return self.problem.space

    @property
    def t0(self) -> float:
        return float(self.problem.times[0])

    @property
    def tf(self) -> float:
        return float(self.problem.times[-1])

    def _check_t(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        tol = 1e-9 * max(1.0, abs(self.tf))
        if np.any(~np.isfinite(t)) or np.any(t < self.t0 - tol) or np.any(t > self.tf + tol):
            raise ProblemError(f"t: outside the trajectory's time range [{self.t0}, {self.tf}]: {t}")
        return np.clip(t, self.t0, self.tf)

    def _vel(self, s):
        u, r = s["u"], s["r"]
        z = np.zeros_like(u[..., 0])
        v = np.stack([u[..., 0], z, r[..., 0]], -1)
        v1 = np.stack([u[..., 1], z, r[..., 1]], -1)
        v2 = np.stack([u[..., 2], z, r[..., 2]], -1)
        v3 = np.stack([u[..., 3], z, r[..., 3]], -1)
        return v, v1, v2, v3

    def state(self, t):
        """Internal arrays (x, v, v', D²x) at times t (any shape), batched."""
        s = self.state_arrays(self._check_t(t))
        x = np.concatenate([s["p"], s["theta"][..., None]], -1)
        v, v1, _, _ = self._vel(s)
        w2 = v1 + self.space.metric.connection(v, v)
        return x, v, v1, w2

    def __call__(self, t):
        return self.state(t)[0]

    def velocity(self, t):
        """Body velocity (u, 0, ω), (..., 3)."""
        return self.state(t)[1]

    def body_acceleration(self, t):
        return self.state(t)[2]

    def covariant_acceleration(self, t):
        """D²x/dt² = (u', ωu, ω') in body coordinates, (..., 3)."""
        return self.state(t)[3]

    def points(self, t):
        return self.state(t)[0]

    def positions(self, t):
        return self.state_arrays(self._check_t(t))["p"]

    def configurations(self, t):
        return self.space.configuration(self.points(t))

    def derivatives(self, t):
        """(v, v', v'', v''') in body coordinates at t."""
        return self._vel(self.state_arrays(self._check_t(t)))

    def multiplier(self, t):
        """λ(t), the Lagrange multiplier of the knife-edge constraint (E = λ'Y + λS(v))."""
        raise NotImplementedError

    @property
    def times(self) -> np.ndarray:
        return self._times

    def sample(self, rate: float = 1000.0) -> dict:
        """Uniform samples at ``rate`` [Hz]: dict of arrays t, x, v, dv, w2, q, lam."""
        n = int(np.floor((self.tf - self.t0) * rate + 1e-9)) + 1
        t = self.t0 + np.arange(n) / rate
        x, v, a, w2 = self.state(t)
        return {"t": t, "x": x, "v": v, "dv": a, "w2": w2, "q": self.space.configuration(x), "lam": self.multiplier(t)}

    def clearance(self, rate: float = 2000.0) -> np.ndarray:
        """Minimum signed clearance to each disk, sampled at ``rate`` [Hz] [m]."""
        if not self.problem.obstacles:
            return np.zeros(0)
        n = int(np.ceil((self.tf - self.t0) * rate)) + 1
        t = np.linspace(self.t0, self.tf, n)
        t = np.union1d(t, self.times)
        p = self.positions(t)
        return np.array([np.min(np.linalg.norm(p - ob.center, axis=-1) - ob.radius) for ob in self.problem.obstacles])

    def clearance_profile(self, t) -> np.ndarray:
        p = self.positions(t)
        return np.array([np.linalg.norm(p - ob.center, axis=-1) - ob.radius for ob in self.problem.obstacles])

    def waypoint_errors(self) -> np.ndarray:
        """|x(T_i) − x_i| with the heading error wrapped to (−π, π]."""
        x = self.points(self.problem.times)
        d = x - self.problem.waypoints
        d[:, 2] = wrap(d[:, 2])
        return np.linalg.norm(d, axis=-1)

    def end_velocity_errors(self) -> tuple[float, float]:
        v = self.velocity(np.array([self.t0, self.tf]))
        return float(np.linalg.norm(v[0] - self.problem.v0)), float(np.linalg.norm(v[1] - self.problem.vT))

    def energy(self, max_step: float = 0.005) -> tuple[float, dict]:
        """J and its terms by 16-point Gauss quadrature on sub-intervals of at most
        ``max_step`` [s] (independent of the solver's rule)."""
        pr = self.problem
        sp = pr.space
        x, gw = np.polynomial.legendre.leggauss(16)
        edges = np.linspace(self.t0, self.tf, max(2, int(np.ceil((self.tf - self.t0) / max_step))) + 1)
        edges = np.union1d(edges, pr.times)
        a, b = edges[:-1, None], edges[1:, None]
        t = 0.5 * (a + b) + 0.5 * (b - a) * x
        wt = 0.5 * (b - a) * gw
        X, v, _, w2 = self.state(t)
        terms = {
            "acceleration": 0.5 * float(np.sum(wt * sp.metric.inner(w2, w2))),
            "velocity": 0.5 * pr.sigma * float(np.sum(wt * sp.metric.inner(v, v))),
        }
        for j, ob in enumerate(pr.obstacles):
            terms[f"obstacle {j}"] = 0.5 * float(np.sum(wt * ob.value(sp, X)))
        return float(sum(terms.values())), terms

    def summary(self) -> str:
        lines = [f"{self.info.method}: J = {self.cost:.8g}"]
        for k, v in self.cost_terms.items():
            lines.append(f"  {k:>14s}: {v:.8g}")
        for j, c in enumerate(self.clearance()):
            lines.append(f"  clearance to obstacle {j} (disk): {c:.4g} m")
        e0, e1 = self.end_velocity_errors()
        vy = float(np.max(np.abs(self.sample(1000.0)["v"][:, 1])))
        lam = self.multiplier(np.linspace(self.t0, self.tf, 501))
        lines.append(f"  max waypoint error: {np.max(self.waypoint_errors()):.2e}; end-velocity errors: {e0:.1e}, {e1:.1e}")
        lines.append(f"  max |vy| at 1 kHz: {vy:.1e}; lambda in [{np.nanmin(lam):.4g}, {np.nanmax(lam):.4g}]")
        lines.append(f"  iterations: {self.info.iterations}, residual: {self.info.residual:.2e}, "
                     f"solve time: {self.info.solve_time * 1e3:.1f} ms")
        return "\n".join(lines)

    def __repr__(self):
        return f"{type(self).__name__}({self.space!r}, J={self.cost:.8g})"


class DirectUnicycleTrajectory(UnicycleTrajectory):
    """The direct method's curve: piecewise quintic Hermite (u, ω), exact θ, Gauss p."""

    def __init__(self, problem, disc: UnicycleDiscretisation, z, targets, info):
        self.problem = problem
        self.disc = disc
        self.mesh = disc.mesh
        self.z = np.asarray(z, float)
        self.targets = targets
        self.info = info
        self._times = disc.mesh.knots
        self.Du = self.z[disc.idx_u]
        self.Dr = self.z[disc.idx_r]
        th0, p0 = problem.waypoints[0, 2], problem.waypoints[0, :2]
        self.thK = th0 + disc.ThK @ self.z
        u = disc.U @ self.z
        th = th0 + disc.Th @ self.z
        _, pk = disc.pmul(np.stack([u * np.cos(th), u * np.sin(th)], -1))
        self.pK = pk + p0
        ev = _evaluate(disc, self.z, targets)
        self.cost = ev.cost
        self.cost_terms = ev.terms
        self._init_multiplier()

    def _init_multiplier(self):
        """λ = c_i + m∫_{T_i}^t E_y on segment i (the lateral equation λ' = m E_y, which
        needs only second derivatives), with c_i the |S(v)|²-weighted least-squares fit of
        the pointwise estimate ⟨E, S⟩/⟨S, S⟩ from the normal components."""
        mesh = self.mesh
        M = mesh.num_intervals
        tq = mesh.knots[:-1, None] + mesh.h[:, None] * GTAU[None, :]
        wq = mesh.h[:, None] * GW[None, :]
        Ey, ES, SS = self._lateral(tq)
        m = self.space.mass
        full = m * np.sum(wq * Ey, axis=1)
        self._lamK = np.concatenate([[0.0], np.cumsum(full)])  # m∫_{t_0}^{t_k} E_y
        loc = m * (mesh.h[:, None] * (Ey @ _gauss_integration_matrix().T))  # m∫_{t_k}^{t_q}
        Iq = self._lamK[:-1, None] + loc
        seg = mesh.segment_of_interval
        wk = mesh.waypoint_knots
        self._lam_c = np.zeros(self.problem.num_segments)
        for i in range(self.problem.num_segments):
            sel = seg == i
            I_rel = Iq[sel] - self._lamK[wk[i]]
            den = np.sum(wq[sel] * SS[sel])
            self._lam_c[i] = np.sum(wq[sel] * (ES[sel] - I_rel * SS[sel])) / den if den > 1e-300 else np.nan

    def _lateral(self, t):
        s = self.state_arrays(t)
        v, v1, v2, v3 = self._vel(s)
        E = world_residual(self.problem, s["p"], s["theta"], v, v1, v2, v3)
        S = self.space.constraint_tensor(v)
        return E[..., 1], self.space.metric.inner(E, S), self.space.metric.inner(S, S)

    def state_arrays(self, t):
        t = np.asarray(t, float)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = self.mesh.locate(tf)
        h = self.mesh.h[k]
        B = hermite_basis(tau, h, order=2)
        B34 = _hermite_higher(tau, h)[0]
        Du, Dr = self.Du[k], self.Dr[k]
        u = np.stack([np.sum(B[d] * Du, -1) for d in range(3)] + [np.sum(B34 * Du, -1)], -1)
        r = np.stack([np.sum(B[d] * Dr, -1) for d in range(3)] + [np.sum(B34 * Dr, -1)], -1)
        th = self.thK[k] + np.sum(integrated_basis(tau, h) * Dr, -1)
        # p = p_k + ∫_{t_k}^{t} u e(θ): Gauss on [t_k, t]
        sub = tau[:, None] * GTAU[None, :]  # (T, G) local τ of the sub-nodes
        Bs = hermite_basis(sub, h[:, None], order=0)[0]
        us = np.sum(Bs * Du[:, None], -1)
        ths = self.thK[k][:, None] + np.sum(integrated_basis(sub, h[:, None]) * Dr[:, None], -1)
        wts = (tau * h)[:, None] * GW[None, :]
        p = self.pK[k] + np.stack([np.sum(wts * us * np.cos(ths), -1), np.sum(wts * us * np.sin(ths), -1)], -1)
        return {
            "p": p.reshape(shape + (2,)),
            "theta": th.reshape(shape),
            "u": u.reshape(shape + (4,)),
            "r": r.reshape(shape + (4,)),
        }

    def multiplier(self, t):
        """λ(t) estimated from the constrained necessary condition (Theorem 4.1): on segment
        i, λ = c_i + m∫_{T_i}^t E_y (the lateral component, λ' = m E_y), c_i fitted to
        ⟨E, S(v)⟩/⟨S(v), S(v)⟩ (the normal components) by |S|²-weighted least squares.
        NaN on a segment where S(v) ≡ 0 (u = ω = 0: no information on λ)."""
        t = self._check_t(t)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = self.mesh.locate(tf)
        h = self.mesh.h[k]
        sub = tf[:, None] - (tau * h)[:, None] * (1 - GTAU[None, :])  # Gauss nodes of [t_k, t]
        Ey = self._lateral(sub)[0]
        m = self.space.mass
        seg = self.mesh.segment_of_interval[k]
        wk = self.mesh.waypoint_knots
        lam = self._lam_c[seg] + self._lamK[k] - self._lamK[wk[seg]] + m * np.sum((tau * h)[:, None] * GW * Ey, axis=1)
        return lam.reshape(shape)


# ======================================================================================
# Certificate: residual of the constrained necessary condition
# ======================================================================================
def world_residual(problem: Problem, p, th, v, v1, v2, v3) -> np.ndarray:
    """E in body coordinates computed in the world frame (flat metric m|ṗ|² + Jθ̇²):
    E = Rᵀ(p'''' − σp'' + ∇V/(2m)), θ'''' − σθ'', from u, ω and their derivatives by hand —
    an independent check of :func:`body_residual`."""
    u, u1, u2, u3 = v[..., 0], v1[..., 0], v2[..., 0], v3[..., 0]
    r, r1, r2, r3 = v[..., 2], v1[..., 2], v2[..., 2], v3[..., 2]
    sig = problem.sigma
    m = problem.space.mass
    # p'' = u' e + u r e⊥ ; p'''' = (a' − b r) e + (b' + a r) e⊥ with a = u'' − u r², b = 2u'r + u r'
    a = u2 - u * r**2
    b = 2 * u1 * r + u * r1
    a1 = u3 - u1 * r**2 - 2 * u * r * r1
    b1 = 2 * u2 * r + 3 * u1 * r1 + u * r2
    Ex = (a1 - b * r) - sig * u1
    Ey = (b1 + a * r) - sig * u * r
    if problem.obstacles:
        gw = potential_gradient_world(problem, p)
        c, s = np.cos(th), np.sin(th)
        Ex = Ex + (c * gw[..., 0] + s * gw[..., 1]) / (2 * m)
        Ey = Ey + (-s * gw[..., 0] + c * gw[..., 1]) / (2 * m)
    Et = r3 - sig * r1
    return np.stack([Ex, Ey, Et], -1)


def _sample_times(traj, a, b, per_interval=4):
    """Gauss points of the trajectory's knot intervals inside [a, b] (away from knots,
    where a piecewise-polynomial trajectory's third derivatives may jump)."""
    kn = np.asarray(traj.times, float)
    kn = np.union1d(kn[(kn > a) & (kn < b)], [a, b])
    x, _ = np.polynomial.legendre.leggauss(per_interval)
    lo, hi = kn[:-1, None], kn[1:, None]
    return (0.5 * (lo + hi) + 0.5 * (hi - lo) * x).reshape(-1), float(np.min(np.diff(kn)))


def _pointwise(problem, traj, t):
    s = traj.state_arrays(t)
    v, v1, v2, v3 = traj._vel(s)
    E = world_residual(problem, s["p"], s["theta"], v, v1, v2, v3)
    return E, v, multiplier_least_squares(problem.space, E, v)


def unicycle_residual(problem: Problem, traj, per_interval: int = 4) -> dict:
    """Residual of the constrained necessary condition E = λ'Y + λS(v) on each segment,
    computed from the trajectory's derivatives only (u, ω up to the third derivative, p, θ),
    independently of the solver.

    At Gauss points of every knot interval, E is computed in the world frame
    (:func:`world_residual`), λ(t) is the pointwise least-squares fit of the components
    normal to Y (:func:`multiplier_least_squares`), λ' its 4th-order central difference
    (step δ = 1e-3 × the shortest knot interval, kept inside the interval), and the
    residual is ‖E − λ'Y − λS(v)‖ (metric norm), absolute and relative to max(1, max ‖E‖).
    The constraint violation is max |vy| of Rᵀṗ with ṗ a 4th-order central difference of
    the positions (step 1e-4 s) at 1 kHz, and ``vy_max`` that of the returned velocities.

    Returns:
        dict: ``segments`` (per segment: residual, relative, lambda_range, degenerate),
        ``max_residual``, ``max_relative``, ``constraint_violation``, ``vy_max``,
        ``waypoint_error``, ``end_velocity_error``, ``lambda_gap`` (max |λ_fit −
        traj.multiplier|).
    """
    space = problem.space
    out = []
    lam_gap = 0.0
    Y = space.constraint_field()
    for i in range(problem.num_segments):
        a, b = problem.times[i], problem.times[i + 1]
        t, hmin = _sample_times(traj, a, b, per_interval)
        E, v, lam = _pointwise(problem, traj, t)
        S = space.constraint_tensor(v)
        Snorm = np.sqrt(space.metric.inner(S, S))
        if np.max(Snorm) < 1e-9:
            out.append({"segment": i, "residual": float("nan"), "relative": float("nan"),
                        "lambda_range": (float("nan"),) * 2, "degenerate": True})
            continue
        d = 1e-3 * hmin
        lams = [_pointwise(problem, traj, t + j * d)[2] for j in (-2, -1, 1, 2)]
        dlam = (lams[0] - 8 * lams[1] + 8 * lams[2] - lams[3]) / (12 * d)
        res = E - dlam[:, None] * Y - lam[:, None] * S
        rn = np.sqrt(space.metric.inner(res, res))
        ok = np.isfinite(rn)
        scale = max(1.0, float(np.max(np.sqrt(space.metric.inner(E, E)))))
        lt = traj.multiplier(t)
        if np.all(np.isfinite(lt[ok])):
            lam_gap = max(lam_gap, float(np.max(np.abs(lt[ok] - lam[ok]))))
        out.append({"segment": i, "residual": float(np.max(rn[ok])), "relative": float(np.max(rn[ok])) / scale,
                    "lambda_range": (float(np.nanmin(lam)), float(np.nanmax(lam))), "degenerate": False})
    n = int(np.floor((traj.tf - traj.t0) * 1000 + 1e-9)) + 1
    t1k = traj.t0 + np.arange(n) / 1000.0
    hfd = 1e-4
    tt = np.clip(t1k, traj.t0 + 2 * hfd, traj.tf - 2 * hfd)
    P = [traj.positions(tt + j * hfd) for j in (-2, -1, 1, 2)]
    pd = (P[0] - 8 * P[1] + 8 * P[2] - P[3]) / (12 * hfd)
    th = traj.state_arrays(tt)["theta"]
    vy_fd = -np.sin(th) * pd[:, 0] + np.cos(th) * pd[:, 1]
    vy = traj.velocity(t1k)[:, 1]
    segs = [o for o in out if not o["degenerate"]]
    e0, e1 = traj.end_velocity_errors()
    return {
        "segments": out,
        "max_residual": max((o["residual"] for o in segs), default=float("nan")),
        "max_relative": max((o["relative"] for o in segs), default=float("nan")),
        "constraint_violation": float(np.max(np.abs(vy_fd))),
        "vy_max": float(np.max(np.abs(vy))),
        "waypoint_error": float(np.max(traj.waypoint_errors())),
        "end_velocity_error": max(e0, e1),
        "lambda_gap": lam_gap,
    }


# ======================================================================================
# Banded direct method: knot poses + Hermite (u, ω) data, per-interval defects
# ======================================================================================
# local variable order of one knot interval [t_k, t_{k+1}] (18 numbers)
_LP0, _LTH0 = slice(0, 2), 2
_LDU, _LDR = slice(3, 9), slice(9, 15)
_LP1, _LTH1 = slice(15, 17), 17
_NL = 18


class BandedLayout:
    """Unknowns and index maps of the banded direct method.

    Per knot k, in this order: the pose (x, y, θ), then u, u', u'' and ω, ω', ω'' (left
    limits of the second derivatives), then at an interior waypoint the right limits u'',
    ω''. Knot interval m couples only the 18 numbers of knots m and m+1 (pose of m, the
    12 Hermite data of (u, ω) on the interval, pose of m+1), so the cost, its Hessian and
    the defect Jacobian are block banded. Fixed (not unknowns): the poses at the waypoint
    knots (the waypoints), u and ω at the two ends (the end velocities).
    """

    def __init__(self, problem: Problem, mesh: Mesh):
        self.problem = problem
        self.mesh = mesh
        K = mesh.knots.size
        M = mesh.num_intervals
        self.K, self.M = K, M
        wk = mesh.waypoint_knots
        interior = np.zeros(K, bool)
        interior[wk[1:-1]] = True
        size = np.where(interior, 11, 9)
        start = np.concatenate([[0], np.cumsum(size)[:-1]])
        self.nz = int(np.sum(size))
        self.start = start
        p = start[:, None] + np.arange(3)[None, :]
        u = start + 3
        u1, u2 = u + 1, u + 2
        r, r1, r2 = u + 3, u + 4, u + 5
        u2r = np.where(interior, start + 9, u2)
        r2r = np.where(interior, start + 10, r2)
        self.slots = dict(p=p, u=u, u1=u1, u2=u2, r=r, r1=r1, r2=r2, u2r=u2r, r2r=r2r)
        ks = np.arange(M)
        self.idx = np.concatenate([
            p[ks],
            np.stack([u[ks], u1[ks], u2r[ks], u[ks + 1], u1[ks + 1], u2[ks + 1]], -1),
            np.stack([r[ks], r1[ks], r2r[ks], r[ks + 1], r1[ks + 1], r2[ks + 1]], -1),
            p[ks + 1],
        ], axis=1)  # (M, 18)
        free = np.ones(self.nz, bool)
        free[p[wk].reshape(-1)] = False
        free[[u[0], r[0], u[-1], r[-1]]] = False
        self.free = free
        self.nf = int(free.sum())
        fmap = -np.ones(self.nz, int)
        fmap[free] = np.arange(self.nf)
        self.lidx = fmap[self.idx]  # (M, 18) free index or -1
        # constant per-interval operators
        h = mesh.h
        B = hermite_basis(GTAU[None, :], h[:, None], order=1)  # (2, M, G, 6)
        G = GAUSS_NODES
        self.a = np.zeros((M, G, _NL))  # du/dL at the nodes
        self.a[..., _LDU] = B[0]
        self.a1 = np.zeros((M, G, _NL))
        self.a1[..., _LDU] = B[1]
        self.br = np.zeros((M, G, _NL))
        self.br[..., _LDR] = B[0]
        self.br1 = np.zeros((M, G, _NL))
        self.br1[..., _LDR] = B[1]
        self.b = np.zeros((M, G, _NL))  # dψ/dL, ψ = θ_k + ∫_{t_k} ω
        self.b[..., _LTH0] = 1.0
        self.b[..., _LDR] = integrated_basis(GTAU[None, :], h[:, None])
        self.IB1 = integrated_basis(np.ones(1)[None, :], h[:, None])[:, 0]  # (M, 6)
        self.A = _gauss_integration_matrix()
        self.wq = h[:, None] * GW[None, :]
        # sparsity pattern of the local blocks (free entries only)
        li = self.lidx
        ok = (li[:, :, None] >= 0) & (li[:, None, :] >= 0)
        self._hmask = ok
        self._hrows = np.broadcast_to(li[:, :, None], ok.shape)[ok]
        self._hcols = np.broadcast_to(li[:, None, :], ok.shape)[ok]
        okc = np.broadcast_to((li >= 0)[:, None, :], (M, 3, _NL))
        self._cmask = okc
        self._crows = np.broadcast_to((3 * np.arange(M))[:, None, None] + np.arange(3)[None, :, None], okc.shape)[okc]
        self._ccols = np.broadcast_to(li[:, None, :], okc.shape)[okc]

    def local(self, z):
        return z[self.idx]

    def assemble_vector(self, gl):
        ok = self.lidx >= 0
        return np.bincount(self.lidx[ok], weights=gl[ok], minlength=self.nf)

    def assemble_matrix(self, Hl):
        return sparse.csc_matrix((Hl[self._hmask], (self._hrows, self._hcols)), shape=(self.nf, self.nf))

    def assemble_jacobian(self, Jl):
        return sparse.csc_matrix((Jl[self._cmask], (self._crows, self._ccols)), shape=(3 * self.M, self.nf))


def _outer(c, X, Y):
    """Σ_g c[m, g] X[m, g, :] Y[m, g, :]ᵀ, (M, 18, 18)."""
    return np.matmul((X * c[..., None]).transpose(0, 2, 1), Y)


def _sym_outer(c, X, Y):
    O = _outer(c, X, Y)
    return O + O.transpose(0, 2, 1)


@dataclass
class _BEval:
    cost: float
    terms: dict
    feasible: bool
    cons: np.ndarray
    grad: np.ndarray | None = None
    jac: object = None
    hess_gn: object = None
    hess_exact: object = None


def _banded_evaluate(lay: BandedLayout, z, derivatives=False, mu=None) -> _BEval:
    """Cost, defects c (3 per interval: θ, x, y) and optionally the gradient, the defect
    Jacobian, the Gauss–Newton Hessian of the cost and (given defect multipliers μ) the
    exact Hessian of the Lagrangian J + μᵀc, all assembled from 18×18 interval blocks."""
    problem = lay.problem
    sp = problem.space
    m, J, sig = sp.mass, sp.inertia_scalar, problem.sigma
    L = lay.local(z)
    h = lay.mesh.h
    wq = lay.wq
    u = np.einsum("mgi,mi->mg", lay.a, L)
    u1 = np.einsum("mgi,mi->mg", lay.a1, L)
    r = np.einsum("mgi,mi->mg", lay.br, L)
    r1 = np.einsum("mgi,mi->mg", lay.br1, L)
    psi = np.einsum("mgi,mi->mg", lay.b, L)
    e = np.stack([np.cos(psi), np.sin(psi)], -1)  # (M, G, 2)
    q = u[..., None] * e
    pn = L[:, None, _LP0] + h[:, None, None] * np.einsum("ag,mgc->mac", lay.A, q)
    cons = np.concatenate([
        (L[:, _LTH1] - L[:, _LTH0] - np.sum(lay.IB1 * L[:, _LDR], -1))[:, None],
        L[:, _LP1] - L[:, _LP0] - h[:, None] * np.einsum("g,mgc->mc", GW, q),
    ], axis=1)  # (M, 3)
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
    ev = _BEval(cost, terms, feasible, cons.reshape(-1))
    if not derivatives or not feasible:
        return ev
    a, a1, br, br1, b = lay.a, lay.a1, lay.br, lay.br1, lay.b
    en = np.stack([-e[..., 1], e[..., 0]], -1)
    dq = e[..., :, None] * a[..., None, :] + (u[..., None] * en)[..., :, None] * b[..., None, :]  # (M, G, 2, 18)
    ru = r[..., None] * a + u[..., None] * br  # d(ru)/dL
    gl = np.einsum("mg,mgi->mi", wq * m * u1, a1) + np.einsum("mg,mgi->mi", wq * m * r * u, ru) \
        + np.einsum("mg,mgi->mi", wq * J * r1, br1)
    Hl = _outer(wq * m, a1, a1) + _outer(wq * m, ru, ru) + _outer(wq * J, br1, br1)
    if sig > 0:
        gl += np.einsum("mg,mgi->mi", wq * sig * m * u, a) + np.einsum("mg,mgi->mi", wq * sig * J * r, br)
        Hl += _outer(wq * sig * m, a, a) + _outer(wq * sig * J, br, br)
    Hx = np.zeros_like(Hl)  # exact-only parts
    if problem.obstacles:
        dpn = h[:, None, None, None] * np.einsum("ag,mgci->maci", lay.A, dq)
        dpn[..., 0, 0] += 1.0
        dpn[..., 1, 1] += 1.0
        gV = np.zeros(pn.shape)  # ½ wq ∇_p(τ/f)
        Axx, Axy, Ayy, Nn = (np.zeros(wq.shape) for _ in range(4))
        for ob, (d, f) in zip(problem.obstacles, fs):
            gV += (wq * (-ob.tau / f**2))[..., None] * d
            wgt = 4 * wq * ob.tau / f**3
            Axx += wgt * d[..., 0] ** 2
            Axy += wgt * d[..., 0] * d[..., 1]
            Ayy += wgt * d[..., 1] ** 2
            Nn += wq * ob.tau / f**2
        gl += np.einsum("mgc,mgci->mi", gV, dpn)
        dx, dy = dpn[..., 0, :], dpn[..., 1, :]
        Hl += _outer(Axx, dx, dx) + _sym_outer(Axy, dx, dy) + _outer(Ayy, dy, dy)
        Hx += -_outer(Nn, dx, dx) - _outer(Nn, dy, dy)
        Wq = h[:, None, None] * np.einsum("ag,mac->mgc", lay.A, gV)  # weights on q_g
    else:
        Wq = np.zeros(q.shape)
    Jl = np.zeros((lay.M, 3, _NL))
    Jl[:, 0, _LTH1] = 1.0
    Jl[:, 0, _LTH0] = -1.0
    Jl[:, 0, _LDR] = -lay.IB1
    Jl[:, 1:, _LP1] = np.eye(2)
    Jl[:, 1:, _LP0] = -np.eye(2)
    Jl[:, 1:, :] -= h[:, None, None] * np.einsum("g,mgci->mci", GW, dq)
    ev.grad = lay.assemble_vector(gl)
    ev.jac = lay.assemble_jacobian(Jl)
    ev.hess_gn = lay.assemble_matrix(Hl)
    if mu is None:
        return ev
    mu = np.asarray(mu).reshape(lay.M, 3)
    Wq = Wq - (h[:, None] * GW[None, :])[..., None] * mu[:, None, 1:]
    # cᵀ∇²q for q = u e(ψ): (c·e⊥)(a bᵀ + b aᵀ) − u (c·e) b bᵀ
    Hx += _sym_outer(np.sum(Wq * en, -1), a, b) - _outer(u * np.sum(Wq * e, -1), b, b)
    Hx += _sym_outer(wq * m * r * u, a, br)
    ev.hess_exact = ev.hess_gn + lay.assemble_matrix(Hx)
    return ev


def _banded_upper(A: sparse.spmatrix):
    """Upper banded storage (for scipy.linalg.cholesky_banded) of a symmetric sparse A."""
    C = sparse.triu(A).tocoo()
    u = int(np.max(C.col - C.row)) if C.nnz else 0
    ab = np.zeros((u + 1, A.shape[0]))
    np.add.at(ab, (u + C.row - C.col, C.col), C.data)
    return ab


def _positive_on_null_space(Hs, Gs, c: float = 1e3) -> bool:
    """Whether Hs is positive definite on the null space of Gs (rows normalised), tested
    by a banded Cholesky factorisation of Hs + c·GsᵀGs (banded: the unknowns are ordered
    knot by knot)."""
    from scipy.linalg import LinAlgError, cholesky_banded

    try:
        cholesky_banded(_banded_upper((Hs + c * (Gs.T @ Gs)).tocsc()), lower=False, check_finite=False)
        return True
    except LinAlgError:
        return False


def _kkt_order(lay: BandedLayout) -> np.ndarray:
    """Permutation of the KKT unknowns (free variables, then the 3M defect multipliers)
    that interleaves each interval's multipliers between its two knots: the KKT matrix is
    then banded with half-bandwidths ≈ 2 knot blocks."""
    if getattr(lay, "_kkt_perm", None) is None:
        knot = np.repeat(np.arange(lay.K), np.diff(np.append(lay.start, lay.nz)))[lay.free].astype(float)
        defect = np.repeat(np.arange(lay.M), 3) + 0.5
        lay._kkt_perm = np.argsort(np.concatenate([knot, defect]), kind="stable")
    return lay._kkt_perm


def banded_kkt_step(Hs, Gs, gs, cs, perm=None):
    """:func:`_banded_kkt_solve`; if the KKT matrix is singular (the defect Jacobian loses
    rank at rest: a nonholonomic system cannot move sideways to first order), again with
    −1e-12·I in the multiplier block (a least-squares-like multiplier)."""
    try:
        return _banded_kkt_solve(Hs, Gs, gs, cs, perm)
    except (RuntimeError, np.linalg.LinAlgError):
        return _banded_kkt_solve(Hs, Gs, gs, cs, perm, delta=1e-12)


def _banded_kkt_solve(Hs, Gs, gs, cs, perm=None, delta=0.0):
    """Solve [Hs Gsᵀ; Gs 0] (d, ν) = (−gs, −cs). With ``perm`` (:func:`_kkt_order`) the
    permuted matrix is banded and is solved by LAPACK's banded LU with partial pivoting
    (gbsv: O(knots · bandwidth²)); otherwise by sparse LU (SuperLU)."""
    n = Hs.shape[0]
    Kkt = sparse.bmat([[Hs, Gs.T], [Gs, -delta * sparse.identity(Gs.shape[0]) if delta else None]], format="csr")
    rhs = np.concatenate([-gs, -cs])
    if perm is None:
        from scipy.sparse.linalg import splu

        sol = splu(Kkt.tocsc()).solve(rhs)
    else:
        from scipy.linalg import solve_banded

        C = Kkt[perm][:, perm].tocoo()
        lo = int(np.max(C.row - C.col))
        up = int(np.max(C.col - C.row))
        ab = np.zeros((lo + up + 1, C.shape[0]))
        np.add.at(ab, (up + C.row - C.col, C.col), C.data)
        sol = np.empty_like(rhs)
        sol[perm] = solve_banded((lo, up), ab, rhs[perm], overwrite_ab=True, check_finite=False)
    return sol[:n], sol[n:]


def banded_sqp(lay: BandedLayout, z, tol=1e-9, max_iter=100, verbose=False, mu0=None):
    """SQP on the banded discrete problem (same strategy as :func:`sqp`): Newton–KKT steps
    with the exact Hessian of the Lagrangian when it is positive definite on the defects'
    null space (banded Cholesky test), else the Gauss–Newton Hessian of the cost; ℓ1 merit;
    line search rejecting quadrature points inside a disk. Returns (z, info, μ)."""
    fr = lay.free
    mu = mu0
    ev = _banded_evaluate(lay, z, derivatives=True, mu=mu)
    if not ev.feasible:
        raise SolverError(
            "unicycle direct: the initial guess enters an obstacle",
            SolverDiagnostics(method="unicycle direct", message="infeasible start"),
        )
    pose = np.zeros(lay.nz, bool)
    pose[lay.slots["p"].reshape(-1)] = True
    pose = pose[fr]
    perm = _kkt_order(lay)
    prev_step = np.inf
    rho = 1.0
    history = [ev.cost]
    step = kkt = np.inf
    it = 0
    converged = False
    newton_steps = 0
    ctol = 1e-12
    for it in range(1, max_iter + 1):
        dg = ev.hess_gn.diagonal()
        sc = np.where(pose | (dg <= 0), 1.0, 1.0 / np.sqrt(np.where(dg > 0, dg, 1.0)))
        S = sparse.diags(sc)
        Gs = ev.jac @ S
        rn = np.sqrt(np.asarray(Gs.multiply(Gs).sum(axis=1)).reshape(-1))
        rn = np.where(rn > 0, rn, 1.0)
        Rn = sparse.diags(1.0 / rn)
        Gs = (Rn @ Gs).tocsc()
        cs = ev.cons / rn
        gs = sc * ev.grad
        exact = False
        if mu is not None:
            # exact Newton step when the Lagrangian curves upwards along it (the tangential
            # part; a cheap stand-in for positive definiteness on the null space — a
            # Cholesky test of Hs + c·GsᵀGs needs c ~ ‖H‖·(knots per segment)², see
            # _positive_on_null_space); otherwise Gauss–Newton
            Hs = (S @ ev.hess_exact @ S).tocsc()
            try:
                ds, nus = banded_kkt_step(Hs, Gs, gs, cs, perm)
                exact = bool(np.all(np.isfinite(ds))) and float(ds @ (Hs @ ds)) > 0 \
                    and float(ev.grad @ (sc * ds)) - max(rho, 2.0 * float(np.max(np.abs(nus / rn)))) \
                    * float(np.sum(np.abs(ev.cons))) < 0
            except (RuntimeError, np.linalg.LinAlgError):  # singular KKT matrix
                exact = False
        if not exact:
            Hs = (S @ ev.hess_gn @ S + 1e-12 * sparse.identity(lay.nf)).tocsc()
            ds, nus = banded_kkt_step(Hs, Gs, gs, cs, perm)
        newton_steps += exact
        d = sc * ds
        mu_new = nus / rn
        kkt = float(np.max(np.abs(ev.grad + ev.jac.T @ mu_new)))
        rho = max(rho, 2.0 * float(np.max(np.abs(mu_new), initial=0.0)))
        gl1 = float(np.sum(np.abs(ev.cons)))
        phi = ev.cost + rho * gl1
        dphi = float(ev.grad @ d) - rho * gl1
        alpha = 1.0
        accepted = False
        while alpha > 1e-12:
            zt = z.copy()
            zt[fr] += alpha * d
            et = _banded_evaluate(lay, zt)
            if et.feasible:
                phit = et.cost + rho * float(np.sum(np.abs(et.cons)))
                if phit <= phi + 1e-4 * alpha * dphi + 1e-12 * abs(phi):
                    accepted = True
                    break
            alpha *= 0.5
        if not accepted:
            step = float(np.max(np.abs(d) / (1 + np.abs(z[fr]))))
            break
        z = zt
        mu = mu_new
        step = float(np.max(np.abs(alpha * d) / (1 + np.abs(z[fr]))))
        ev = _banded_evaluate(lay, z, derivatives=True, mu=mu)
        history.append(ev.cost)
        cmax = float(np.max(np.abs(ev.cons)))
        if verbose:
            print(f"[unicycle direct] it {it:3d} J = {ev.cost:.12g} |c| = {cmax:.2e} "
                  f"kkt = {kkt:.2e} step = {step:.2e} alpha = {alpha:g} {'newton' if exact else 'gauss-newton'}")
        # converged: step below tol, or (Newton) steps no longer contracting below 1e-6 —
        # the round-off floor of the step, ~1e-8 at dt = 0.001
        floor = exact and step < 1e-6 and step > 0.25 * prev_step
        if (step < tol or floor) and cmax < ctol:
            converged = True
            break
        prev_step = step
    cmax = float(np.max(np.abs(ev.cons)))
    if not converged and step < 1e-7 and cmax < ctol:
        converged = True
    info = UnicycleSolverInfo("unicycle direct", it, kkt, history, converged=converged)
    info.notes.update(constraint_violation=cmax, step=step, newton_steps=newton_steps, unknowns=lay.nf,
                      defects=3 * lay.M)
    return z, info, (np.zeros(3 * lay.M) if mu is None else mu)


def _knot_guess(problem: Problem, lay: BandedLayout, targets, speed_scale=1.0) -> np.ndarray:
    """Banded unknowns of a C² planar curve through the waypoints, tangent to the
    headings (as :func:`_planar_guess`): knot positions on the curve, knot headings its
    tangent's angle plus, where the targets wind an extra 2πn on a segment, a smooth
    ramp 2πn·(10τ³ − 15τ⁴ + 6τ⁵) (added to ω and its derivatives too). The poses need not
    be consistent with (u, ω): the SQP closes the defects."""
    mesh = lay.mesh
    T = problem.times
    P = targets[:, :2]
    th = targets[:, 2]
    N = problem.num_segments
    chord = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.diff(T)
    s = np.empty(N + 1)
    s[0], s[-1] = problem.v0[0], problem.vT[0]
    for i in range(1, N):
        s[i] = speed_scale * 0.5 * (chord[i - 1] + chord[i])
    e = np.stack([np.cos(th), np.sin(th)], -1)
    en = np.stack([-np.sin(th), np.cos(th)], -1)
    acc = np.zeros((N + 1, 2))
    acc[0] = problem.v0[0] * problem.v0[2] * en[0]
    acc[-1] = problem.vT[0] * problem.vT[2] * en[-1]
    z = np.zeros(lay.nz)
    sl = lay.slots
    for i in range(N):
        k0, k1 = mesh.waypoint_knots[i], mesh.waypoint_knots[i + 1]
        hseg = T[i + 1] - T[i]
        s0 = s[i] if abs(s[i]) > 1e-9 else 1e-3 * chord[i]
        s1 = s[i + 1] if abs(s[i + 1]) > 1e-9 else 1e-3 * chord[i]
        ks = np.arange(k0, k1 + 1)
        tau = (mesh.knots[ks] - T[i]) / hseg
        Bq = hermite_basis(tau, np.full(tau.shape, hseg), order=2)
        B4 = _hermite_higher(tau, hseg)
        data = np.stack([P[i], s0 * e[i], acc[i], P[i + 1], s1 * e[i + 1], acc[i + 1]], 0)
        d0, d1, d2, d3, d4 = Bq[0] @ data, Bq[1] @ data, Bq[2] @ data, B4[0] @ data, B4[1] @ data
        sgn = np.sign(s0) if s0 != 0 else 1.0
        uu = sgn * np.linalg.norm(d1, axis=-1)
        old_err = np.seterr(all="ignore")
        cr = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
        dot = lambda a, b: np.sum(a * b, -1)  # noqa: E731
        u1 = dot(d1, d2) / uu
        u2 = (dot(d2, d2) + dot(d1, d3) - u1**2) / uu
        Nn, N1, N2 = cr(d1, d2), cr(d1, d3), cr(d2, d3) + cr(d1, d4)
        r = Nn / uu**2
        r1 = N1 / uu**2 - 2 * Nn * u1 / uu**3
        r2 = N2 / uu**2 - 4 * N1 * u1 / uu**3 - 2 * Nn * u2 / uu**3 + 6 * Nn * u1**2 / uu**4
        ang = np.unwrap(np.arctan2(sgn * d1[:, 1], sgn * d1[:, 0]))
        np.seterr(**old_err)
        if not np.all(np.isfinite([u1, u2, r, r1, r2])) or np.min(np.abs(uu)) < 1e-6 * (1 + chord[i]):
            dth = np.array([th[i], problem.v0[2] if i == 0 else (th[i + 1] - th[i]) / hseg, 0.0,
                            th[i + 1], problem.vT[2] if i == N - 1 else (th[i + 1] - th[i]) / hseg, 0.0])
            dsp = np.array([s[i], 0.0, 0.0, s[i + 1], 0.0, 0.0])
            uu, u1, u2 = Bq[0] @ dsp, Bq[1] @ dsp, Bq[2] @ dsp
            r, r1, r2 = Bq[1] @ dth, Bq[2] @ dth, B4[0] @ dth
            theta = Bq[0] @ dth
        else:
            ang = ang + th[i] - ang[0]
            n = ang[-1] - th[i + 1]  # extra turns the tangent does not make (a multiple of 2π)
            theta = ang - n * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
            r = r - n * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / hseg
            r1 = r1 - n * (60 * tau - 180 * tau**2 + 120 * tau**3) / hseg**2
            r2 = r2 - n * (60 - 360 * tau + 360 * tau**2) / hseg**3
        z[sl["p"][ks, 0]], z[sl["p"][ks, 1]], z[sl["p"][ks, 2]] = d0[:, 0], d0[:, 1], theta
        z[sl["u"][ks]], z[sl["u1"][ks]] = uu, u1
        z[sl["r"][ks]], z[sl["r1"][ks]] = r, r1
        z[sl["u2"][ks[1:]]], z[sl["r2"][ks[1:]]] = u2[1:], r2[1:]
        z[sl["u2r"][k0]], z[sl["r2r"][k0]] = u2[0], r2[0]
    wk = mesh.waypoint_knots
    z[sl["p"][wk]] = targets
    z[sl["u"][0]], z[sl["r"][0]] = problem.v0[0], problem.v0[2]
    z[sl["u"][-1]], z[sl["r"][-1]] = problem.vT[0], problem.vT[2]
    return z


def _banded_from_trajectory(lay: BandedLayout, traj, targets) -> np.ndarray:
    """Banded unknowns sampled from a trajectory (knot poses, one-sided Hermite data)."""
    mesh = lay.mesh
    z = np.zeros(lay.nz)
    sl = lay.slots
    t = mesh.knots
    eps = 1e-12 * max(1.0, abs(t[-1]))
    left = traj.state_arrays(np.clip(t - eps, t[0], t[-1]))
    right = traj.state_arrays(np.clip(t + eps, t[0], t[-1]))
    cur = traj.state_arrays(t)
    z[sl["p"][:, 0]], z[sl["p"][:, 1]], z[sl["p"][:, 2]] = cur["p"][:, 0], cur["p"][:, 1], cur["theta"]
    for name, key in (("u", "u"), ("r", "r")):
        z[sl[name]], z[sl[name + "1"]], z[sl[name + "2"]] = left[key][:, 0], left[key][:, 1], left[key][:, 2]
        z[sl[name + "2r"]] = np.where(sl[name + "2r"] != sl[name + "2"], right[key][:, 2], z[sl[name + "2r"]])
    pr = lay.problem
    z[sl["p"][mesh.waypoint_knots]] = targets
    z[sl["u"][0]], z[sl["r"][0]] = pr.v0[0], pr.v0[2]
    z[sl["u"][-1]], z[sl["r"][-1]] = pr.vT[0], pr.vT[2]
    return z


def _winding_targets(problem: Problem, windings) -> np.ndarray:
    targets = unicycle_targets(problem)
    if windings is not None:
        w = np.asarray(windings)
        if w.shape != (problem.num_segments,) or not np.all(np.isfinite(w)) or np.any(w != np.round(w)):
            raise ProblemError(
                f"windings: expected {problem.num_segments} integers (extra 2π turns of the heading per "
                f"segment), got {windings!r}")
        targets[1:, 2] += 2 * np.pi * np.cumsum(w)
    return targets


def solve_unicycle_direct(problem: Problem, dt: float = 0.01, tol: float = 1e-9, max_iter: int = 100,
                          verbose: bool = False, guess=None, windings=None) -> "UnicycleTrajectory":
    """The direct method for the unicycle, banded formulation (time linear in the knots).

    Unknowns per knot: the pose (x, y, θ) and the Hermite data (value, first and second
    derivative) of the forward speed u and the yaw rate ω (the second derivatives doubled at
    interior waypoints). Per knot interval a defect constraint x_{k+1} = x_k ∘ ∫ (u, 0, ω):
    θ_{k+1} = θ_k + ∫ω (exact), p_{k+1} = p_k + ∫ u e(θ) (8-point Gauss, the same rule as
    :func:`solve_unicycle_direct_dense`, in the interval's local frame). The cost, the
    obstacle terms at the quadrature points and the defects each couple two neighbouring
    knots, so the KKT system is block banded and is factorised by sparse LU; the
    discrete problem is the dense formulation's (same minimiser), solved with the same
    SQP strategy. The returned curve is evaluated from the left knot's pose, so its
    velocity is (u, 0, ω) at every t (vy ≡ 0) and the defects are at round-off.

    Args:
        dt: knot spacing [s] (each segment gets round(T_i/dt) ≥ 2 steps). Below 0.04 s the
            solve is two-level (coarse solve at dt = 0.04, then Newton on the fine mesh).
        tol: relative step tolerance.
        guess: optional UnicycleTrajectory to start from (its headings fix the windings).
        windings: per segment, extra 2π turns of the heading (integers; default 0: each
            segment turns the short way).

    Raises:
        ProblemError: not a Unicycle problem, bad dt, bad windings.
        SolverError: no collision-free start, no convergence, clearance lost.
    """
    t0 = time.perf_counter()
    check_unicycle_problem(problem)
    mesh = Mesh.build(problem.times, dt)
    targets = _winding_targets(problem, windings)
    lay = BandedLayout(problem, mesh)
    mu0 = None
    coarse = None
    if guess is not None:
        if not isinstance(guess, UnicycleTrajectory):
            raise ProblemError(f"guess: expected a UnicycleTrajectory, got {type(guess).__name__}")
        th_guess = guess.state_arrays(problem.times)["theta"]
        targets[:, 2] = targets[:, 2] + 2 * np.pi * np.round((th_guess - targets[:, 2]) / (2 * np.pi))
        z = _banded_from_trajectory(lay, guess, targets)
    elif dt < COARSE_DT and min(np.diff(problem.times)) >= 2 * COARSE_DT:
        # two levels: solve on a coarse mesh, then Newton on the fine one, started from the
        # coarse curve and its defect multipliers (costates: independent of the mesh)
        coarse = solve_unicycle_direct(problem, dt=COARSE_DT, tol=tol, max_iter=max_iter, verbose=verbose,
                                       windings=windings)
        z = _banded_from_trajectory(lay, coarse, targets)
        tm = mesh.knots[:-1] + 0.5 * mesh.h
        kc, _ = coarse.mesh.locate(tm)
        mu0 = coarse.info.notes["defect_multipliers"].reshape(-1, 3)[kc].reshape(-1)
    else:
        z = None
        for scale in (1.0, 0.7, 1.4, 0.5, 2.0):
            zc = _knot_guess(problem, lay, targets, scale)
            if _banded_evaluate(lay, zc).feasible:
                z = zc
                break
        if z is None:
            raise SolverError(
                "unicycle direct: could not build a collision-free initial guess (planar curves "
                "tangent to the waypoint headings all cross an obstacle); pass guess=",
                SolverDiagnostics(method="unicycle direct", message="no collision-free guess"),
            )
    z, info, mu = banded_sqp(lay, z, tol=tol, max_iter=max_iter, verbose=verbose, mu0=mu0)
    if coarse is not None:
        info.notes["coarse_level"] = {"dt": COARSE_DT, "iterations": coarse.info.iterations,
                                      "solve_time": coarse.info.solve_time}
    info.solve_time = time.perf_counter() - t0
    diag = SolverDiagnostics("unicycle direct", info.iterations, info.residual, info.cost_history)
    if not info.converged:
        diag.message = "not converged"
        raise SolverError(
            f"unicycle direct method did not converge (defect {info.notes['constraint_violation']:.2e}, "
            f"last step {info.notes['step']:.2e})", diag)
    info.notes["defect_multipliers"] = mu
    info.notes["windings"] = np.round((targets[1:, 2] - targets[:-1, 2]
                                       - wrap(problem.waypoints[1:, 2] - problem.waypoints[:-1, 2])) / (2 * np.pi)
                                      ).astype(int).tolist()
    traj = BandedUnicycleTrajectory(problem, lay, z, targets, info)
    if problem.obstacles:
        clr = traj.clearance()
        if np.any(clr <= 0):
            j = int(np.argmin(clr))
            raise SolverError(f"unicycle direct: trajectory touches obstacle {j} (clearance {clr[j]:.3g} m)", diag)
    return traj


class BandedUnicycleTrajectory(DirectUnicycleTrajectory):
    """The banded direct method's curve: piecewise quintic Hermite (u, ω); on [t_k, t],
    θ = θ_k + ∫ω exactly and p = p_k + ∫ u e(θ) by Gauss quadrature from the knot pose."""

    def __init__(self, problem, lay: BandedLayout, z, targets, info):
        self.problem = problem
        self.layout = lay
        self.mesh = lay.mesh
        self.z = np.asarray(z, float)
        self.targets = targets
        self.info = info
        self._times = lay.mesh.knots
        L = lay.local(self.z)
        self.Du = L[:, _LDU]
        self.Dr = L[:, _LDR]
        P = self.z[lay.slots["p"]]
        self.pK, self.thK = P[:, :2], P[:, 2]
        ev = _banded_evaluate(lay, self.z)
        self.cost = ev.cost
        self.cost_terms = ev.terms
        self.defects = ev.cons
        self._init_multiplier()
