"""The unicycle's constrained necessary condition: E, the multiplier λ, the certificate.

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

:func:`unicycle_residual` is the solver-independent certificate: the residual of
E = λ'Y + λS(v) from a trajectory's derivatives only.
"""

from __future__ import annotations

import numpy as np

from ..problem import Problem
from .space import Unicycle


def potential_gradient_world(problem: Problem, p: np.ndarray) -> np.ndarray:
    """Σ_r ∇_p V_r at positions p (..., 2): V = τ/(|p − c|² − ρ²)."""
    g = np.zeros(np.shape(p))
    for ob in problem.obstacles:
        d = p - ob.center
        f = np.sum(d * d, axis=-1) - ob.radius**2
        g = g - (2 * ob.tau / f**2)[..., None] * d
    return g


def body_potential_gradient(problem: Problem, p: np.ndarray, th: np.ndarray) -> np.ndarray:
    """grad V = 𝕀⁻¹ dV in body coordinates, (..., 3)."""
    gw = potential_gradient_world(problem, p)
    c, s = np.cos(th), np.sin(th)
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
