"""The constrained necessary condition E = Y λ' + S(v) λ, its multiplier and residual.

For variations x → x·Exp(εη) (δv = η' + [v, η]), stationarity of ∫ (L + λ·Cv) dt with
δJ = ∫ ⟨E, η⟩ dt,

    E = D⁴x + R(D²x, v)v − σ D²x + ½ Σ grad V_r,

gives (Theorem 4.1 / Corollary 4.4 of the paper, derived here from the first variation)

    E = Y λ' + S(v) λ,   Y = 𝕀⁻¹Cᵀ,   S(v) = −𝕀⁻¹ ad_vᵀ Cᵀ,   ⟨S(u), z⟩ = −C[u, z]

(the paper's 𝔖 has the opposite sign: its λ is −λ here). For the unicycle (C = e^y,
𝕀 = diag(m, m, J), v = (u, 0, ω)): Y = (0, 1/m, 0), S(v) = (−ω/m, 0, u/J), so
E = (−λω/m, λ'/m, λu/J): the lateral component gives λ', the others λ.

:func:`residual_data` (the certificate of :func:`planner.certify` on such a space) checks
this from a trajectory's derivatives only, independently of the solver.
"""

from __future__ import annotations

import numpy as np

from ..obstacles import potential_gradient_at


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


def potential_gradient(problem, x, t=None) -> np.ndarray:
    """Σ_r grad V_r = 𝕀⁻¹ Σ dV_r in body coordinates at points x (at times t since T_0 for
    moving obstacles), batched (:func:`planner.obstacles.potential_gradient_at`)."""
    return potential_gradient_at(problem.space, problem.obstacles, x, t)


def body_residual(problem, x, v, v1, v2, v3, t=None) -> np.ndarray:
    """E = D⁴x + R(D²x, v)v − σ D²x + ½ Σ grad V_r(x, t), body coordinates, batched (``t``:
    the points' times since T_0, for moving obstacles)."""
    metric = problem.space.metric
    w2, _, w4 = covariant_derivatives(metric, v, v1, v2, v3)
    E = w4 - problem.sigma * w2
    if np.any(metric.curvature_tensor):
        E = E + metric.curvature(w2, v, v)
    if problem.obstacles:
        E = E + 0.5 * potential_gradient(problem, x, t)
    return E


def multiplier_least_squares(space, E: np.ndarray, v: np.ndarray) -> np.ndarray:
    """λ minimising ‖E_⊥ − λ S(v)‖ (metric norm) over the components normal to Y:
    λ = ⟨E, S(v)⟩/⟨S(v), S(v)⟩ (one constraint; S(v) ⟂ Y). NaN where S(v) = 0."""
    con = space.velocity_constraint
    S = con.tensor(space.metric, v)[..., 0]
    num = space.metric.inner(E, S)
    den = space.metric.inner(S, S)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def _lateral(traj, t):
    """(E_c / Y_c, ⟨E, S⟩, ⟨S, S⟩) at times t: the constrained component of E over that of
    Y (= λ' where S_c ≡ 0, as on SE(2)), and the normal products."""
    space = traj.space
    con = space.velocity_constraint
    i = con.indices[0]
    Y = con.field(space.metric)[:, 0]
    x = traj.points(t)
    v, v1, v2, v3 = traj.derivatives(t)
    E = body_residual(traj.problem, x, v, v1, v2, v3, np.asarray(t) - traj.problem.times[0])
    S = con.tensor(space.metric, v)[..., 0]
    return E[..., i] / Y[i], space.metric.inner(E, S), space.metric.inner(S, S)


def multiplier_fit(traj):
    """λ(t) of a trajectory on a space with one velocity constraint: on segment i,
    λ = c_i + ∫_{T_i}^t E_c/Y_c (the constrained component, λ' = E_c/Y_c), with c_i the
    |S(v)|²-weighted least-squares fit of the pointwise estimate ⟨E, S⟩/⟨S, S⟩ from the
    normal components; NaN on a segment where S(v) ≡ 0. Returns a function of t."""
    mesh = traj.mesh
    gx, gw = np.polynomial.legendre.leggauss(8)
    gt, gw = 0.5 * (gx + 1), 0.5 * gw
    tq = mesh.knots[:-1, None] + mesh.h[:, None] * gt[None, :]
    wq = mesh.h[:, None] * gw[None, :]
    Ey, ES, SS = _lateral(traj, tq)
    full = np.sum(wq * Ey, axis=1)
    lamK = np.concatenate([[0.0], np.cumsum(full)])  # ∫_{t_0}^{t_k} E_c/Y_c
    # ∫_{t_k}^{t_q} by the Gauss rule on [t_k, t_q]
    sub = mesh.knots[:-1, None, None] + (mesh.h[:, None] * gt[None, :])[..., None] * gt[None, None, :]
    loc = np.sum((mesh.h[:, None] * gt[None, :])[..., None] * gw[None, None, :] * _lateral(traj, sub)[0], axis=-1)
    Iq = lamK[:-1, None] + loc
    seg = mesh.segment_of_interval
    wk = mesh.waypoint_knots
    N = traj.problem.num_segments
    cst = np.zeros(N)
    for i in range(N):
        sel = seg == i
        den = np.sum(wq[sel] * SS[sel])
        cst[i] = np.sum(wq[sel] * (ES[sel] - (Iq[sel] - lamK[wk[i]]) * SS[sel])) / den if den > 1e-300 else np.nan

    def lam(t):
        t = np.asarray(t, float)
        shape = t.shape
        tf = t.reshape(-1)
        k, tau = mesh.locate(tf)
        s = tau * mesh.h[k]
        nodes = tf[:, None] - s[:, None] * (1 - gt[None, :])  # Gauss nodes of [t_k, t]
        Ey_ = _lateral(traj, nodes)[0]
        sg = seg[k]
        out = cst[sg] + lamK[k] - lamK[wk[sg]] + np.sum(s[:, None] * gw * Ey_, axis=1)
        return out.reshape(shape)

    return lam


def curve_energy(traj, max_step: float = 0.005) -> tuple[float, dict]:
    """J of a trajectory's own curve and its terms, by 16-point Gauss quadrature on
    sub-intervals of at most ``max_step`` [s] (split at the waypoints and knots)."""
    pr = traj.problem
    sp = pr.space
    x, gw = np.polynomial.legendre.leggauss(16)
    edges = np.linspace(traj.t0, traj.tf, max(2, int(np.ceil((traj.tf - traj.t0) / max_step))) + 1)
    edges = np.union1d(edges, traj.times)
    a, b = edges[:-1, None], edges[1:, None]
    t = 0.5 * (a + b) + 0.5 * (b - a) * x
    wt = 0.5 * (b - a) * gw
    X, v, _, w2 = traj.state(t)
    terms = {
        "acceleration": 0.5 * float(np.sum(wt * sp.metric.inner(w2, w2))),
        "velocity": 0.5 * pr.sigma * float(np.sum(wt * sp.metric.inner(v, v))),
    }
    for j, ob in enumerate(pr.obstacles):
        terms[f"obstacle {j}"] = 0.5 * float(np.sum(wt * ob.value(sp, X, t - pr.times[0])))
    return float(sum(terms.values())), terms


def _sample_times(traj, a, b, per_interval=4):
    """Gauss points of the trajectory's knot intervals inside [a, b] (away from knots,
    where the third derivatives of a piecewise-polynomial velocity may jump)."""
    kn = np.asarray(traj.times, float)
    kn = np.union1d(kn[(kn > a) & (kn < b)], [a, b])
    x, _ = np.polynomial.legendre.leggauss(per_interval)
    lo, hi = kn[:-1, None], kn[1:, None]
    return (0.5 * (lo + hi) + 0.5 * (hi - lo) * x).reshape(-1), float(np.min(np.diff(kn)))


def _pointwise(problem, traj, t):
    x = traj.points(t)
    v, v1, v2, v3 = traj.derivatives(t)
    E = body_residual(problem, x, v, v1, v2, v3, np.asarray(t) - problem.times[0])
    return E, v, multiplier_least_squares(problem.space, E, v)


def body_velocity_fd(traj, t, step: float = 1e-4) -> np.ndarray:
    """Body velocity from the points alone: 4th-order central differences of
    d(s) = x(t) ⊖ x(t + s), at times t kept 2·step inside the time range."""
    space = traj.space
    t = np.clip(np.asarray(t, float), traj.t0 + 2 * step, traj.tf - 2 * step)
    x = traj.points(t)
    d = {j: space.difference(x, space.nearest_representative(traj.points(t + j * step), x)) for j in (-2, -1, 1, 2)}
    return (8 * (d[1] - d[-1]) - (d[2] - d[-2])) / (12 * step)


def residual_data(problem, traj, per_interval: int = 4) -> dict:
    """Residual of E = Y λ' + S(v) λ on each segment, from the trajectory's derivatives only
    (v up to v''' and the points), independently of the solver.

    At Gauss points of every knot interval: E (:func:`body_residual`), λ the pointwise
    least-squares fit of the normal components (:func:`multiplier_least_squares`), λ' its
    4th-order central difference (step 1e-3 × the shortest knot interval, inside the
    interval); the residual is ‖E − Yλ' − S(v)λ‖ (metric norm), absolute and relative to
    max(1, max ‖E‖). The constraint violation is max |C v| at 1 kHz with v the body velocity
    from 4th-order differences of the points (step 1e-4 s), ``vy_max`` that of the
    returned velocities.

    Returns:
        dict: ``segments`` (per segment: residual, relative, lambda_range, degenerate),
        ``max_residual``, ``max_relative``, ``constraint_violation``, ``vy_max``,
        ``waypoint_error``, ``end_velocity_error``, ``lambda_gap`` (max |λ_fit −
        traj.multiplier|).
    """
    space = problem.space
    con = space.velocity_constraint
    Y = con.field(space.metric)[:, 0]
    out = []
    lam_gap = 0.0
    for i in range(problem.num_segments):
        a, b = problem.times[i], problem.times[i + 1]
        t, hmin = _sample_times(traj, a, b, per_interval)
        E, v, lam = _pointwise(problem, traj, t)
        S = con.tensor(space.metric, v)[..., 0]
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
        if hasattr(traj, "multiplier"):
            lt = traj.multiplier(t)
            if np.all(np.isfinite(lt[ok])):
                lam_gap = max(lam_gap, float(np.max(np.abs(lt[ok] - lam[ok]))))
        out.append({"segment": i, "residual": float(np.max(rn[ok])), "relative": float(np.max(rn[ok])) / scale,
                    "lambda_range": (float(np.nanmin(lam)), float(np.nanmax(lam))), "degenerate": False})
    n = int(np.floor((traj.tf - traj.t0) * 1000 + 1e-9)) + 1
    t1k = traj.t0 + np.arange(n) / 1000.0
    vfd = body_velocity_fd(traj, t1k)
    v = traj.state(t1k)[1]
    segs = [o for o in out if not o["degenerate"]]
    e0, e1 = traj.end_velocity_errors()
    return {
        "segments": out,
        "max_residual": max((o["residual"] for o in segs), default=float("nan")),
        "max_relative": max((o["relative"] for o in segs), default=float("nan")),
        "constraint_violation": float(np.max(con.violation(vfd))),
        "vy_max": float(np.max(con.violation(v))),
        "waypoint_error": float(np.max(traj.waypoint_errors())),
        "end_velocity_error": max(e0, e1),
        "lambda_gap": lam_gap,
    }
