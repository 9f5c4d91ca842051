"""Numpy twin of the constrained transcription's compiled kernels (the unicycle's former
banded formulation, kept independent): knot poses and Hermite (u, ω) data, one defect per
knot interval, cost by the 8-point Gauss rule; the cost, defects, gradient, defect Jacobian,
Gauss–Newton Hessian and exact Hessian of the Lagrangian, all assembled from 18×18 interval
blocks (sparse). Its local order per interval: p_k (2), θ_k, u data (6), ω data (6), p_{k+1}
(2), θ_{k+1}; its defects (θ, x, y).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import sparse

from planner.discretisation import Mesh
from planner.interpolation import _hermite_monomial_coeffs, hermite_basis
from planner.problem import Problem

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
def gauss_integration_matrix() -> np.ndarray:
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
        self.A = gauss_integration_matrix()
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
    cost, terms, feasible, fs = gauss_cost_terms(problem, wq, u, u1, r, r1, pn)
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


# ---- the necessary condition in the world frame (an independent check of the body formulas)
def potential_gradient_world(problem: Problem, p: np.ndarray) -> np.ndarray:
    """Σ_r ∇_p V_r at positions p (..., 2): V = τ/(|p − c|² − ρ²)."""
    g = np.zeros(np.shape(p))
    for ob in problem.obstacles:
        d = p - ob.center
        f = np.sum(d * d, axis=-1) - ob.radius**2
        g = g - (2 * ob.tau / f**2)[..., None] * d
    return g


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




# ---- the constrained transcription's curve -------------------------------------------------
def curve_reference(mesh: Mesh, X, V, A, S_left, S_right, t, derivatives: int = 1):
    """The numpy twin of :func:`planner.constraint.transcription.curve`."""
    t = np.asarray(t, float)
    shape = t.shape
    tf = t.reshape(-1)
    k, tau = mesh.locate(tf)
    h = mesh.h[k]
    D = np.stack([V[k], A[k], S_right[k], V[k + 1], A[k + 1], S_left[k + 1]], axis=-1)  # (T, 3, 6)
    B = hermite_basis(tau, h, order=max(derivatives, 1))
    ders = [np.einsum("tj,tij->ti", B[d], D) for d in range(derivatives + 1)]
    th = X[k, 2] + np.einsum("tj,tj->t", integrated_basis(tau, h), D[:, 2])
    sub = tau[:, None] * GTAU[None, :]  # Gauss nodes of [t_k, t], local τ
    Bs = hermite_basis(sub, h[:, None], order=0)[0]  # (T, G, 6)
    vs = np.einsum("tgj,tij->tgi", Bs, D[:, :2])
    ths = X[k, 2][:, None] + np.einsum("tgj,tj->tg", integrated_basis(sub, h[:, None]), D[:, 2])
    c, s = np.cos(ths), np.sin(ths)
    wts = (tau * h)[:, None] * GW[None, :]
    px = X[k, 0] + np.sum(wts * (c * vs[..., 0] - s * vs[..., 1]), axis=-1)
    py = X[k, 1] + np.sum(wts * (s * vs[..., 0] + c * vs[..., 1]), axis=-1)
    x = np.stack([px, py, th], axis=-1)
    return (x.reshape(shape + (3,)),) + tuple(d.reshape(shape + (3,)) for d in ders)
