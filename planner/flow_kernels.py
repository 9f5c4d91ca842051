"""Compiled (numba) RKMK4 flow of the necessary conditions, and the shooting method's
finite-difference flow Jacobians built on it.

They compute exactly what the numpy reference in :mod:`planner.integrators` computes
(:func:`~planner.integrators.flow`, the tests compare the two to rounding), state by state
in one pass instead of as batched array operations on thousands of stacked states. The
group operations are those of :mod:`planner.kernels` (flat points, closed forms, the same
Taylor thresholds as :mod:`planner.groups`); the connection and the curvature are read from
the metric's tensors as coordinate lists (:func:`planner.compiled.space_constants`).

Mathematics (state x ∈ G, z = (v, w₂, w₃) ∈ 𝔤³ in body coordinates, see
:mod:`planner.integrators`):

    x'  = x·v
    v'  = w₂ − ∇_v v
    w₂' = w₃ − ∇_v w₂
    w₃' = −∇_v w₃ − R(w₂, v) v + σ w₂ − ½ 𝕀⁻¹ Σ_r dV_r(x)

with ∇_u w = Σ u_i w_j Γ[i, j, :], R(w₂, v) v = Σ (w₂)_i v_j v_l Rt[i, j, l, :], and the
obstacle differentials dV = −τ df / f² (Sphere: f = |p − c|² − ρ², df = 2 (p − c)ᵀ P;
ForbiddenOrientation: f = |φ|² − ρ², φ = Log(QᵀR), df = 2φ on the rotation coordinates).
One RKMK4 step of size h from (x, z):

    Θ₁ = 0,        K₁ = v,                 L₁ = f(x, z)
    Θ₂ = ½h K₁,    z₂ = z + ½h L₁,         K₂ = dexp⁻¹_{−Θ₂}(v₂),  L₂ = f(x·Exp(Θ₂), z₂)
    Θ₃ = ½h K₂,    z₃ = z + ½h L₂,         K₃ = dexp⁻¹_{−Θ₃}(v₃),  L₃ = f(x·Exp(Θ₃), z₃)
    Θ₄ = h K₃,     z₄ = z + h L₃,          K₄ = dexp⁻¹_{−Θ₄}(v₄),  L₄ = f(x·Exp(Θ₄), z₄)
    x ← x·Exp(h/6 (K₁ + 2K₂ + 2K₃ + K₄)),   z ← z + h/6 (L₁ + 2L₂ + 2L₃ + L₄)

with dexp⁻¹_{−Θ}(u) = u + ½[Θ, u] + (1/12)[Θ, [Θ, u]] (truncated after the second bracket,
as :func:`planner.integrators._dexpinv`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import kernels
from .kernels import (_COUNT, _F1, _F2, _F3, _G, _I1, _I2, _claim, _compose, _dim, _done, _exp, _f8, _finish, _i8,
                      _lie_bracket, _log_rel, _open_gate, _orientation_log, _position)

SPHERE, ORIENTATION = 0, 1
_HELPER = {"error_model": "numpy"}
_ENTRY = {"cache": True, "nogil": True, "error_model": "numpy"}


# ---------------------------------------------------------------------------------------
# the vector field and one state's flow
# ---------------------------------------------------------------------------------------
@njit(**_HELPER)
def _field(se3, so3, se2, x, z, t, gi, gv, ri, rv, iinv, sigma, okind, opos, centers, cvel, r2, taus, Qs, rho2,
           otaus, out, g3, curv, dV, p, d, P, work, phi):
    """out = z' = (v', w₂', w₃') of the necessary conditions at (x, z) at time t (since
    T_0), z and out flat (v, w₂, w₃) of length 3n. (gi, gv): Γ[i, j, :] = ∇_{e_i} e_j as a
    coordinate list; (ri, rv): Rt[i, j, l, :] = R(e_i, e_j) e_l; iinv = 𝕀⁻¹. The obstacles
    are taken in the problem's order: okind[r] (SPHERE / ORIENTATION) and opos[r] (row in
    the sphere arrays (centers, cvel, r2, taus) or the forbidden-orientation arrays (Qs,
    rho2, otaus)); sphere s is centred at centers[s] + t cvel[s] (a moving sphere's
    c + ċ t, :meth:`planner.obstacles.Sphere.center_at`; cvel = 0 for a static one).
    Scratch: g3 (3, n), curv, dV (n), p, d, P (position, p − c and dp/dη), work (≥ 9), phi (3)."""
    n = _dim(se3, so3, se2, iinv)
    # ∇_v v, ∇_v w₂, ∇_v w₃
    for c in range(3):
        for k in range(n):
            g3[c, k] = 0.0
    for e in range(gv.shape[0]):
        i, j, k = gi[e, 0], gi[e, 1], gi[e, 2]
        a = z[i] * gv[e]
        g3[0, k] += a * z[j]
        g3[1, k] += a * z[n + j]
        g3[2, k] += a * z[2 * n + j]
    # R(w₂, v) v
    for k in range(n):
        curv[k] = 0.0
    for e in range(rv.shape[0]):
        i, j, l, k = ri[e, 0], ri[e, 1], ri[e, 2], ri[e, 3]
        curv[k] += (z[j] * z[l] * rv[e]) * z[n + i]
    for k in range(n):
        out[k] = z[n + k] - g3[0, k]
        out[n + k] = z[2 * n + k] - g3[1, k]
        out[2 * n + k] = (-g3[2, k] - curv[k]) + sigma * z[n + k]
    O = okind.shape[0]
    if O == 0:
        return
    # Σ_r dV_r(x) = Σ −τ df / f², then −½ 𝕀⁻¹ of it
    for k in range(n):
        dV[k] = 0.0
    have_p = False
    r_rot = 3 if se3 is not None else 0
    for r in range(O):
        s = opos[r]
        if okind[r] == SPHERE:
            if not have_p:
                _position(se3, so3, se2, x, p, P)
                have_p = True
            pd = centers.shape[1]
            f = 0.0
            for i in range(pd):
                di = p[i] - (centers[s, i] + t * cvel[s, i])
                d[i] = di
                f += di * di
            f -= r2[s]
            f2 = f * f
            for j in range(n):
                dfj = 0.0
                for i in range(pd):
                    dfj += d[i] * P[i, j]
                dV[j] += (-taus[s] * (2.0 * dfj)) / f2
        else:
            _orientation_log(se3, so3, se2, x, Qs[s], work, phi)
            f = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] - rho2[s]
            f2 = f * f
            for i in range(3):
                dV[r_rot + i] += (-otaus[s] * (2.0 * phi[i])) / f2
    for k in range(n):
        g = 0.0
        for j in range(n):
            g += dV[j] * iinv[k, j]
        out[2 * n + k] -= 0.5 * g


@njit(**_HELPER)
def _dexpinv(se3, so3, se2, theta, u, out, b1, b2):
    """out = dexp⁻¹_{−Θ}(u) ≈ u + ½[Θ, u] + (1/12)[Θ, [Θ, u]] (b1, b2: scratch)."""
    _lie_bracket(se3, so3, se2, theta, u, b1)
    _lie_bracket(se3, so3, se2, theta, b1, b2)
    for i in range(u.shape[0]):
        out[i] = u[i] + 0.5 * b1[i] + (1.0 / 12.0) * b2[i]


@njit(**_HELPER)
def _flow_state(se3, so3, se2, x0, z0, h, t0, steps, gi, gv, ri, rv, iinv, sigma, okind, opos, centers, cvel, r2,
                taus, Qs, rho2, otaus, xo, zo, xs, xe, zs, th, K, L, b1, b2, g3, curv, dV, p, d, P, work, phi):
    """(xo, zo) = the flow of ``steps`` RKMK4 steps of size h from (x0, z0) (flat point,
    flat z of length 3n; xo, zo distinct from the inputs), starting at time t0 (since T_0;
    step i at t0 + i h, its stages at that time, + h/2, + h/2, + h, as
    :func:`planner.integrators.rkmk4_step`). The rest is scratch."""
    n = _dim(se3, so3, se2, iinv)
    m3 = 3 * n
    for i in range(x0.shape[0]):
        xo[i] = x0[i]
    for i in range(m3):
        zo[i] = z0[i]
    hh = 0.5 * h
    h6 = h / 6.0
    for step in range(steps):
        ts = t0 + step * h
        _field(se3, so3, se2, xo, zo, ts, gi, gv, ri, rv, iinv, sigma, okind, opos, centers, cvel, r2, taus, Qs,
               rho2, otaus, L[0], g3, curv, dV, p, d, P, work, phi)
        for i in range(n):
            K[0, i] = zo[i]
        for st in range(1, 4):
            c = hh if st < 3 else h
            tk = ts + c
            for i in range(n):
                th[i] = c * K[st - 1, i]
            for i in range(m3):
                zs[i] = zo[i] + c * L[st - 1, i]
            _exp(se3, so3, se2, th, xe)
            _compose(se3, so3, se2, xo, xe, xs)
            _dexpinv(se3, so3, se2, th, zs[:n], K[st], b1, b2)
            _field(se3, so3, se2, xs, zs, tk, gi, gv, ri, rv, iinv, sigma, okind, opos, centers, cvel, r2, taus,
                   Qs, rho2, otaus, L[st], g3, curv, dV, p, d, P, work, phi)
        for i in range(n):
            th[i] = h6 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        _exp(se3, so3, se2, th, xe)
        _compose(se3, so3, se2, xo, xe, xs)
        for i in range(xo.shape[0]):
            xo[i] = xs[i]
        for i in range(m3):
            zo[i] = zo[i] + h6 * (L[0, i] + 2.0 * L[1, i] + 2.0 * L[2, i] + L[3, i])


@njit(**_HELPER)
def _scratch(Pn, n, pd):
    """Work arrays of :func:`_flow_state` for points of Pn floats, dimension n and
    position dimension pd."""
    return (np.empty(Pn), np.empty(Pn), np.empty(3 * n), np.empty(n), np.empty((4, n)), np.empty((4, 3 * n)),
            np.empty(n), np.empty(n), np.empty((3, n)), np.empty(n), np.empty(n), np.empty(max(pd, 1)),
            np.empty(max(pd, 1)), np.empty((max(pd, 1), n)), np.empty(16), np.empty(3))


# ---------------------------------------------------------------------------------------
# batched flow
# ---------------------------------------------------------------------------------------
@njit(**_ENTRY)
def flow(counter, nchunk, gate, se3, so3, se2, X, Z, h, T0, steps, gi, gv, ri, rv, iinv, sigma, okind, opos, centers,
         cvel, r2, taus, Qs, rho2, otaus, Xo, Zo):
    """(Xo[b], Zo[b]) = ``steps`` RKMK4 steps of size h[b] from (X[b], Z[b]) at the time
    T0[b] (since T_0: the moving spheres' centres, see :func:`_field`) for every
    state b of the chunks this call claims (:func:`planner.kernels.run_chunks`): X (B,
    point floats) flat points, Z (B, 3n) flat (v, w₂, w₃). The group helpers of
    :mod:`planner.kernels` count references to the arrays they are given (atomic
    operations), so they only see this call's own work arrays, never rows of the arrays
    shared between threads."""
    _open_gate(counter, gate)
    B = X.shape[0]
    n = _dim(se3, so3, se2, iinv)
    Pn = X.shape[1]
    xs, xe, zs, th, K, L, br1, br2, g3, curv, dV, p, d, P, work, phi = _scratch(Pn, n, centers.shape[1])
    Ql = Qs.copy()
    x0 = np.empty(Pn)
    z0 = np.empty(3 * n)
    x1 = np.empty(Pn)
    z1 = np.empty(3 * n)
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        for b in range(c * B // nchunk, (c + 1) * B // nchunk):
            for i in range(Pn):
                x0[i] = X[b, i]
            for i in range(3 * n):
                z0[i] = Z[b, i]
            _flow_state(se3, so3, se2, x0, z0, h[b], T0[b], steps, gi, gv, ri, rv, iinv, sigma, okind, opos,
                        centers, cvel, r2, taus, Ql, rho2, otaus, x1, z1, xs, xe, zs, th, K, L, br1, br2, g3, curv,
                        dV, p, d, P, work, phi)
            for i in range(Pn):
                Xo[b, i] = x1[i]
            for i in range(3 * n):
                Zo[b, i] = z1[i]
        _finish(counter)
    return _done(counter)


# ---------------------------------------------------------------------------------------
# finite-difference flow Jacobians of the shooting defects
# ---------------------------------------------------------------------------------------
@njit(**_ENTRY)
def fd_jacobian(counter, nchunk, gate, se3, so3, se2, X, Z, h, T0, steps, eps, gi, gv, ri, rv, iinv, sigma, okind,
                opos, centers, cvel, r2, taus, Qs, rho2, otaus, A):
    """Central-difference Jacobians of the shooting defects of every interval m in its
    left node s_m = (x_m, z_m) (X (M+1, point floats), Z (M+1, 3n) flat, h (M,) RKMK4 step
    sizes, T0 (M,) the intervals' start times since T_0, eps (M, 4n)):

        A[m, :, j] = (D_m(s_m ⊕ ε_mj e_j) − D_m(s_m ⊕ −ε_mj e_j)) / (2ε_mj),
        D_m(x, z) = (Log(Φ_x(x, z)⁻¹ x_{m+1}), z_{m+1} − Φ_z(x, z)),

    Φ the flow of ``steps`` RKMK4 steps of size h[m] from the time T0[m], x ⊕ δ e_j = x·Exp(δ e_j) for j < n and
    z + δ e_{j−n} otherwise (as :meth:`planner.shooting._Shooting.jacobian`). A (M, 4n, 4n)
    is indexed (interval, defect row, column). The (interval, column) pairs t = m·4n + j
    are split into chunks; this call evaluates those it claims (the group helpers only
    see its own arrays, see :func:`flow`)."""
    _open_gate(counter, gate)
    M = h.shape[0]
    n = _dim(se3, so3, se2, iinv)
    b = 4 * n
    T = M * b
    Pn = X.shape[1]
    xs, xe, zs, th, K, L, br1, br2, g3, curv, dV, p, d, P, work, phi = _scratch(Pn, n, centers.shape[1])
    Ql = Qs.copy()
    xi = np.zeros(n)
    x0 = np.empty(Pn)
    x1 = np.empty(Pn)
    xp = np.empty(Pn)
    zp = np.empty(3 * n)
    y = np.empty(Pn)
    zf = np.empty(3 * n)
    dx = np.empty(n)
    D = np.empty((2, b))
    m_loaded = -1
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        for t in range(c * T // nchunk, (c + 1) * T // nchunk):
            m = t // b
            j = t - m * b
            if m != m_loaded:
                for i in range(Pn):
                    x0[i] = X[m, i]
                    x1[i] = X[m + 1, i]
                m_loaded = m
            for sg in range(2):
                dj = eps[m, j] if sg == 0 else -eps[m, j]
                for i in range(3 * n):
                    zp[i] = Z[m, i]
                if j < n:
                    xi[j] = dj
                    _exp(se3, so3, se2, xi, xe)
                    xi[j] = 0.0
                    _compose(se3, so3, se2, x0, xe, xp)
                else:
                    for i in range(Pn):
                        xp[i] = x0[i]
                    zp[j - n] += dj
                _flow_state(se3, so3, se2, xp, zp, h[m], T0[m], steps, gi, gv, ri, rv, iinv, sigma, okind, opos,
                            centers, cvel, r2, taus, Ql, rho2, otaus, y, zf, xs, xe, zs, th, K, L, br1, br2, g3,
                            curv, dV, p, d, P, work, phi)
                _log_rel(se3, so3, se2, y, x1, dx, work)
                for i in range(n):
                    D[sg, i] = dx[i]
                for i in range(3 * n):
                    D[sg, n + i] = Z[m + 1, i] - zf[i]
            e2 = 2.0 * eps[m, j]
            for r in range(b):
                A[m, r, j] = (D[0, r] - D[1, r]) / e2
        _finish(counter)
    return _done(counter)


#: the one signature of each kernel (group markers at ``_G``, see planner.kernels.SIGNATURES)
_OBS = (_I1, _I1, _F2, _F2, _F1, _F1, _F2, _F1, _F1)  # okind, opos, centers, cvel, r2, taus, Qs, rho2, otaus
_TENSORS = (_I2, _F1, _I2, _F1, _F2, _f8)  # gi, gv, ri, rv, iinv, sigma
SIGNATURES = {
    "flow": _COUNT + (_G, _F2, _F2, _F1, _F1, _i8) + _TENSORS + _OBS + (_F2, _F2),
    "fd_jacobian": _COUNT + (_G, _F2, _F2, _F1, _F1, _i8, _F2) + _TENSORS + _OBS + (_F3,),
}
# the kernels' compile costs are planner.kernels.FLOW_KERNELS (declared there: a background
# build compiles them with the direct method's)
#: estimated serial time [µs] of one RKMK4 step of one state (the thread choice)
COST_STEP_US = 0.5


# ---------------------------------------------------------------------------------------
# dispatch helpers (Python)
# ---------------------------------------------------------------------------------------
def moves_linearly(ob) -> bool:
    """True if the obstacle's centre moves as c + ċ t (a :class:`planner.Sphere` with a
    ``velocity`` whose ``center_at`` is Sphere's own), what the flow kernels compute."""
    from .obstacles import Sphere

    return isinstance(ob, Sphere) and type(ob).center_at is Sphere.center_at


def supports(problem) -> bool:
    """True if the flow kernels take the problem: :func:`planner.compiled.supports` it, or
    it would with its moving obstacles held still and they all move linearly
    (:func:`moves_linearly`: the kernels place sphere s at c_s + ċ_s t at each RKMK4
    stage). Other moving obstacles keep the numpy flow."""
    from . import compiled

    if not (compiled.supports_space(problem.space)
            and compiled.kernels_available(compiled.kernel_id(problem.space), "flow")):
        return False  # no kernels for the group, or a background build compiles them
    if not problem.obstacles or not any(ob.moving for ob in problem.obstacles):
        return compiled.supports(problem)
    rot = compiled.kernel_id(problem.space) in (kernels.SO3, kernels.SE3)
    for ob in problem.obstacles:
        kind = getattr(ob, "kernel_kind", None)
        if kind == "sphere":
            if ob.moving and not moves_linearly(ob):
                return False
        elif not (kind == "orientation" and rot and not ob.moving):
            return False
    return True


class FlowConstants:
    """What the flow kernels read of a problem: the space's tensors (coordinate lists, from
    :func:`planner.compiled.space_constants`), 𝕀⁻¹, and the obstacles in the problem's order
    (kind and row in :func:`planner.compiled.obstacle_arrays`; the spheres' velocities ċ
    in the same rows, zero for static ones: the centre at t is c + ċ t)."""

    def __init__(self, problem):
        from . import compiled

        space = problem.space
        k = compiled.space_constants(space)
        ob = compiled.obstacle_arrays(problem)
        self.gid = k.gid
        self.marks = k.marks
        self.tensors = (k.gi, k.gv, k.ri, k.rv, compiled.kernel_array(space.metric.inertia_inv))
        count = len(problem.obstacles)
        okind = np.empty(count, dtype=np.int64)
        opos = np.empty(count, dtype=np.int64)
        okind[ob.sidx] = SPHERE
        opos[ob.sidx] = np.arange(ob.sidx.size)
        okind[ob.oidx] = ORIENTATION
        opos[ob.oidx] = np.arange(ob.oidx.size)
        still = np.zeros_like(ob.centers)
        cvel = still.copy()
        for row, j in enumerate(ob.sidx):
            if problem.obstacles[j].moving:
                cvel[row] = problem.obstacles[j].velocity
        self.obstacles = (okind, opos, ob.centers, cvel, ob.r2, ob.taus, ob.Qs, ob.rho2, ob.otaus)
        self._still = (okind, opos, ob.centers, still, ob.r2, ob.taus, ob.Qs, ob.rho2, ob.otaus)
        self.sigma = float(problem.sigma)

    def args(self, timed: bool = True):
        """The kernels' tensor and obstacle arguments; ``timed`` False: the spheres held at
        their centres c (as :func:`planner.integrators.flow_reference` without start times)."""
        return self.tensors + (self.sigma,) + (self.obstacles if timed else self._still)


_READY: set = set()


def flow_constants(problem) -> FlowConstants:
    """The problem's :class:`FlowConstants` (kept with it: :meth:`Problem.derived`), its
    group's flow kernels ready (:func:`planner.kernels.prepare`: compiled on first use)."""
    c = problem.derived("flow constants", FlowConstants)
    if c.gid not in _READY:
        from . import compiled

        name = f"the shooting method's kernels for {compiled._GROUP_NAMES[c.gid]}"
        if kernels.prepare(kernels.FLOW_KERNELS, c.gid, name):
            compiled.COMPILING = True
        _READY.add(c.gid)
    return c


def compiled_flow(problem, x, z, duration, steps: int, start=None):
    """The compiled :func:`planner.integrators.flow`: ``steps`` RKMK4 steps over
    ``duration`` (scalar or batched) from the states (x, z) at the times ``start`` [s since
    T_0] (scalar or batched; None: the spheres at their centres c), broadcast as numpy would."""
    space = problem.space
    ps = space.point_shape
    n = space.dim
    x = np.asarray(x, dtype=float)
    z = np.asarray(z, dtype=float)
    h = np.asarray(duration, dtype=float) / steps
    s0 = np.zeros(()) if start is None else np.asarray(start, dtype=float)
    batch = np.broadcast_shapes(x.shape[: x.ndim - len(ps)], z.shape[:-2], h.shape, s0.shape)
    B = int(np.prod(batch))
    Pn = int(np.prod(ps))
    X = np.array(np.broadcast_to(x, batch + ps).reshape(B, Pn))  # copies: writeable, C order
    Z = np.array(np.broadcast_to(z, batch + (3, n)).reshape(B, 3 * n))
    H = np.array(np.broadcast_to(h, batch).reshape(B))
    T0 = np.array(np.broadcast_to(s0, batch).reshape(B))
    Xo = np.empty((B, Pn))
    Zo = np.empty((B, 3 * n))
    c = flow_constants(problem)
    threads = kernels.thread_count(B * int(steps) * COST_STEP_US * (1 + len(problem.obstacles)))
    kernels.run_chunks(flow, kernels.chunk_count(B, 2),
                       (*c.marks, X, Z, H, T0, int(steps), *c.args(start is not None), Xo, Zo), threads)
    return Xo.reshape(batch + ps), Zo.reshape(batch + (3, n))


def shooting_jacobian_blocks(problem, X, Z, durations, steps: int, eps, starts=None):
    """The (M, 4n, 4n) blocks of :func:`fd_jacobian` for node points X (M+1, *point_shape),
    states Z (M+1, 3, n), interval lengths ``durations`` (M,) flowed with ``steps`` RKMK4
    steps each from the times ``starts`` (M,) [s since T_0; None: the spheres at their
    centres c], and difference steps eps (M, 4n)."""
    from .compiled import kernel_array as _arr

    space = problem.space
    n = space.dim
    Mp1 = X.shape[0]
    Xf = _arr(np.reshape(X, (Mp1, -1)))
    Zf = _arr(np.reshape(Z, (Mp1, 3 * n)))
    M = Mp1 - 1
    A = np.empty((M, 4 * n, 4 * n))
    c = flow_constants(problem)
    hs = _arr(np.asarray(durations, dtype=float) / steps)  # the step size, as flow() takes it
    T0 = np.zeros(M) if starts is None else _arr(np.broadcast_to(np.asarray(starts, dtype=float), (M,)))
    T = M * 4 * n
    threads = kernels.thread_count(2 * T * int(steps) * COST_STEP_US * (1 + len(problem.obstacles)))
    kernels.run_chunks(fd_jacobian, kernels.chunk_count(T, 2),
                       (*c.marks, Xf, Zf, hs, T0, int(steps), _arr(eps), *c.args(starts is not None), A), threads)
    return A
