"""Compiled (numba) kernels of the direct method: the discrete energy of the Hermite curve
with its Galerkin gradient and Gauss–Newton matrix, the update on the group, the banded
system's assembly, and the fine clearance grid.

They compute exactly what the numpy reference in :mod:`planner.discretisation` computes
(the tests compare the two to rounding), interval by interval in one pass instead of as
batched array operations: at the sizes of a planning problem (a few hundred knots, 6×6
matrices) numpy's per-call overhead dominated, not arithmetic.

Points are passed flattened, one row per knot: SE(3) the 4×4 matrix row-major (16),
SO(3) the 3×3 matrix (9), SE(2) (x, y, θ) with θ unwrapped, Rⁿ the vector. The group's
formulas are the closed forms of :mod:`planner.groups` (same Taylor thresholds); the
Lie-algebra operations use the metric's structure-constant tensors, stored sparse
(coordinate lists), so one code serves every inertia.

Mathematics (per interval [t_k, t_k + h], quadrature point τ_q, see
:mod:`planner.interpolation` and :mod:`planner.discretisation`):

    ξ_h = Log(x_k⁻¹ x_{k+1}),  ξ'(h) = J_r(ξ_h)⁻¹ v_{k+1},
    ξ''(h) = J_r(ξ_h)⁻¹ (a_{k+1} − DJ_r(ξ_h)[ξ'(h)] ξ'(h)),
    v = J_r(ξ) ξ',  v' = J_r(ξ) ξ'' + DJ_r(ξ)[ξ'] ξ'  (Horner's scheme for the series),
    w₂ = v' + ∇_v v,  J_h = Σ ω ½(⟨w₂, w₂⟩ + σ⟨v, v⟩ + Σ_s τ_s / (|p − c_s|² − ρ_s²)).

Compilation. Each kernel has one signature per group (:data:`SIGNATURES`): the group
operations take the group markers (se3, so3, se2) of :func:`group_markers`, and numba
drops the branches of the other groups before it compiles, so a process compiles only the
groups it uses and each holds that group's code only. :func:`prepare` loads them from
numba's disk cache, or compiles them (announced on stderr, progress on the
``planner.kernels`` logger), a share in a helper process when there are two cores. A
first use by default does not wait for them: :func:`start_build` compiles them into the
disk cache in detached processes (one lock file per group names them, so that processes
of one installation start one build between them) while :mod:`planner.compiled` takes
the numpy reference. The evaluation kernel alone takes about 26 s to compile for SE(3) on
an idle 2.6 GHz core, three quarters of it in numba's typing and lowering, a quarter in
LLVM.

Threads. The kernels that loop over intervals (or samples, columns) split them into
chunks of a size that depends on the problem only (so results do not depend on the
threads) and claim chunks from a shared counter; :func:`run_chunks` calls them on the
calling thread plus helper threads, as many as :func:`thread_count` picks for the call's
size and the idle cores. numba's own threading layer is not used (its workqueue layer
aborts on concurrent parallel calls, and its threads spin against other processes).
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import math
import os
import queue
import subprocess
import sys
import threading
import time

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no background builds
    fcntl = None

import numba
import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from . import kernel_types as kt
from .groups import _BDOT_TAYLOR, _BETA_TAYLOR, _C_TAYLOR, _TAYLOR_JINV

EUCLIDEAN, SO3, SE2, SE3 = 0, 1, 2, 3

#: options of the helpers that never allocate: numba's ``_nrt=False`` (a private option,
#: used only while this numba has it) drops the reference counting of their array
#: arguments, a measurable share of these nanosecond-scale calls. Division by zero gives
#: inf / nan as in numpy (no exception branches: less code to compile). Not cached on
#: their own: the kernels' cache entries hold them
_LEAF = {"error_model": "numpy"}
#: small helpers, and those called from one place, inlined into their callers (compiling
#: them separately cost more than inlining them)
_INL = {"inline": "always", "error_model": "numpy"}
#: the kernels called from Python: without the GIL, so helper threads run them in parallel
_ENTRY = {"cache": True, "nogil": True, "error_model": "numpy"}
try:
    from numba.core.cpu import CPUTargetOptions as _CPUTargetOptions

    if hasattr(_CPUTargetOptions, "_nrt"):
        _LEAF["_nrt"] = False
except Exception:  # pragma: no cover - other numba versions
    pass
_SERIES_TOL = 1e-17
_SERIES_MAX = 60
_EPS_TAYLOR = 1e-4


# ---------------------------------------------------------------------------------------
# group operations on flat points
# ---------------------------------------------------------------------------------------
@njit(**_INL)
def _so3_abc(th2):
    """a = sinθ/θ, b = (1 − cosθ)/θ², c = (θ − sinθ)/θ³ (Taylor below 1e-4)."""
    th = math.sqrt(th2)
    if th < _EPS_TAYLOR:
        return (1 - th2 / 6 + th2 * th2 / 120, 0.5 - th2 / 24 + th2 * th2 / 720,
                1 / 6 - th2 / 120 + th2 * th2 / 5040)
    s = math.sin(th)
    return s / th, (1 - math.cos(th)) / th2, (th - s) / (th2 * th)


@njit(**_INL)
def _rodrigues(w, a, b, R, r0):
    """R[r0 + 3i + j] (row stride given by the caller's layout) = I + a ŵ + b ŵ²."""
    x, y, z = w[0], w[1], w[2]
    # ŵ² = w wᵀ − |w|² I
    n2 = x * x + y * y + z * z
    R[0] = 1 + b * (x * x - n2)
    R[1] = -a * z + b * x * y
    R[2] = a * y + b * x * z
    R[3] = a * z + b * x * y
    R[4] = 1 + b * (y * y - n2)
    R[5] = -a * x + b * y * z
    R[6] = -a * y + b * x * z
    R[7] = a * x + b * y * z
    R[8] = 1 + b * (z * z - n2)


@njit(**_INL)
def _se2_ab(w):
    """a = sin ω/ω, b = (1 − cos ω)/ω (SE(2)'s V(ω) = [[a, −b], [b, a]]; Taylor below 1e-4)."""
    if abs(w) < _EPS_TAYLOR:
        return 1 - w * w / 6, w / 2 - w * w * w / 24
    return math.sin(w) / w, (1 - math.cos(w)) / w


@njit(**_LEAF)
def _exp(se3, so3, se2, xi, out):
    """out = Exp(ξ) as a flat point."""
    if se3 is not None:
        w = xi[3:6]
        th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        a, b, c = _so3_abc(th2)
        _rodrigues(w, a, b, out, 0)  # rows in out[0:9], moved to the 4x4 layout below
        R0, R1, R2, R3, R4, R5, R6, R7, R8 = out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8]
        rx, ry, rz = xi[0], xi[1], xi[2]
        # t = ρ + b w×ρ + c w×(w×ρ)
        cx = w[1] * rz - w[2] * ry
        cy = w[2] * rx - w[0] * rz
        cz = w[0] * ry - w[1] * rx
        ccx = w[1] * cz - w[2] * cy
        ccy = w[2] * cx - w[0] * cz
        ccz = w[0] * cy - w[1] * cx
        out[0], out[1], out[2], out[3] = R0, R1, R2, rx + b * cx + c * ccx
        out[4], out[5], out[6], out[7] = R3, R4, R5, ry + b * cy + c * ccy
        out[8], out[9], out[10], out[11] = R6, R7, R8, rz + b * cz + c * ccz
        out[12], out[13], out[14], out[15] = 0.0, 0.0, 0.0, 1.0
    elif so3 is not None:
        th2 = xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2]
        a, b, c = _so3_abc(th2)
        _rodrigues(xi, a, b, out, 0)
    elif se2 is not None:
        w = xi[2]
        a, b = _se2_ab(w)
        out[0] = a * xi[0] - b * xi[1]
        out[1] = b * xi[0] + a * xi[1]
        out[2] = w
    else:
        for i in range(xi.shape[0]):
            out[i] = xi[i]


@njit(**_LEAF)
def _compose(se3, so3, se2, a, b, out):
    """out = a·b (flat points; out may not alias a or b)."""
    if se3 is not None:
        for i in range(3):
            for j in range(4):
                s = 0.0
                for k in range(3):
                    s += a[4 * i + k] * b[4 * k + j]
                if j == 3:
                    s += a[4 * i + 3]
                out[4 * i + j] = s
        out[12], out[13], out[14], out[15] = 0.0, 0.0, 0.0, 1.0
    elif so3 is not None:
        for i in range(3):
            for j in range(3):
                out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j]
    elif se2 is not None:
        c, s = math.cos(a[2]), math.sin(a[2])
        out[0] = a[0] + c * b[0] - s * b[1]
        out[1] = a[1] + s * b[0] + c * b[1]
        out[2] = a[2] + b[2]
    else:
        for i in range(a.shape[0]):
            out[i] = a[i] + b[i]


@njit(**_LEAF)
def _so3_log_rel(R, out, o0):
    """out[o0:o0+3] = Log(R) for a flat 3×3 R (|φ| ≤ π; the near-π branch of
    :func:`planner.groups.so3_log`)."""
    tr = R[0] + R[4] + R[8]
    cs = min(1.0, max(-1.0, (tr - 1) / 2))
    sx = 0.5 * (R[7] - R[5])
    sy = 0.5 * (R[2] - R[6])
    sz = 0.5 * (R[3] - R[1])
    sn = math.sqrt(sx * sx + sy * sy + sz * sz)
    th = math.atan2(sn, cs)
    if th > math.pi - 1e-3:
        # axis from the largest diagonal entry of (R + Rᵀ)/2 − cosθ I
        best, col = -1e300, 0
        for i in range(3):
            d = R[4 * i] - math.cos(th)
            if d > best:
                best, col = d, i
        ax0 = 0.5 * (R[3 * col] + R[col]) - (math.cos(th) if col == 0 else 0.0)
        ax1 = 0.5 * (R[3 * col + 1] + R[3 + col]) - (math.cos(th) if col == 1 else 0.0)
        ax2 = 0.5 * (R[3 * col + 2] + R[6 + col]) - (math.cos(th) if col == 2 else 0.0)
        nrm = math.sqrt(ax0 * ax0 + ax1 * ax1 + ax2 * ax2)
        sgn = 1.0 if ax0 * sx + ax1 * sy + ax2 * sz >= 0 else -1.0
        out[o0] = sgn * th * ax0 / nrm
        out[o0 + 1] = sgn * th * ax1 / nrm
        out[o0 + 2] = sgn * th * ax2 / nrm
        return
    if th < _EPS_TAYLOR:
        f = 1 + th * th / 6
    else:
        f = th / math.sin(th)
    out[o0] = f * sx
    out[o0 + 1] = f * sy
    out[o0 + 2] = f * sz


@njit(**_LEAF)
def _orientation_log(se3, so3, se2, g, Q, work, phi):
    """phi = Log(Qᵀ R(g)) for the rotation R of a flat SO(3) / SE(3) point and a flat
    3×3 Q; work: scratch of ≥ 9 floats."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for l in range(3):
                s += Q[3 * l + i] * (g[3 * l + j] if so3 is not None else g[4 * l + j])
            work[3 * i + j] = s
    _so3_log_rel(work, phi, 0)


@njit(**_LEAF)
def _log_rel(se3, so3, se2, a, b, out, work):
    """out = Log(a⁻¹ b) (the group's ``difference``); work: scratch of ≥ 12 floats."""
    if se3 is not None:
        # R = R_aᵀ R_b, p = R_aᵀ (p_b − p_a)
        for i in range(3):
            for j in range(3):
                work[3 * i + j] = a[i] * b[j] + a[4 + i] * b[4 + j] + a[8 + i] * b[8 + j]
        dx, dy, dz = b[3] - a[3], b[7] - a[7], b[11] - a[11]
        px = a[0] * dx + a[4] * dy + a[8] * dz
        py = a[1] * dx + a[5] * dy + a[9] * dz
        pz = a[2] * dx + a[6] * dy + a[10] * dz
        _so3_log_rel(work, out, 3)
        wx, wy, wz = out[3], out[4], out[5]
        th2 = wx * wx + wy * wy + wz * wz
        th = math.sqrt(th2)
        if th < 1e-3:
            d = 1 / 12 + th2 / 720 + th2 * th2 / 30240
        else:
            d = (1 - th * math.sin(th) / (2 * (1 - math.cos(th)))) / th2
        # V⁻¹ p = p − ½ w×p + d w×(w×p)
        cx = wy * pz - wz * py
        cy = wz * px - wx * pz
        cz = wx * py - wy * px
        ccx = wy * cz - wz * cy
        ccy = wz * cx - wx * cz
        ccz = wx * cy - wy * cx
        out[0] = px - 0.5 * cx + d * ccx
        out[1] = py - 0.5 * cy + d * ccy
        out[2] = pz - 0.5 * cz + d * ccz
    elif so3 is not None:
        for i in range(3):
            for j in range(3):
                work[3 * i + j] = a[i] * b[j] + a[3 + i] * b[3 + j] + a[6 + i] * b[6 + j]
        _so3_log_rel(work, out, 0)
    elif se2 is not None:
        c, s = math.cos(a[2]), math.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        x = c * dx + s * dy
        y = -s * dx + c * dy
        w = b[2] - a[2]
        aa, bb = _se2_ab(w)
        det = aa * aa + bb * bb
        out[0] = (aa * x + bb * y) / det
        out[1] = (-bb * x + aa * y) / det
        out[2] = w
    else:
        for i in range(a.shape[0]):
            out[i] = b[i] - a[i]


@njit(**_LEAF)
def _position(se3, so3, se2, g, p, P):
    """Position p(g) and its Jacobian P (dp = P η for g → g·Exp(η))."""
    if se3 is not None:
        for i in range(3):
            p[i] = g[4 * i + 3]
            for j in range(6):
                P[i, j] = g[4 * i + j] if j < 3 else 0.0
    elif se2 is not None:
        c, s = math.cos(g[2]), math.sin(g[2])
        p[0], p[1] = g[0], g[1]
        P[0, 0], P[0, 1], P[0, 2] = c, -s, 0.0
        P[1, 0], P[1, 1], P[1, 2] = s, c, 0.0
    else:
        for i in range(p.shape[0]):
            p[i] = g[i]
            for j in range(p.shape[0]):
                P[i, j] = 1.0 if i == j else 0.0


# ---------------------------------------------------------------------------------------
# Lie-algebra operations from sparse tensors
# ---------------------------------------------------------------------------------------
@njit(**_LEAF)
def _matrix3(u, ti, tv, M):
    """M[k, j] = Σ_i u_i T[i, j, k] from the coordinate list (ti[:, 0..2], tv)."""
    M[:, :] = 0.0
    for e in range(tv.shape[0]):
        M[ti[e, 2], ti[e, 1]] += u[ti[e, 0]] * tv[e]


@njit(**_LEAF)
def _lie_bracket(se3, so3, se2, u, w, out):
    """[u, w] in the group's closed form (SE(3): Pinocchio's Motion.cross in (linear,
    angular) order; SO(3): u × w; SE(2); Rⁿ: 0)."""
    if se3 is not None:
        out[0] = u[4] * w[2] - u[5] * w[1] + u[1] * w[5] - u[2] * w[4]
        out[1] = u[5] * w[0] - u[3] * w[2] + u[2] * w[3] - u[0] * w[5]
        out[2] = u[3] * w[1] - u[4] * w[0] + u[0] * w[4] - u[1] * w[3]
        out[3] = u[4] * w[5] - u[5] * w[4]
        out[4] = u[5] * w[3] - u[3] * w[5]
        out[5] = u[3] * w[4] - u[4] * w[3]
    elif so3 is not None:
        out[0] = u[1] * w[2] - u[2] * w[1]
        out[1] = u[2] * w[0] - u[0] * w[2]
        out[2] = u[0] * w[1] - u[1] * w[0]
    elif se2 is not None:
        out[0] = -u[2] * w[1] + w[2] * u[1]
        out[1] = u[2] * w[0] - w[2] * u[0]
        out[2] = 0.0
    else:
        for i in range(out.shape[0]):
            out[i] = 0.0


@njit(**_INL)
def _dim(se3, so3, se2, V):
    """The tangent dimension: a constant on SE(3), SO(3), SE(2) (numba drops the other
    branches, so the loops over it have fixed trip counts: less code to compile, faster
    code), V's columns on Rⁿ."""
    if se3 is not None:
        return 6
    if so3 is not None or se2 is not None:
        return 3
    return V.shape[1]


@njit(**_INL)
def _ad_bound(se3, so3, se2, xi):
    """An upper bound of ‖ad_ξ‖₂ (SE(3): |w| + |ρ|, SO(3): |w|, SE(2): |ω| + |v|, Rⁿ: 0)."""
    if se3 is not None:
        return (math.sqrt(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2])
                + math.sqrt(xi[3] * xi[3] + xi[4] * xi[4] + xi[5] * xi[5]))
    if so3 is not None:
        return math.sqrt(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2])
    if se2 is not None:
        return abs(xi[2]) + math.sqrt(xi[0] * xi[0] + xi[1] * xi[1])
    return 0.0


@njit(**_INL)
def _series_terms(rho):
    """Series length for Σ (−ad_ξ)ⁿ/(n+1)! with ‖ad_ξ‖ ≤ ρ: ρ^{N+1}/(N+2)! < 1e-17."""
    term, n = 1.0, 0
    while n < _SERIES_MAX:
        term *= rho / (n + 2)
        if term < _SERIES_TOL:
            break
        n += 1
    return max(n, 1)


@njit(**_INL)
def _br6(u0, u1, u2, u3, u4, u5, w0, w1, w2, w3, w4, w5):
    """The SE(3) bracket (u_v, u_w), (w_v, w_w) ↦ (u_w × w_v + u_v × w_w, u_w × w_w) on scalars."""
    return (u4 * w2 - u5 * w1 + u1 * w5 - u2 * w4,
            u5 * w0 - u3 * w2 + u2 * w3 - u0 * w5,
            u3 * w1 - u4 * w0 + u0 * w4 - u1 * w3,
            u4 * w5 - u5 * w4,
            u5 * w3 - u3 * w5,
            u3 * w4 - u4 * w3)


@njit(**_INL)
def _horner_pair_se3(xi, z, y1, y2, coef, N, t1, t2, dt):
    """:func:`_horner_pair` on SE(3) with the iterates in scalars (registers)."""
    x0, x1, x2, x3, x4, x5 = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    z0, z1, z2, z3, z4, z5 = z[0], z[1], z[2], z[3], z[4], z[5]
    c = coef[N]
    a0, a1, a2, a3, a4, a5 = c * y1[0], c * y1[1], c * y1[2], c * y1[3], c * y1[4], c * y1[5]
    b0, b1, b2, b3, b4, b5 = c * y2[0], c * y2[1], c * y2[2], c * y2[3], c * y2[4], c * y2[5]
    d0 = d1 = d2 = d3 = d4 = d5 = 0.0
    for k in range(N - 1, -1, -1):
        c = coef[k]
        p0, p1, p2, p3, p4, p5 = _br6(z0, z1, z2, z3, z4, z5, a0, a1, a2, a3, a4, a5)
        q0, q1, q2, q3, q4, q5 = _br6(x0, x1, x2, x3, x4, x5, d0, d1, d2, d3, d4, d5)
        d0, d1, d2, d3, d4, d5 = -p0 - q0, -p1 - q1, -p2 - q2, -p3 - q3, -p4 - q4, -p5 - q5
        p0, p1, p2, p3, p4, p5 = _br6(x0, x1, x2, x3, x4, x5, a0, a1, a2, a3, a4, a5)
        a0, a1, a2 = c * y1[0] - p0, c * y1[1] - p1, c * y1[2] - p2
        a3, a4, a5 = c * y1[3] - p3, c * y1[4] - p4, c * y1[5] - p5
        q0, q1, q2, q3, q4, q5 = _br6(x0, x1, x2, x3, x4, x5, b0, b1, b2, b3, b4, b5)
        b0, b1, b2 = c * y2[0] - q0, c * y2[1] - q1, c * y2[2] - q2
        b3, b4, b5 = c * y2[3] - q3, c * y2[4] - q4, c * y2[5] - q5
    t1[0], t1[1], t1[2], t1[3], t1[4], t1[5] = a0, a1, a2, a3, a4, a5
    t2[0], t2[1], t2[2], t2[3], t2[4], t2[5] = b0, b1, b2, b3, b4, b5
    dt[0], dt[1], dt[2], dt[3], dt[4], dt[5] = d0, d1, d2, d3, d4, d5


@njit(**_LEAF)
def _horner_pair(se3, so3, se2, xi, z, y1, y2, coef, N, t1, t2, dt, tmp1, tmp2, tmp3):
    """t1 = J_r(ξ) y1, t2 = J_r(ξ) y2 and dt = DJ_r(ξ)[z] y1 by Horner's scheme
    t ← c_k y − [ξ, t], dt ← −([z, t] + [ξ, dt]) (c_k = 1/(k+1)!)."""
    if se3 is not None:
        _horner_pair_se3(xi, z, y1, y2, coef, N, t1, t2, dt)
        return
    n = y1.shape[0]
    for i in range(n):
        t1[i] = coef[N] * y1[i]
        t2[i] = coef[N] * y2[i]
        dt[i] = 0.0
    for k in range(N - 1, -1, -1):
        ck = coef[k]
        _lie_bracket(se3, so3, se2, z, t1, tmp3)
        _lie_bracket(se3, so3, se2, xi, dt, tmp1)
        for i in range(n):
            dt[i] = -tmp3[i] - tmp1[i]
        _lie_bracket(se3, so3, se2, xi, t1, tmp1)
        _lie_bracket(se3, so3, se2, xi, t2, tmp2)
        for i in range(n):
            t1[i] = ck * y1[i] - tmp1[i]
            t2[i] = ck * y2[i] - tmp2[i]


@njit(**_INL)
def _coeffs():
    c = np.empty(_SERIES_MAX + 2)
    f = 1.0
    for k in range(_SERIES_MAX + 2):
        f *= k + 1
        c[k] = 1.0 / f
    return c


@njit(**_INL)
def _poly(c, x):
    r = c[c.shape[0] - 1]
    for k in range(c.shape[0] - 2, -1, -1):
        r = r * x + c[k]
    return r


@njit(**_INL)
def _jinv_coeffs(t2):
    """β(θ), β'(θ)/θ, b = (1 − cos θ)/θ², c = (θ − sin θ)/θ³ (:func:`planner.groups._jinv_coeffs`)."""
    t = math.sqrt(t2)
    if t < _TAYLOR_JINV:
        beta = _poly(_BETA_TAYLOR, t2)
        bdot = _poly(_BDOT_TAYLOR, t2)
        c = _poly(_C_TAYLOR, t2)
    else:
        st = math.sin(t)
        sh = math.sin(0.5 * t)
        inv = 0.25 / (sh * sh)
        beta = 1 / t2 - st / t * inv
        bdot = -2 / (t2 * t2) + (1 + st / t) * inv / t2
        c = (t - st) / (t2 * t)
    half = math.sin(0.5 * t) / (0.5 * t) if t > 0 else 1.0
    return beta, bdot, 0.5 * half * half, c


@njit(**_INL)
def _so3_jinv(w, beta, M, o):
    """M[o:o+3, o:o+3] = I + ½ŵ + β ŵ² (J_r(w)⁻¹, Pinocchio's Jlog3)."""
    x, y, z = w[0], w[1], w[2]
    n2 = x * x + y * y + z * z
    M[o, o] = 1 + beta * (x * x - n2)
    M[o, o + 1] = -0.5 * z + beta * x * y
    M[o, o + 2] = 0.5 * y + beta * x * z
    M[o + 1, o] = 0.5 * z + beta * x * y
    M[o + 1, o + 1] = 1 + beta * (y * y - n2)
    M[o + 1, o + 2] = -0.5 * x + beta * y * z
    M[o + 2, o] = -0.5 * y + beta * x * z
    M[o + 2, o + 1] = 0.5 * x + beta * y * z
    M[o + 2, o + 2] = 1 + beta * (z * z - n2)


@njit(**_LEAF)
def _right_jacobian_inv(se3, so3, se2, xi, coef, N, J, piv, col, br):
    """J_r(ξ)⁻¹ into J (True), or the LU factors of J_r(ξ) (False): the closed forms of
    :func:`planner.groups.so3_right_jacobian_inv` / ``se3_right_jacobian_inv`` on SO(3)
    and SE(3), else the series matrix by Horner's scheme on its columns."""
    n = xi.shape[0]
    if so3 is not None:
        beta = _jinv_coeffs(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2])[0]
        _so3_jinv(xi, beta, J, 0)
        return True
    if se3 is not None:
        r = xi[0:3]
        w = xi[3:6]
        t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        beta, bdot, b, c = _jinv_coeffs(t2)
        # p = V(w) ρ
        cx = w[1] * r[2] - w[2] * r[1]
        cy = w[2] * r[0] - w[0] * r[2]
        cz = w[0] * r[1] - w[1] * r[0]
        p0 = r[0] + b * cx + c * (w[1] * cz - w[2] * cy)
        p1 = r[1] + b * cy + c * (w[2] * cx - w[0] * cz)
        p2 = r[2] + b * cz + c * (w[0] * cy - w[1] * cx)
        wTp = w[0] * p0 + w[1] * p1 + w[2] * p2
        f1 = bdot * wTp
        f2 = t2 * bdot + 2 * beta
        v30 = f1 * w[0] - f2 * p0
        v31 = f1 * w[1] - f2 * p1
        v32 = f1 * w[2] - f2 * p2
        for i in range(6):
            for j in range(6):
                J[i, j] = 0.0
        _so3_jinv(w, beta, J, 0)
        _so3_jinv(w, beta, J, 3)
        # C = v3 wᵀ + β w pᵀ + β wᵀp I + ½ p̂ (in J's lower-left block, which is zero in
        # the result, as scratch); upper-right block C·A
        w0, w1, w2 = w[0], w[1], w[2]
        J[3, 0] = v30 * w0 + beta * w0 * p0 + beta * wTp
        J[3, 1] = v30 * w1 + beta * w0 * p1 - 0.5 * p2
        J[3, 2] = v30 * w2 + beta * w0 * p2 + 0.5 * p1
        J[4, 0] = v31 * w0 + beta * w1 * p0 + 0.5 * p2
        J[4, 1] = v31 * w1 + beta * w1 * p1 + beta * wTp
        J[4, 2] = v31 * w2 + beta * w1 * p2 - 0.5 * p0
        J[5, 0] = v32 * w0 + beta * w2 * p0 - 0.5 * p1
        J[5, 1] = v32 * w1 + beta * w2 * p1 + 0.5 * p0
        J[5, 2] = v32 * w2 + beta * w2 * p2 + beta * wTp
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += J[3 + i, k] * J[k, j]
                J[i, 3 + j] = s
        for i in range(3):
            for j in range(3):
                J[3 + i, j] = 0.0
        return True
    for j in range(n):
        for i in range(n):
            col[i] = 0.0
        col[j] = coef[N]
        for k in range(N - 1, -1, -1):
            _lie_bracket(se3, so3, se2, xi, col, br)
            for i in range(n):
                col[i] = -br[i]
            col[j] += coef[k]
        for i in range(n):
            J[i, j] = col[i]
    _lu_factor(J, piv)
    return False


@njit(**_LEAF)
def _apply_jinv(J, piv, is_inverse, y, out):
    """out = J_r⁻¹ y from :func:`_right_jacobian_inv`'s result (out and y distinct)."""
    n = y.shape[0]
    if is_inverse:  # out is never y here (callers pass distinct arrays)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += J[i, j] * y[j]
            out[i] = s
    else:
        for i in range(n):
            out[i] = y[i]
        _lu_solve(J, piv, out)


@njit(**_INL)
def _chart_interval(se3, so3, se2, x0, x1, v1, a1, coef, xih, d1, s1, work, J, piv, vecs):
    """Far-end chart data (ξ_h, ξ'(h), ξ''(h)) of one interval:
    ξ_h = Log(x0⁻¹x1), ξ'(h) = J_r(ξ_h)⁻¹ v1, ξ''(h) = J_r(ξ_h)⁻¹ (a1 − DJ_r(ξ_h)[ξ'(h)] ξ'(h))."""
    n = v1.shape[0]
    _log_rel(se3, so3, se2, x0, x1, xih, work)
    N = _series_terms(_ad_bound(se3, so3, se2, xih))
    inv = _right_jacobian_inv(se3, so3, se2, xih, coef, N, J, piv, vecs[3], vecs[4])
    _apply_jinv(J, piv, inv, v1, d1)
    t1, t2, dt = vecs[0], vecs[1], vecs[2]
    _horner_pair(se3, so3, se2, xih, d1, d1, d1, coef, N, t1, t2, dt, vecs[3], vecs[4], vecs[5])
    for i in range(n):
        t2[i] = a1[i] - dt[i]
    _apply_jinv(J, piv, inv, t2, s1)


@njit(**_INL)
def _lu_factor(M, piv):
    """In-place LU factorisation with partial pivoting of a small matrix."""
    n = M.shape[0]
    for k in range(n):
        p = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big, p = abs(M[i, k]), i
        piv[k] = p
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
        for i in range(k + 1, n):
            M[i, k] /= M[k, k]
            f = M[i, k]
            for j in range(k + 1, n):
                M[i, j] -= f * M[k, j]


@njit(**_INL)
def _lu_solve(LU, piv, b):
    """Solve with the factors of :func:`_lu_factor`, in place."""
    n = LU.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]


# ---------------------------------------------------------------------------------------
# work split into chunks, claimed by the calling threads
# ---------------------------------------------------------------------------------------
def _counter_ptr(context, builder, aryty, ary, i):
    a = context.make_array(aryty)(context, builder, ary)
    return builder.gep(a.data, [context.get_constant(types.intp, i)])


def _is_counter(counter):
    return isinstance(counter, types.Array) and counter.dtype == types.int64


@intrinsic
def _claim(typingctx, counter):
    """The next chunk index: atomically ``counter[0] += 1``, returning the old value (the
    threads that run one kernel call share the counter, so each chunk is done once)."""
    if not _is_counter(counter):
        return None

    def codegen(context, builder, signature, args):
        ptr = _counter_ptr(context, builder, signature.args[0], args[0], 0)
        return builder.atomic_rmw("add", ptr, context.get_constant(types.int64, 1), "monotonic")

    return types.int64(counter), codegen


@intrinsic
def _finish(typingctx, counter):
    """A chunk done: atomically ``counter[1] += 1`` (release: its results are written)."""
    if not _is_counter(counter):
        return None

    def codegen(context, builder, signature, args):
        ptr = _counter_ptr(context, builder, signature.args[0], args[0], 1)
        builder.atomic_rmw("add", ptr, context.get_constant(types.int64, 1), "acq_rel")
        return context.get_dummy_value()

    return types.none(counter), codegen


@intrinsic
def _load(typingctx, arr, i):
    """``arr[i]`` read atomically (acquire) from an int64 array another thread writes."""
    if not (_is_counter(arr) and isinstance(i, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        a = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.gep(a.data, [args[1]])
        return builder.load_atomic(ptr, "acquire", 8)

    return types.int64(arr, i), codegen


@intrinsic
def _open_gate(typingctx, counter, gate):
    """gate[0] = counter[3] (release): the calling thread is inside the kernel of the job
    numbered counter[3], so it no longer holds the GIL (see :func:`_await_job`)."""
    if not (_is_counter(counter) and _is_counter(gate)):
        return None

    def codegen(context, builder, signature, args):
        src = _counter_ptr(context, builder, signature.args[0], args[0], 3)
        dst = _counter_ptr(context, builder, signature.args[1], args[1], 0)
        builder.store_atomic(builder.load(src), dst, "release", 8)
        return context.get_dummy_value()

    return types.none(counter, gate), codegen


@intrinsic
def _done(typingctx, counter):
    """The chunks done so far, ``counter[1]`` (acquire: their results are visible): a call
    that returns nchunk saw every chunk finished, whichever thread did them."""
    if not _is_counter(counter):
        return None

    def codegen(context, builder, signature, args):
        ptr = _counter_ptr(context, builder, signature.args[0], args[0], 1)
        return builder.load_atomic(ptr, "acquire", 8)

    return types.int64(counter), codegen


@njit(**_ENTRY)
def _await_job(sig, i, last, gate, spins):
    """An idle helper polls here, without the GIL, for up to ``spins`` checks: until
    sig[i] (the number of the latest job given to it) differs from ``last``, then until
    that job's caller is inside its kernel (gate[0], :func:`_open_gate`), so that taking
    the GIL does not block. Kernel calls come in bursts, and waking a blocked thread costs
    tens of µs, more than a short call takes."""
    for k in range(spins):
        job = _load(sig, i)
        if job != last:
            for _ in range(k, spins):
                if _load(gate, 0) == job:
                    break
            return job
    return last


@njit(**_ENTRY)
def _await_chunks(counter, nchunk, spins):
    """Whether all chunks are done, after up to ``spins`` checks (a few µs each hundred):
    the calling thread waits here, without the GIL, for the chunks a helper is finishing,
    before it would block (waking from a blocked wait costs tens of µs)."""
    for _ in range(spins):
        if _done(counter) >= nchunk:
            return True
    return _done(counter) >= nchunk


# ---------------------------------------------------------------------------------------
# the energy, gradient and Gauss–Newton matrix
# ---------------------------------------------------------------------------------------
@njit(**_ENTRY)
def chart_data(counter, nchunk, gate, se3, so3, se2, X, V, A, chart):
    """The far-end chart data (ξ_h, ξ'(h), ξ''(h)) of every interval into chart[m, 0..2]
    (:func:`_chart_interval`), on the chunks of intervals this call claims."""
    _open_gate(counter, gate)
    M = chart.shape[0]
    n = _dim(se3, so3, se2, V)
    coef = _coeffs()
    work = np.empty(16)
    J = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    vecs = np.empty((6, n))
    # private copies: the helpers count references to the arrays they are given (atomic
    # operations), so they never see rows of the arrays the threads share
    x0 = np.empty(X.shape[1])
    x1 = np.empty(X.shape[1])
    loc = np.empty((5, n))  # v1, a1, ξ_h, ξ'(h), ξ''(h)
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        for m in range(c * M // nchunk, (c + 1) * M // nchunk):
            for i in range(X.shape[1]):
                x0[i] = X[m, i]
                x1[i] = X[m + 1, i]
            for i in range(n):
                loc[0, i] = V[m + 1, i]
                loc[1, i] = A[m + 1, i]
            _chart_interval(se3, so3, se2, x0, x1, loc[0], loc[1], coef, loc[2], loc[3], loc[4], work, J, piv,
                            vecs)
            for d in range(3):
                for i in range(n):
                    chart[m, d, i] = loc[2 + d, i]
        _finish(counter)
    return _done(counter)


@njit(**_ENTRY)
def difference(se3, so3, se2, X0, X1, out):
    """out[k] = Log(X0[k]⁻¹ X1[k]), the group's ``difference`` of stacks of flat points
    (:func:`_log_rel`)."""
    work = np.empty(16)
    a = np.empty(X0.shape[1])
    b = np.empty(X0.shape[1])
    o = np.empty(out.shape[1])
    for k in range(X0.shape[0]):
        for i in range(X0.shape[1]):
            a[i] = X0[k, i]
            b[i] = X1[k, i]
        _log_rel(se3, so3, se2, a, b, o, work)
        for i in range(out.shape[1]):
            out[k, i] = o[i]


@njit(**_LEAF)
def _sphere_hessian(se3, se2, P, gsum, wsum, rr, HVx):
    """HVx += the spheres' Hessian along the exponential beyond its PSD part 8Pᵀ(Σ τ d dᵀ/f³)P
    (:func:`planner.discretisation._sphere_terms`): −2 wsum PᵀP − 2 Hp, Hp from ∂²p[gsum]
    (:func:`planner.discretisation._position_second_variation`)."""
    pd = P.shape[0]
    n = P.shape[1]
    for b in range(n):
        for c in range(n):
            t_ = 0.0
            for i in range(pd):
                t_ += P[i, b] * P[i, c]
            HVx[b, c] -= 2.0 * wsum * t_
    if se3 is not None or se2 is not None:
        for j in range(pd):  # r = Rᵀ gsum (R: P's first pd columns)
            s_ = 0.0
            for i in range(pd):
                s_ += P[i, j] * gsum[i]
            rr[j] = s_
        if se3 is not None:  # Hp[ρ, ω] = ½ r̂, Hp[ω, ρ] = ½ r̂ᵀ
            for i in range(3):
                for j in range(3):
                    # r̂[i, j] = −ε_ijk r_k
                    h_ = 0.0
                    if (i, j) == (0, 1):
                        h_ = -rr[2]
                    elif (i, j) == (1, 0):
                        h_ = rr[2]
                    elif (i, j) == (0, 2):
                        h_ = rr[1]
                    elif (i, j) == (2, 0):
                        h_ = -rr[1]
                    elif (i, j) == (1, 2):
                        h_ = -rr[0]
                    elif (i, j) == (2, 1):
                        h_ = rr[0]
                    HVx[i, 3 + j] -= h_  # −2 · ½ r̂
                    HVx[3 + j, i] -= h_
        else:  # SE(2): Hp[v, ω] = Hp[ω, v] = ½ Jᵀ r = ½ (r_y, −r_x)
            HVx[0, 2] -= rr[1]
            HVx[2, 0] -= rr[1]
            HVx[1, 2] += rr[0]
            HVx[2, 1] += rr[0]


@njit(**_LEAF)
def _newton_extra(se3, so3, se2, gi, gv, ri, rv, inertia, sigma, om, v, a, w2, Gv, A0, ew, evv, HVx, have_dv,
                  Es, Nv, Nw, adv, ada, Ce, Cx, F0, Y, Z, gte):
    """Es (3n, 3n) = sym(K) − the Gauss–Newton part at one point (K of
    :func:`planner.discretisation.newton_point_matrices`). With N_y[k, j] = (∇_{e_j} y)_k,
    ad_v = Γ_v − N_v, C_y[i, j] = Σ_k Γ[i, j, k] y_k, e = ω𝕀w₂, Y = ω𝕀N_{w₂}, Z = σω𝕀N_v and
    F0 = C_e Γ_v + C(Γ_vᵀe + σω𝕀v) + (R terms), K − GN has the blocks (rows: the test
    field's order, columns: the variation's)
        [0,0] = −A0ᵀY − Γ_vᵀZ + F0ᵀad_v + C_eᵀad_a + ½ω HVx,  [1,0] = −2Γ_vᵀY − Z + 2C_eᵀad_v,
        [2,0] = −Y,  [0,1] = F0ᵀ + C_eᵀad_v,  [1,1] = 2C_eᵀ,  [0,2] = C_eᵀ,
    the rest zero (δw₂ − δw₂[u] = −N_{w₂}u and δv − (u' + Γ_v u) = −N_v u act on u alone),
    HVx the potentials' Hessian beyond the PSD part. (A function of its own, not inlined:
    the kernel it serves compiles faster; the group markers keep n a constant.)"""
    n = _dim(se3, so3, se2, Gv)
    for i in range(n):
        for j in range(n):
            Nv[i, j] = 0.0
            Nw[i, j] = 0.0
            ada[i, j] = 0.0
            Ce[i, j] = 0.0
            Cx[i, j] = 0.0
    for e in range(gv.shape[0]):
        i0, j0, k0 = gi[e, 0], gi[e, 1], gi[e, 2]
        g_ = gv[e]
        Nv[k0, i0] += v[j0] * g_
        Nw[k0, i0] += w2[j0] * g_
        ada[k0, j0] += a[i0] * g_  # Γ_a
        ada[k0, i0] -= a[j0] * g_  # − N_a: ad_a = Γ_a − N_a
        Ce[i0, j0] += ew[k0] * g_
    for i in range(n):
        s_ = 0.0
        for k in range(n):
            s_ += Gv[k, i] * ew[k]
        gte[i] = s_ + evv[i]  # C(Γ_vᵀe) + C(σω𝕀v) = C(gte)
    for e in range(gv.shape[0]):
        Cx[gi[e, 0], gi[e, 1]] += gte[gi[e, 2]] * gv[e]
    for i in range(n):
        for j in range(n):
            adv[i, j] = Gv[i, j] - Nv[i, j]
            s_ = Cx[i, j]
            for l in range(n):
                s_ += Ce[i, l] * Gv[l, j]
            F0[i, j] = s_
    for e in range(rv.shape[0]):  # R(e_i, e_j) e_l = Σ_k R[i, j, l, k] e_k
        i0, j0, l0, k0 = ri[e, 0], ri[e, 1], ri[e, 2], ri[e, 3]
        F0[j0, i0] += rv[e] * v[l0] * ew[k0]
        F0[l0, i0] += rv[e] * v[j0] * ew[k0]
    for i in range(n):
        for j in range(n):
            y_ = 0.0
            z_ = 0.0
            for l in range(n):
                y_ += inertia[i, l] * Nw[l, j]
                z_ += inertia[i, l] * Nv[l, j]
            Y[i, j] = om * y_
            Z[i, j] = sigma * om * z_
    # E00 into Es[0:n, 0:n], E10 into Es[n:2n, 0:n], E01 into Es[0:n, n:2n] (then symmetrised)
    for i in range(n):
        for j in range(n):
            e00 = 0.5 * om * HVx[i, j] if have_dv else 0.0
            e10 = -Z[i, j]
            e01 = F0[j, i]
            for l in range(n):
                e00 += -A0[l, i] * Y[l, j] - Gv[l, i] * Z[l, j] + F0[l, i] * adv[l, j] + Ce[l, i] * ada[l, j]
                e10 += -2.0 * Gv[l, i] * Y[l, j] + 2.0 * Ce[l, i] * adv[l, j]
                e01 += Ce[l, i] * adv[l, j]
            Es[i, j] = e00
            Es[n + i, j] = e10
            Es[i, n + j] = e01
    for i in range(n):
        for j in range(n):
            # S01 = ½(E01 + E10ᵀ) (and S10 = S01ᵀ), S11 = C_e + C_eᵀ, S02 = ½(C_eᵀ − Yᵀ)
            Es[2 * n + i, 2 * n + j] = 0.5 * (Es[i, n + j] + Es[n + j, i])  # scratch: S01
    for i in range(n):
        for j in range(n):
            s01 = Es[2 * n + i, 2 * n + j]
            Es[i, n + j] = s01
            Es[n + j, i] = s01
            Es[n + i, n + j] = Ce[i, j] + Ce[j, i]
            s02 = 0.5 * (Ce[j, i] - Y[j, i])
            Es[i, 2 * n + j] = s02
            Es[2 * n + j, i] = s02
    for i in range(n):
        for j in range(i + 1, n):
            s_ = 0.5 * (Es[i, j] + Es[j, i])
            Es[i, j] = s_
            Es[j, i] = s_
        for j in range(n):
            Es[n + i, 2 * n + j] = 0.0
            Es[2 * n + i, n + j] = 0.0
            Es[2 * n + i, 2 * n + j] = 0.0


@njit(**_LEAF)
def _block_accumulate(B, G, T, H, n, first, newton_blocks):
    """H += (B ⊗ I)ᵀ G (B ⊗ I) for a symmetric G (3n × 3n, index d·n + b), lower triangle
    of H (6n × 6n, index j·n + b; zeroed first if ``first``): T = G (B ⊗ I), then
    H[(j, b), (k, c)] += Σ_d B[d, j] T[(d, b), (k, c)]. ``newton_blocks``: G is the Newton
    correction Es of :func:`_newton_extra`, whose (1, 2), (2, 1), (2, 2) blocks vanish
    (skipped); else G is dense (the Gauss–Newton Gram blocks)."""
    if first:
        for r in range(6 * n):
            for c_ in range(r + 1):
                H[r, c_] = 0.0
    for k in range(6):
        b0, b1, b2 = B[0, k], B[1, k], B[2, k]
        if newton_blocks:  # (the test outside the loops: it measured ~20 % slower inside)
            for r in range(n):
                for cc in range(n):
                    T[r, k * n + cc] = G[r, cc] * b0 + G[r, n + cc] * b1 + G[r, 2 * n + cc] * b2
                    T[n + r, k * n + cc] = G[n + r, cc] * b0 + G[n + r, n + cc] * b1
                    T[2 * n + r, k * n + cc] = G[2 * n + r, cc] * b0
        else:
            for r in range(3 * n):
                for cc in range(n):
                    T[r, k * n + cc] = G[r, cc] * b0 + G[r, n + cc] * b1 + G[r, 2 * n + cc] * b2
    for j in range(6):
        b0, b1, b2 = B[0, j], B[1, j], B[2, j]
        for b in range(n):
            r = j * n + b
            for c_ in range(r + 1):
                H[r, c_] += b0 * T[b, c_] + b1 * T[n + b, c_] + b2 * T[2 * n + b, c_]


@njit(**_ENTRY)
def evaluate(counter, nchunk, gate, se3, so3, se2, X, V, A, h, Bhat, weights, gi, gv, ri, rv, inertia, sigma,
             centers, r2, taus, sidx, Qs, rho2, otaus, oidx, want_grad, want_hess, want_newton, chart, grad,
             hess, gnh, vq, w2q, acc_c, vel_c, feas_c, pots_c):
    """Energy terms of the Hermite curve with nodal data (X, V, A) and chart data
    (:func:`chart_data`), and optionally its per-interval gradient (M, 6n) and Gauss–Newton
    matrix (M, 6n, 6n), written into the output arrays, on the chunks of intervals this
    call claims (see :func:`run_chunks`): chunk c (intervals c·M/nchunk … (c+1)·M/nchunk
    − 1) writes its acceleration and velocity terms, feasibility and each obstacle's ½Σω V
    into acc_c[c], vel_c[c], feas_c[c] and pots_c[c]. (se3, so3, se2): the group markers.

    Bhat (3, Q, 6): the Hermite basis at h = 1 (B = Bhat · (1, h, h², 1, h, h²) / h^d);
    (gi, gv): the connection Γ[i, j, :] = ∇_{e_i} e_j as a coordinate list; (ri, rv):
    R(e_i, e_j) e_l as a list (i, j, l, k, value). Obstacles: spheres (centers, r2 = ρ²,
    taus, sidx = their index in the problem's list) with V = τ/(|p − c|² − ρ²), and
    forbidden orientations (Qs flat 3×3, rho2, otaus, oidx) with V = τ/(|Log(QᵀR)|² − ρ²).

    want_newton: the matrix is the symmetric part of the second variation (Newton,
    :func:`planner.discretisation.newton_point_matrices`): the Gauss–Newton matrix plus
    Σ_q Bᵀ Es_q B, Es_q the rest of sym(K_q) (:func:`_newton_extra`, mostly zero blocks);
    with it, ``gnh`` (M, 6n, 6n) also receives the Gauss–Newton matrix alone (the Newton
    matrix less its correction, bit for bit what a Gauss–Newton evaluation writes: the
    solver's fallback where the Newton matrix is not positive definite), unless it is
    empty (0, 0, 0)."""
    _open_gate(counter, gate)
    M = h.shape[0]
    n = _dim(se3, so3, se2, V)
    Q = weights.shape[0]
    S = centers.shape[0]
    pd = centers.shape[1]
    K = Qs.shape[0]
    r_rot = 3 if se3 is not None else 0  # rotation coordinates r_rot … r_rot + 2
    phi = np.empty(3)
    LO = np.zeros((K, n))
    coef = _coeffs()
    work = np.empty(16)
    vecs = np.empty((6, n))
    Gv = np.empty((n, n))
    Ga = np.empty((n, n))
    A0 = np.empty((n, n))
    B = np.empty((3, 6))
    xi = np.empty(n)
    dxi = np.empty(n)
    ddxi = np.empty(n)
    v = np.empty(n)
    a = np.empty(n)
    w2 = np.empty(n)
    ew = np.empty(n)
    evv = np.empty(n)
    gu = np.empty((3, n))
    xe = np.empty(X.shape[1])
    xq = np.empty(X.shape[1])
    # private copies: the helpers count references to the arrays they are given (atomic
    # operations), so they never see rows of the arrays the threads share; this call's
    # obstacle sums go to pots_c[c] once per chunk
    xm = np.empty(X.shape[1])
    xih = np.empty(n)
    d1 = np.empty(n)
    s1 = np.empty(n)
    Ql = Qs.copy()
    pots = np.empty(pots_c.shape[1])
    p = np.empty(pd)
    P = np.empty((pd, n))
    gsum = np.empty(pd)
    hsum = np.empty((pd, pd))
    dV = np.empty(n)
    HP = np.empty((pd, n))  # hsum·P
    Gq = np.empty((3 * n, 3 * n))
    Hg = np.empty((6 * n, 6 * n))
    IA = np.empty((n, n))
    IG = np.empty((n, n))
    # Newton: the Gauss–Newton matrix plus Σ_q Bᵀ Es B (Es of _newton_extra; its lower
    # triangle accumulated in Hx), HVx the potentials' Hessian beyond their PSD part
    Es = np.empty((3 * n, 3 * n))
    Tq = np.empty((3 * n, 6 * n))
    Hx = np.empty((6 * n, 6 * n))
    Nv = np.empty((n, n))
    Nw = np.empty((n, n))
    adv = np.empty((n, n))
    ada = np.empty((n, n))
    Ce = np.empty((n, n))
    Cx = np.empty((n, n))
    F0 = np.empty((n, n))
    Ym = np.empty((n, n))
    Zm = np.empty((n, n))
    gte = np.empty(n)
    HVx = np.zeros((n, n))
    rr = np.empty(pd)
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        m0 = c * M // nchunk
        m1 = (c + 1) * M // nchunk
        acc = 0.0
        vel = 0.0
        feasible = True
        for s in range(pots.shape[0]):
            pots[s] = 0.0
        for m in range(m0, m1):
            hm = h[m]
            for i in range(X.shape[1]):
                xm[i] = X[m, i]
            for i in range(n):
                xih[i] = chart[m, 0, i]
                d1[i] = chart[m, 1, i]
                s1[i] = chart[m, 2, i]
            if want_grad:
                for r in range(6 * n):
                    grad[m, r] = 0.0
            for q in range(Q):
                om = hm * weights[q]
                for j in range(6):
                    sj = 1.0 if j % 3 == 0 else (hm if j % 3 == 1 else hm * hm)
                    B[0, j] = Bhat[0, q, j] * sj
                    B[1, j] = Bhat[1, q, j] * sj / hm
                    B[2, j] = Bhat[2, q, j] * sj / (hm * hm)
                for i in range(n):
                    xi[i] = B[0, 3] * xih[i] + B[0, 4] * d1[i] + B[0, 5] * s1[i] + B[0, 1] * V[m, i] + B[0, 2] * A[m, i]
                    dxi[i] = B[1, 3] * xih[i] + B[1, 4] * d1[i] + B[1, 5] * s1[i] + B[1, 1] * V[m, i] + B[1, 2] * A[m, i]
                    ddxi[i] = B[2, 3] * xih[i] + B[2, 4] * d1[i] + B[2, 5] * s1[i] + B[2, 1] * V[m, i] + B[2, 2] * A[m, i]
                N = _series_terms(_ad_bound(se3, so3, se2, xi))
                _horner_pair(se3, so3, se2, xi, dxi, dxi, ddxi, coef, N, v, a, vecs[0], vecs[3], vecs[4], vecs[5])
                for i in range(n):
                    a[i] += vecs[0, i]
                _matrix3(v, gi, gv, Gv)
                for i in range(n):
                    s_ = 0.0
                    for j in range(n):
                        s_ += Gv[i, j] * v[j]
                    w2[i] = a[i] + s_
                for i in range(n):
                    vq[m, q, i] = v[i]
                    w2q[m, q, i] = w2[i]
                ea = 0.0
                evl = 0.0
                for i in range(n):
                    si = 0.0
                    sv = 0.0
                    for j in range(n):
                        si += inertia[i, j] * w2[j]
                        sv += inertia[i, j] * v[j]
                    ew[i] = om * si
                    evv[i] = sigma * om * sv
                    ea += w2[i] * si
                    evl += v[i] * sv
                acc += 0.5 * om * ea
                vel += 0.5 * sigma * om * evl
                # obstacle potentials at x = x_k·Exp(ξ)
                have_dv = False
                if S > 0 or K > 0:
                    _exp(se3, so3, se2, xi, xe)
                    _compose(se3, so3, se2, xm, xe, xq)
                    for j in range(n):
                        dV[j] = 0.0
                if want_newton:
                    for i in range(n):
                        for j in range(n):
                            HVx[i, j] = 0.0
                if S > 0:
                    _position(se3, so3, se2, xq, p, P)
                    gsum[:] = 0.0
                    hsum[:, :] = 0.0
                    wsum = 0.0
                    for s in range(S):
                        f = -r2[s]
                        for i in range(pd):
                            di = p[i] - centers[s, i]
                            f += di * di
                        if f <= 0:
                            feasible = False
                            pots[sidx[s]] = np.inf
                            continue
                        pots[sidx[s]] += 0.5 * om * taus[s] / f
                        wt = taus[s] / (f * f)
                        wsum += wt
                        for i in range(pd):
                            di = p[i] - centers[s, i]
                            gsum[i] += wt * di
                            for j in range(pd):
                                hsum[i, j] += wt / f * di * (p[j] - centers[s, j])
                    if want_grad and feasible:
                        have_dv = True
                        for j in range(n):
                            s_ = 0.0
                            for i in range(pd):
                                s_ += gsum[i] * P[i, j]
                            dV[j] += -2.0 * s_
                        if want_hess and want_newton:
                            _sphere_hessian(se3, se2, P, gsum, wsum, rr, HVx)
                for k in range(K):
                    # φ = Log(Qᵀ R), f = |φ|² − ρ², df = 2φ on the rotation coordinates
                    _orientation_log(se3, so3, se2, xq, Ql[k], work, phi)
                    f = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2] - rho2[k]
                    if f <= 0:
                        feasible = False
                        pots[oidx[k]] = np.inf
                        continue
                    pots[oidx[k]] += 0.5 * om * otaus[k] / f
                    if want_grad:
                        have_dv = True
                        wt = otaus[k] / (f * f)
                        sr = math.sqrt(2.0 * otaus[k] / (f * f * f))
                        for i in range(3):
                            dV[r_rot + i] -= wt * 2.0 * phi[i]
                            LO[k, r_rot + i] = sr * 2.0 * phi[i]
                        if want_hess and want_newton:
                            # beyond the PSD 8τ/f³ φφᵀ: −2τ/f² (I + β φ̂²), φ̂² = φφᵀ − |φ|² I
                            t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
                            beta = _jinv_coeffs(t2)[0]
                            for i in range(3):
                                for j in range(3):
                                    e_ = beta * phi[i] * phi[j] + ((1.0 - beta * t2) if i == j else 0.0)
                                    HVx[r_rot + i, r_rot + j] -= 2.0 * wt * e_
                if not (want_grad and feasible):
                    continue
                # δw₂ = A0 u0 + 2Γ_v u1 + u2,  A0 = Γ_{v'} + Γ_v Γ_v + R(·, v)v
                _matrix3(a, gi, gv, Ga)
                for i in range(n):
                    for j in range(n):
                        s_ = Ga[i, j]
                        for l in range(n):
                            s_ += Gv[i, l] * Gv[l, j]
                        A0[i, j] = s_
                for e in range(rv.shape[0]):
                    A0[ri[e, 3], ri[e, 0]] += v[ri[e, 1]] * v[ri[e, 2]] * rv[e]
                for j in range(n):
                    g0 = 0.0
                    g1 = 0.0
                    g0v = 0.0
                    for i in range(n):
                        g0 += A0[i, j] * ew[i]
                        g1 += Gv[i, j] * ew[i]
                        g0v += Gv[i, j] * evv[i]
                    gu[0, j] = g0 + g0v
                    gu[1, j] = 2.0 * g1 + evv[j]
                    gu[2, j] = ew[j]
                    if have_dv:
                        gu[0, j] += 0.5 * om * dV[j]
                for j in range(6):
                    for b in range(n):
                        grad[m, j * n + b] += B[0, j] * gu[0, b] + B[1, j] * gu[1, b] + B[2, j] * gu[2, b]
                if want_hess and want_newton:
                    _newton_extra(se3, so3, se2, gi, gv, ri, rv, inertia, sigma, om, v, a, w2, Gv, A0, ew, evv, HVx,
                                  have_dv, Es, Nv, Nw, adv, ada, Ce, Cx, F0, Ym, Zm, gte)
                    _block_accumulate(B, Es, Tq, Hx, n, q == 0, True)
                if want_hess:
                    # the Gauss–Newton matrix Σ_q (B ⊗ I)ᵀ G_q (B ⊗ I) with G_q = S_qᵀ S_q, S_q the
                    # weighted residual Jacobian in u = (u0, u1, u2) = (η, η', η''):
                    # acceleration rows √ω L (A0, 2Γ_v, I), velocity rows √(σω) L (Γ_v, I, 0),
                    # LᵀL = 𝕀; in blocks (G[d·n + b, e·n + c]), with IA = 𝕀A0, IG = 𝕀Γ_v:
                    #   G00 = ω(A0ᵀ IA + σ Γ_vᵀ IG) + ½ω HV⁺, G01 = ω(2 A0ᵀ IG + σ Γ_vᵀ 𝕀), G02 = ω A0ᵀ 𝕀,
                    #   G11 = ω(4 Γ_vᵀ IG + σ 𝕀), G12 = 2ω Γ_vᵀ 𝕀, G22 = ω 𝕀
                    # (HV⁺ the potentials' PSD Hessian: 8 Pᵀ hsum P per sphere set, 8τ/f³ φφᵀ per
                    # forbidden orientation)
                    for i in range(n):
                        for j in range(n):
                            s0 = 0.0
                            s1_ = 0.0
                            for l in range(n):
                                s0 += inertia[i, l] * A0[l, j]
                                s1_ += inertia[i, l] * Gv[l, j]
                            IA[i, j] = s0
                            IG[i, j] = s1_
                    for b in range(n):
                        for c_ in range(n):
                            g00 = 0.0
                            g01 = 0.0
                            g11 = 0.0
                            for l in range(n):
                                g00 += A0[l, b] * IA[l, c_] + sigma * Gv[l, b] * IG[l, c_]
                                g01 += 2.0 * A0[l, b] * IG[l, c_]
                                g11 += 4.0 * Gv[l, b] * IG[l, c_]
                            g01 += sigma * IG[c_, b]  # (Γ_vᵀ 𝕀)[b, c] = (𝕀 Γ_v)[c, b]
                            g11 += sigma * inertia[b, c_]
                            Gq[b, c_] = om * g00
                            Gq[b, n + c_] = om * g01
                            Gq[n + c_, b] = om * g01
                            Gq[b, 2 * n + c_] = om * IA[c_, b]  # (A0ᵀ 𝕀)[b, c] = (𝕀 A0)[c, b]
                            Gq[2 * n + c_, b] = om * IA[c_, b]
                            Gq[n + b, n + c_] = om * g11
                            Gq[n + b, 2 * n + c_] = 2.0 * om * IG[c_, b]
                            Gq[2 * n + c_, n + b] = 2.0 * om * IG[c_, b]
                            Gq[2 * n + b, 2 * n + c_] = om * inertia[b, c_]
                    if S > 0:
                        # ½ω · 8 Pᵀ hsum P
                        for i in range(pd):
                            for b in range(n):
                                s_ = 0.0
                                for l in range(pd):
                                    s_ += hsum[i, l] * P[l, b]
                                HP[i, b] = s_
                        for b in range(n):
                            for c_ in range(n):
                                s_ = 0.0
                                for i in range(pd):
                                    s_ += P[i, b] * HP[i, c_]
                                Gq[b, c_] += 4.0 * om * s_
                    for k in range(K):  # ½ω · 8τ/f³ φφᵀ = ½ω LOᵀ LO of each forbidden orientation
                        for b in range(n):
                            for c_ in range(n):
                                Gq[b, c_] += 0.5 * om * LO[k, b] * LO[k, c_]
                    _block_accumulate(B, Gq, Tq, Hg, n, q == 0, False)
            if want_hess and feasible:
                # the lower triangles, symmetrised: hess = Gauss–Newton (+ the Newton correction)
                if want_newton and gnh.shape[0] > 0:  # the Gauss–Newton matrix, before the correction
                    for r in range(6 * n):
                        for c_ in range(r + 1):
                            gnh[m, r, c_] = Hg[r, c_]
                            gnh[m, c_, r] = Hg[r, c_]
                for r in range(6 * n):
                    for c_ in range(r + 1):
                        e_ = Hg[r, c_] + Hx[r, c_] if want_newton else Hg[r, c_]
                        hess[m, r, c_] = e_
                        hess[m, c_, r] = e_
        acc_c[c] = acc
        vel_c[c] = vel
        feas_c[c] = feasible
        for s in range(pots.shape[0]):
            pots_c[c, s] = pots[s]
        _finish(counter)
    return _done(counter)


@njit(**_ENTRY)
def clearance_grid(counter, nchunk, gate, se3, so3, se2, X, V, A, h, chart, Bhat0, centers, radii, sidx, Qs, rhos, oidx, mins):
    """Minimum signed clearance per obstacle over the points x_k·Exp(ξ(τ)) of a τ grid
    (Bhat0 (T, 6): basis values at h = 1) on the intervals of the chunks this call claims:
    |p − c| − ρ for spheres, |Log(QᵀR)| − ρ for forbidden orientations (indexed by
    sidx / oidx); chunk c's minima into mins[c]."""
    _open_gate(counter, gate)
    M = h.shape[0]
    n = _dim(se3, so3, se2, V)
    S = centers.shape[0]
    pd = centers.shape[1]
    K = Qs.shape[0]
    xi = np.empty(n)
    xe = np.empty(X.shape[1])
    xq = np.empty(X.shape[1])
    xm = np.empty(X.shape[1])
    p = np.empty(pd)
    P = np.empty((pd, n))
    work = np.empty(9)
    phi = np.empty(3)
    Ql = Qs.copy()  # private copies (see chart_data)
    out = np.empty(mins.shape[1])
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        for s in range(out.shape[0]):
            out[s] = np.inf
        for m in range(c * M // nchunk, (c + 1) * M // nchunk):
            hm = h[m]
            for i in range(X.shape[1]):
                xm[i] = X[m, i]
            for t in range(Bhat0.shape[0]):
                for i in range(n):
                    xi[i] = (Bhat0[t, 1] * hm * V[m, i] + Bhat0[t, 2] * hm * hm * A[m, i]
                             + Bhat0[t, 3] * chart[m, 0, i] + Bhat0[t, 4] * hm * chart[m, 1, i]
                             + Bhat0[t, 5] * hm * hm * chart[m, 2, i])
                _exp(se3, so3, se2, xi, xe)
                _compose(se3, so3, se2, xm, xe, xq)
                if S > 0:
                    _position(se3, so3, se2, xq, p, P)
                for s in range(S):
                    d2 = 0.0
                    for i in range(pd):
                        di = p[i] - centers[s, i]
                        d2 += di * di
                    cl = math.sqrt(d2) - radii[s]
                    if cl < out[sidx[s]]:
                        out[sidx[s]] = cl
                for k in range(K):
                    _orientation_log(se3, so3, se2, xq, Ql[k], work, phi)
                    cl = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]) - rhos[k]
                    if cl < out[oidx[k]]:
                        out[oidx[k]] = cl
        for s in range(out.shape[0]):
            mins[c, s] = out[s]
        _finish(counter)
    return _done(counter)


@njit(**_ENTRY)
def retract(se3, so3, se2, X, V, A, c, alpha, Xn, Vn, An):
    """x ← x·Exp(αη), v ← v + α(η' + [v, η]), v' ← v' + α(η'' + [v', η] + [v, η'])."""
    K = X.shape[0]
    n = _dim(se3, so3, se2, V)
    eta = np.empty(n)
    deta = np.empty(n)
    br = np.empty(n)
    xe = np.empty(X.shape[1])
    for k in range(K):
        for i in range(n):
            eta[i] = alpha * c[k * 3 * n + i]
            deta[i] = alpha * c[k * 3 * n + n + i]
        _exp(se3, so3, se2, eta, xe)
        _compose(se3, so3, se2, X[k], xe, Xn[k])
        _lie_bracket(se3, so3, se2, V[k], eta, br)
        for i in range(n):
            Vn[k, i] = V[k, i] + deta[i] + br[i]
        _lie_bracket(se3, so3, se2, A[k], eta, br)
        for i in range(n):
            An[k, i] = A[k, i] + alpha * c[k * 3 * n + 2 * n + i] + br[i]
        _lie_bracket(se3, so3, se2, V[k], deta, br)
        for i in range(n):
            An[k, i] += br[i]


@njit(**_ENTRY)
def assemble_gradient(grad, free, out):
    """Global gradient from per-interval (M, 2b) gradients, zero on pinned unknowns."""
    M = grad.shape[0]
    b = grad.shape[1] // 2
    out[:] = 0.0
    for m in range(M):
        for r in range(2 * b):
            out[m * b + r] += grad[m, r]
    for i in range(out.shape[0]):
        if not free[i]:
            out[i] = 0.0


@njit(**_ENTRY)
def speed_bound(h, V, A, chart, C, tri, reach, out):
    """:func:`planner.clearance_bound.speed_bound` per knot interval m (its numpy twin):
    the τ-derivative data d_j = (V_m h, A_m h², ξ, ξ' h, ξ'' h²) (``chart`` (M, 3, n): the
    chart's far-end ξ, ξ', ξ''), the bound min(Σ_j tri_j |d_j|, (1 + 1e-9) max_k
    |Σ_j C_kj d_j|) / h times the reach factor 1 + Σ_j reach_j |d_j|, into out[m]."""
    M = h.shape[0]
    n = V.shape[1]
    K = C.shape[0]
    d = np.empty((5, n))
    for m in range(M):
        hm = h[m]
        h2 = hm * hm
        for i in range(n):
            d[0, i] = V[m, i] * hm
            d[1, i] = A[m, i] * h2
            d[2, i] = chart[m, 0, i]
            d[3, i] = chart[m, 1, i] * hm
            d[4, i] = chart[m, 2, i] * h2
        t = 0.0
        r = 0.0
        for j in range(5):
            q = 0.0
            for i in range(n):
                q += d[j, i] * d[j, i]
            q = np.sqrt(q)
            t += tri[j] * q
            r += reach[j] * q
        hull = 0.0
        for k in range(K):
            q = 0.0
            for i in range(n):
                c = 0.0
                for j in range(5):
                    c += C[k, j] * d[j, i]
                q += c * c
            if q > hull:
                hull = q
        hull = (1.0 + 1e-9) * np.sqrt(hull)
        out[m] = (t if t < hull else hull) / hm * (1.0 + r)


@njit(**_ENTRY)
def _assemble_banded_chunks(counter, nchunk, gate, hess, free, damping, ab, s):
    """:func:`assemble_banded` on the chunks of columns this call claims (a chunk's scale
    factors, and those of the rows below its last column, are computed locally)."""
    _open_gate(counter, gate)
    M = hess.shape[0]
    b2 = hess.shape[1]
    b = b2 // 2
    bw = ab.shape[0]
    N = ab.shape[1]
    sl = np.empty(N // nchunk + 1 + bw)
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        c0 = c * N // nchunk
        c1 = (c + 1) * N // nchunk
        for col in range(c0, min(c1 + bw - 1, N)):
            k = col // b
            cc = col - k * b
            d0 = hess[k, cc, cc] if k < M else 0.0
            if k >= 1:
                d0 += hess[k - 1, b + cc, b + cc]
            # |diagonal| (a Newton matrix may have negative entries there); 0 for a pinned
            # unknown (its row and column of the identity: no off-diagonal entries)
            sl[col - c0] = 1.0 / math.sqrt(max(abs(d0) * (1 + damping), 1e-300)) if free[col] else 0.0
        for col in range(c0, c1):
            sc = sl[col - c0]
            k = col // b
            cc = col - k * b
            if not free[col]:
                s[col] = 1.0
                ab[0, col] = 1.0
                for d in range(1, bw):
                    ab[d, col] = 0.0
                continue
            s[col] = sc
            v = hess[k, cc, cc] if k < M else 0.0
            if k >= 1:
                v += hess[k - 1, b + cc, b + cc]
            # H + damping·|diag H| (Levenberg–Marquardt with Marquardt's scaling)
            v = v * (1 + damping) if v >= 0 else v + damping * abs(v)
            ab[0, col] = v * sc * sc
            # H[col + d, col]: interval k's block at local column cc (rows cc + d < 2b) plus
            # interval k − 1's at local column b + cc (rows b + cc + d < 2b)
            lim_p = b - cc  # (not used where k = 0)
            lim_k = b2 - cc if k < M else 1
            for d in range(1, lim_p if 1 <= k < M else 1):
                ab[d, col] = (hess[k, cc + d, cc] + hess[k - 1, b + cc + d, b + cc]) * sc * sl[col + d - c0]
            if k < M:
                for d in range(lim_p if k >= 1 else 1, lim_k):
                    ab[d, col] = hess[k, cc + d, cc] * sc * sl[col + d - c0]
            else:
                for d in range(1, lim_p):
                    ab[d, col] = hess[k - 1, b + cc + d, b + cc] * sc * sl[col + d - c0]
            for d in range(max(lim_k if k < M else lim_p, 1), bw):
                ab[d, col] = 0.0
        _finish(counter)
    return _done(counter)


def assemble_banded(hess, free, damping, ab, s, threads=None):
    """Lower banded storage ab[d, c] = H[c + d, c] (d < bandwidth) of the global
    Gauss–Newton / Newton matrix from the per-interval blocks (interval m couples the
    unknowns m·b … m·b + 2b − 1, b = 3n), pinned rows and columns replaced by the identity,
    damping·|diagonal| added to the diagonal, then the symmetric Jacobi scaling ab ← S ab S
    with s = |diag|^{-1/2} (returned in ``s``). Column by column (contiguous for a
    Fortran-ordered ab, as LAPACK factorises it in place: another order goes through a
    copy), chunks of columns on the threads :func:`thread_count` gives. The bandwidth
    ab.shape[0] is the blocks' size 2b (the kernel writes every d < 2b, unchecked)."""
    if ab.shape[0] != hess.shape[1]:
        raise ValueError(f"assemble_banded: bandwidth {ab.shape[0]} != block size {hess.shape[1]}")
    N = ab.shape[1]
    out_ab = ab if ab.flags.f_contiguous and ab.dtype == np.float64 else np.empty(ab.shape, order="F")
    out_s = s if s.flags.c_contiguous and s.dtype == np.float64 else np.empty(N)
    args = (np.ascontiguousarray(hess, dtype=np.float64), np.ascontiguousarray(free, dtype=np.bool_),
            float(damping), out_ab, out_s)
    run_chunks(_assemble_banded_chunks, chunk_count(N, 64), args,
               thread_count(N * ab.shape[0] * COST_US["banded entry"], threads))
    if out_ab is not ab:
        ab[...] = out_ab
    if out_s is not s:
        s[...] = out_s


@njit(**_ENTRY)
def band_cholesky(ab, b):
    """In place, the Cholesky factor L (H = L Lᵀ) of the symmetric positive definite
    block-tridiagonal matrix H (blocks b × b) in LAPACK's lower band storage
    ab[d, c] = H[c + d, c], d < 2b (Fortran-ordered, as :func:`assemble_banded` writes it).
    Returns 0, or j + 1 where the leading minor of order j + 1 is not positive definite
    (LAPACK's ``info``; ab is then partly overwritten); a NaN pivot counts as not positive
    (dpbtrf returns 0 on NaN entries; :func:`planner.banded.band_cholesky` checks).

    L is block lower bidiagonal (no fill-in outside H's blocks), so column j, at offset
    o = j mod b in its block, has its nonzeros in rows j … j + 2b − 1 − o, through the end
    of the next block. The right-looking column algorithm updates only those (60 % of
    LAPACK's dpbtrf's multiply-adds at b = 18, SE(3); 69 % at b = 3; dpbtrf's band covers
    2b − 1 rows below every diagonal entry), and the
    rank-one updates run along contiguous columns (index expressions that are non-negative
    by construction, so the loops vectorise). Rounding differs from dpbtrf's (another
    order of the same sums)."""
    L = ab.T  # (N, 2b), C order: L[c, d] = ab[d, c]
    N = L.shape[0]
    bw = L.shape[1]
    t = np.empty(bw)
    for j in range(N):
        kn = min(bw - 1 - j % b, N - 1 - j)
        ajj = L[j, 0]
        if not ajj > 0.0:
            return j + 1
        ljj = math.sqrt(ajj)
        L[j, 0] = ljj
        inv = 1.0 / ljj
        for r in range(kn):
            v = L[j, r + 1] * inv
            L[j, r + 1] = v
            t[r] = v
        for c in range(kn):
            lc = t[c]
            if lc != 0.0:  # (a pinned unknown's column is zero)
                jc = j + 1 + c
                for r in range(kn - c):
                    L[jc, r] -= t[r + c] * lc
    return 0


@njit(**_ENTRY)
def band_solve(ab, b, x):
    """In place, x ← H⁻¹x with the factor of :func:`band_cholesky` (L y = x forward, by
    columns; Lᵀ x = y backward, by rows), over the same nonzero extents."""
    L = ab.T
    N = L.shape[0]
    bw = L.shape[1]
    for j in range(N):
        kn = min(bw - 1 - j % b, N - 1 - j)
        xj = x[j] / L[j, 0]
        x[j] = xj
        for r in range(kn):
            x[j + 1 + r] -= L[j, r + 1] * xj
    for jj in range(N):
        j = N - 1 - jj
        kn = min(bw - 1 - j % b, N - 1 - j)
        acc = x[j]
        for r in range(kn):
            acc -= L[j, r + 1] * x[j + 1 + r]
        x[j] = acc / L[j, 0]


@njit(**_ENTRY)
def curve_states(counter, nchunk, gate, se3, so3, se2, X, V, A, h, chart, k, Bt, gi, gv, xo, vo, ao, w2o):
    """Point, body velocity v, v' and covariant acceleration v' + ∇_v v of the Hermite
    curve at sample i in interval k[i] (Bt (3, T, 6): basis at h = 1 at each sample's τ),
    on the chunks of samples this call claims."""
    _open_gate(counter, gate)
    T = k.shape[0]
    n = _dim(se3, so3, se2, V)
    coef = _coeffs()
    xi = np.empty(n)
    dxi = np.empty(n)
    ddxi = np.empty(n)
    vecs = np.empty((4, n))
    Gv = np.empty((n, n))
    xe = np.empty(X.shape[1])
    xm = np.empty(X.shape[1])  # private copies (see chart_data)
    xl = np.empty(X.shape[1])
    vl = np.empty(n)
    al = np.empty(n)
    while True:
        c = _claim(counter)
        if c >= nchunk:
            break
        for i in range(c * T // nchunk, (c + 1) * T // nchunk):
            m = k[i]
            hm = h[m]
            for j in range(n):
                for d in range(3):
                    hd = 1.0 if d == 0 else (hm if d == 1 else hm * hm)
                    val = (Bt[d, i, 1] * hm * V[m, j] + Bt[d, i, 2] * hm * hm * A[m, j] + Bt[d, i, 3] * chart[m, 0, j]
                           + Bt[d, i, 4] * hm * chart[m, 1, j] + Bt[d, i, 5] * hm * hm * chart[m, 2, j]) / hd
                    if d == 0:
                        xi[j] = val
                    elif d == 1:
                        dxi[j] = val
                    else:
                        ddxi[j] = val
            for j in range(X.shape[1]):
                xm[j] = X[m, j]
            _exp(se3, so3, se2, xi, xe)
            _compose(se3, so3, se2, xm, xe, xl)
            N = _series_terms(_ad_bound(se3, so3, se2, xi))
            _horner_pair(se3, so3, se2, xi, dxi, dxi, ddxi, coef, N, vl, al, vecs[0], vecs[1], vecs[2], vecs[3])
            for j in range(n):
                al[j] += vecs[0, j]
            _matrix3(vl, gi, gv, Gv)
            for j in range(X.shape[1]):
                xo[i, j] = xl[j]
            for r in range(n):
                s_ = 0.0
                for j in range(n):
                    s_ += Gv[r, j] * vl[j]
                vo[i, r] = vl[r]
                ao[i, r] = al[r]
                w2o[i, r] = al[r] + s_
        _finish(counter)
    return _done(counter)


# ---------------------------------------------------------------------------------------
# one signature per kernel, compiled on first use
# ---------------------------------------------------------------------------------------
_f8, _i8 = kt.f8, kt.i8
_F1, _F2, _F3 = kt.F1, kt.F2, kt.F3
_I1, _I2 = kt.I1, kt.I2
_B1 = kt.B1
_COUNT = (_I1, _i8, _I1)  # the chunk counter, the number of chunks, the helpers' gate
_G = object()  # where a signature takes the group markers
#: the one signature each kernel is compiled for, per group (the group markers spliced in
#: at ``_G``; C-contiguous float64 / int64 / bool arrays, the banded matrix
#: Fortran-ordered): the callers in :mod:`planner.compiled` pass exactly these types, so
#: no call compiles another specialisation
SIGNATURES = {
    "chart_data": _COUNT + (_G, _F2, _F2, _F2, _F3),
    "evaluate": _COUNT + (_G, _F2, _F2, _F2, _F1, _F3, _F1, _I2, _F1, _I2, _F1, _F2, _f8,
                          _F2, _F1, _F1, _I1, _F2, _F1, _F1, _I1, types.boolean, types.boolean, types.boolean,
                          _F3, _F2, _F3, _F3, _F3, _F3, _F1, _F1, _B1, _F2),
    "assemble_gradient": (_F2, _B1, _F1),
    "_assemble_banded_chunks": _COUNT + (_F3, _B1, _f8, kt.FF2, _F1),
    "band_cholesky": (kt.FF2, _i8),
    "band_solve": (kt.FF2, _i8, _F1),
    "retract": (_G, _F2, _F2, _F2, _F1, _f8, _F2, _F2, _F2),
    "difference": (_G, _F2, _F2, _F2),
    "speed_bound": (_F1, _F2, _F2, _F3, _F2, _F1, _F1, _F1),
    "clearance_grid": _COUNT + (_G, _F2, _F2, _F2, _F1, _F3, _F2, _F2, _F1, _I1, _F2, _F1, _I1, _F2),
    "curve_states": _COUNT + (_G, _F2, _F2, _F2, _F1, _F3, _I1, _F3, _I2, _F1, _F2, _F2, _F2, _F2),
    "_await_chunks": (_I1, _i8, _i8),
    "_await_job": (_I1, _i8, _i8, _I1, _i8),
}


def group_markers(gid: int) -> tuple:
    """The group markers (se3, so3, se2) every group operation takes: 0 for the group's
    own, None for the others (all None: Rⁿ). numba prunes the branches of the None ones
    before it compiles, so each group's kernels hold that group's code only, and a process
    compiles only the groups it uses."""
    return tuple(0 if gid == g else None for g in (SE3, SO3, SE2))


def signature(sigs: dict, name: str, gid) -> tuple:
    """The argument types of kernel ``name`` of ``sigs`` for group ``gid``."""
    marks = tuple(types.none if m is None else _i8 for m in group_markers(gid))
    out = []
    for t in sigs[name]:
        out.extend(marks if t is _G else (t,))
    return tuple(out)


#: the kernels of the direct method with the CPU seconds compiling each adds for SE(3)
#: (2.6 GHz; the first to compile a helper pays for it): the first use splits them between
#: this process and a helper process by these
DIRECT_KERNELS = {f"{__name__}:{k}": c for k, c in (
    ("evaluate", 8.0), ("chart_data", 3.5), ("curve_states", 1.5), ("clearance_grid", 1.0),
    ("retract", 0.8), ("difference", 0.4), ("speed_bound", 0.3), ("_assemble_banded_chunks", 0.6),
    ("assemble_gradient", 0.3),
    ("band_cholesky", 0.3), ("band_solve", 0.3), ("_await_chunks", 0.1),
    ("_await_job", 0.1))}

#: the shooting method's kernels (:mod:`planner.flow_kernels`, named here so that a
#: background build compiles them with the direct method's without importing that module)
FLOW_KERNELS = {f"{__name__.rpartition('.')[0]}.flow_kernels:flow": 4.0,
                f"{__name__.rpartition('.')[0]}.flow_kernels:fd_jacobian": 5.0,
                f"{__name__}:_await_chunks": 0.1, f"{__name__}:_await_job": 0.1}

logger = logging.getLogger("planner.kernels")


def _kernel(key: str):
    """(dispatcher, signature) of ``"module:name@gid"`` (a kernel of a module with
    SIGNATURES, for group gid; a build id that is not a group's number, such as
    ``"constrained"``, takes no group markers)."""
    qualname, gid = key.split("@")
    mod, name = qualname.split(":")
    m = importlib.import_module(mod)
    return getattr(m, name), signature(m.SIGNATURES, name, int(gid) if gid.lstrip("-").isdigit() else gid)


def _is_compiled(disp, sig) -> bool:
    return tuple(sig) in disp.overloads


def _in_cache(disp, sig):
    """Whether numba's disk cache holds the kernel for ``sig`` (True / False), None if
    that cannot be told (caching off, or numba's private cache API changed)."""
    try:
        cache = disp._cache
        key = cache._index_key(tuple(sig), disp.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:
        return None


def _compile(key: str) -> bool:
    """Compile (or load from the disk cache) one kernel; True if it compiled."""
    disp, sig = _kernel(key)
    before = sum(disp._cache_misses.values())
    disp.compile(tuple(sig))
    return sum(disp._cache_misses.values()) > before


def _compile_in_child(keys) -> None:  # pragma: no cover - runs in the helper process
    for k in keys:
        _compile(k)


_PREPARED: set = set()
_PREPARE_LOCK = threading.RLock()


def prepare(kernels: dict, gid: int, what: str) -> bool:
    """Make the kernels ``{"module:name": cost}`` for group ``gid`` ready in this process:
    load them from numba's disk cache, or compile those missing (first use after
    installing or upgrading, or of another group). Compiling is announced on stderr (one
    line) and logged on the ``planner.kernels`` logger (INFO, a line per kernel); on a
    machine with two cores a helper process compiles a share of them into the disk cache
    meanwhile (the shares balanced by the costs) and this process then loads them. It
    holds the group's build lock while it compiles (no background build starts on them);
    if a background build holds it, it waits for that (one line on stderr) and loads.
    Returns True if anything compiled."""
    with _PREPARE_LOCK:
        todo = [f"{q}@{gid}" for q in kernels if f"{q}@{gid}" not in _PREPARED]
        if not todo or numba.config.DISABLE_JIT:
            return False
        pending = [k for k in todo if not _is_compiled(*_kernel(k))]
        if pending and any(_in_cache(*_kernel(k)) is not True for k in pending):
            with _group_lock(gid, what):
                return _compile_pending(todo, pending, kernels, gid, what)
        return _compile_pending(todo, pending, kernels, gid, what)


def _compile_pending(todo, pending, kernels, gid, what) -> bool:
    """:func:`prepare`'s work once ``pending`` (not compiled in this process) is known."""
    status = {k: _in_cache(*_kernel(k)) for k in pending}
    missing = [k for k in pending if status[k] is not True]
    if not missing:
        for k in pending:
            _compile(k)
        _PREPARED.update(todo)
        return False
    t0 = time.perf_counter()
    # one line on stderr, finished when done unless log records (INFO) go out meanwhile
    inline = not logger.isEnabledFor(logging.INFO)
    print(f"planner: compiling {what} (first use only, cached afterwards) ...", file=sys.stderr,
          end="" if inline else "\n", flush=True)
    logger.info("compiling %d kernels of %s (first use; numba caches them)", len(missing), what)
    costs = {f"{q}@{gid}": c for q, c in kernels.items()}
    own, theirs = list(missing), []
    child = None
    if all(status[k] is False for k in missing) and len(missing) > 1 and _NCPU >= 2:
        own, theirs = _split(missing, costs)
        child = _start_child(theirs)
        if child is None:
            own, theirs = list(missing), []
    done = 0

    def progress(k, t, verb):
        nonlocal done
        done += 1
        logger.info("%s %s (%d/%d) in %.1f s", verb, k.split(":")[1], done, len(missing),
                    time.perf_counter() - t)

    for k in own:
        t = time.perf_counter()
        _compile(k)
        progress(k, t, "compiled")
    if child is not None:
        t = time.perf_counter()
        try:
            child.wait(timeout=600)
        except subprocess.TimeoutExpired:  # pragma: no cover
            child.kill()
        logger.info("the helper process compiled %d kernels (waited %.1f s for it)", len(theirs),
                    time.perf_counter() - t)
        for k in theirs:
            t = time.perf_counter()
            progress(k, t, "compiled here (the helper process failed)" if _compile(k) else "loaded")
    for k in pending:
        _compile(k)  # those that were in the disk cache already
    _PREPARED.update(todo)
    dt = time.perf_counter() - t0
    if inline:
        print(f" done in {dt:.1f} s", file=sys.stderr, flush=True)
    logger.info("compiled %s in %.1f s", what, dt)
    return True


def _split(missing, costs):
    """(own, theirs): the largest first, each to the share that ends earlier (the helper
    process starts about half a second later: it imports numba)."""
    own, theirs = [], []
    t_own, t_theirs = 0.0, 0.5
    for k in sorted(missing, key=lambda k: -costs[k]):
        if t_own <= t_theirs:
            own.append(k)
            t_own += costs[k]
        else:
            theirs.append(k)
            t_theirs += costs[k]
    return own, theirs


#: the first lines of a background build's processes: they yield the CPU to everything
#: else the user runs. ``os.nice(10)`` alone does not do it where Linux groups the
#: scheduling by session (autogroup, ``/proc/sys/kernel/sched_autogroup_enabled``, on by
#: default in many distributions): a detached process starts a session of its own, whose
#: group then gets as much CPU as the user's whole session, whatever its nice value (a
#: first use's 8 build processes made a foreground loop 4.6× slower on 2 cores:
#: benchmarks/bench_build_yield.py). Writing the nice value to ``/proc/self/autogroup``
#: lowers the weight of the build's own group (its session holds only the build). Without
#: CAP_SYS_ADMIN the kernel takes one such write per 100 ms system-wide and refuses the
#: others with EAGAIN, so a thread retries, jittered, for up to 10 s while the compile
#: goes on. Where the kernel has no autogroup the file is absent; where autogroup is
#: switched off the write changes nothing.
YIELD_CODE = """\
if hasattr(os, 'nice'):
    os.nice(10)
def _nice_autogroup():
    import random, time
    end = time.monotonic() + 10.0
    while True:
        try:
            fd = os.open('/proc/self/autogroup', os.O_WRONLY)
            try:
                os.write(fd, b'10')
            finally:
                os.close(fd)
            return
        except BlockingIOError:
            if time.monotonic() > end:
                return
            time.sleep(0.1 + 0.05 * random.random())
        except OSError:
            return
import threading
threading.Thread(target=_nice_autogroup, daemon=True).start()
"""


def _start_child(keys, detached: bool = False, lock_fd=None, log=None):
    """A helper process compiling ``keys`` into the disk cache, or None. It imports this
    module without the package's ``__init__`` (numba and the few modules the kernels
    need, not the whole planner). ``detached``: in a session of its own, so that it
    finishes filling the cache after this process exits (a background build);
    ``lock_fd``: a descriptor it inherits (the build's lock: held while it runs); ``log``:
    a file for its output (else discarded)."""
    if not keys:
        return None
    package = __name__.rpartition(".")[0]
    code = ("import os, sys, types\n"
            + (YIELD_CODE if detached else "")  # a build yields to the solves
            + f"pkg = types.ModuleType({package!r})\n"
            "pkg.__path__ = [sys.argv[1]]\n"
            f"sys.modules[{package!r}] = pkg\n"
            f"from {package} import kernels\n"
            "kernels._compile_in_child(sys.argv[2:])\n")
    out = subprocess.DEVNULL
    try:
        if log is not None:
            out = open(log, "ab")
        return subprocess.Popen([sys.executable, "-c", code, os.path.dirname(os.path.abspath(__file__)), *keys],
                                stdin=subprocess.DEVNULL, stdout=out, stderr=out, start_new_session=detached,
                                pass_fds=() if lock_fd is None else (lock_fd,))
    except OSError:  # pragma: no cover
        return None
    finally:
        if out is not subprocess.DEVNULL:
            out.close()


# ---------------------------------------------------------------------------------------
# background builds: a first use compiles in detached processes while the solves use the
# numpy reference
# ---------------------------------------------------------------------------------------
#: seconds between two looks at a running background build (:mod:`planner.compiled`)
BUILD_POLL_S = 0.5
#: the background builds this process started: group id -> {"children", "t0", "what"}
_BUILDS: dict = {}


def compile_mode() -> str:
    """How a first use gets its kernels (environment variable ``PLANNER_COMPILE``):
    ``"background"`` (the default: detached processes compile them into numba's disk
    cache, see :func:`start_build`, while the solves use the numpy reference) or
    ``"wait"`` (this process compiles them before its first call, :func:`prepare`)."""
    return "wait" if os.environ.get("PLANNER_COMPILE", "").strip().lower() == "wait" else "background"


def cached_state(keys) -> bool | None:
    """True if every kernel of ``keys`` (``"module:name@gid"``) is compiled in this process
    or in numba's disk cache, False if one is missing, None if that cannot be told
    (caching off, or ``NUMBA_DISABLE_JIT``)."""
    if numba.config.DISABLE_JIT:  # NUMBA_DISABLE_JIT: plain Python functions, nothing to build
        return None
    for k in keys:
        disp, sig = _kernel(k)
        if _is_compiled(disp, sig):
            continue
        state = _in_cache(disp, sig)
        if state is not True:
            return state
    return True


def _lock_path(gid) -> str | None:
    """The lock file of group ``gid``'s kernels (in numba's cache directory of this
    module, so every process using this installation sees it), or None without a disk
    cache or without ``fcntl.flock`` (then no background build: the kernels compile in
    the process that needs them)."""
    if fcntl is None:  # pragma: no cover - not POSIX
        return None
    try:
        return os.path.join(evaluate._cache._cache_path, f"planner-build-{gid}.lock")
    except Exception:  # pragma: no cover - caching off, or numba's private API changed
        return None


def _try_lock(path, exclusive: bool):
    """An open descriptor of ``path`` holding its ``flock`` (exclusive or shared), or None
    if another open file holds a conflicting one (or the file cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return None
    try:
        fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def lock_held(path) -> bool:
    """Whether a process holds the build lock ``path`` (a build, or a :func:`prepare`,
    compiles those kernels now). The lock is an ``flock`` on the file, held by the build
    processes (they inherit it) and released by the system when the last one ends:
    nothing stale is left behind, whatever ends them."""
    if not os.path.exists(path):
        return False
    fd = _try_lock(path, exclusive=False)
    if fd is None:
        return True
    os.close(fd)
    return False


def build_running(gid) -> bool:
    """Whether group ``gid``'s kernels are being compiled: by a background build this
    process started, or by any process of this installation holding the group's lock."""
    mine = _BUILDS.get(gid)
    if mine is not None and any(c.poll() is None for c in mine["children"]):
        return True
    path = _lock_path(gid)
    return path is not None and lock_held(path)


def start_build(kernels: dict, gid, what: str) -> bool:
    """Start a background build of the kernels ``{"module:name": cost}`` for group
    ``gid`` unless one runs: detached processes (two on two cores, their shares balanced
    by the costs; niced) compile the missing kernels into numba's disk cache, and finish
    even if this process exits first, so the next process finds them there. They hold
    the group's lock (:func:`lock_held`; this process takes it, then hands it to them);
    their output goes to ``planner-build-<gid>.log`` beside it. Announced with one line
    on stderr and on the ``planner.kernels`` logger. Returns True if a build runs (this
    one or another process's), False if none could start (no disk cache, nothing
    missing, no process): the caller then compiles in process."""
    with _PREPARE_LOCK:
        if build_running(gid):
            return True
        keys = [f"{q}@{gid}" for q in kernels]
        missing = [k for k in keys if not _is_compiled(*_kernel(k)) and _in_cache(*_kernel(k)) is False]
        path = _lock_path(gid)
        if path is None or not missing:
            return False
        fd = _try_lock(path, exclusive=True)
        if fd is None:
            return True  # another process took it first: its build runs
        try:
            costs = {f"{q}@{gid}": c for q, c in kernels.items()}
            shares = _split(missing, costs) if len(missing) > 1 and _NCPU >= 2 else (missing, [])
            log = path[: -len(".lock")] + ".log"
            children = [c for c in (_start_child(sh, detached=True, lock_fd=fd, log=log) for sh in shares if sh)
                        if c is not None]
        finally:
            os.close(fd)  # the children hold the lock now (or nobody, if none started)
        if not children:
            return False
        for c in children:  # reap them when they end, and say if one failed
            threading.Thread(target=_reap, args=(c, what, log), daemon=True, name="planner-build-reaper").start()
        _BUILDS[gid] = {"children": children, "t0": time.perf_counter(), "what": what}
        print(f"planner: compiling {what} in the background (first use after installing; cached "
              "afterwards); until then the solves use the numpy reference", file=sys.stderr, flush=True)
        logger.info("background build of %d kernels of %s started (processes %s)", len(missing), what,
                    " ".join(str(c.pid) for c in children))
        return True


def _reap(child, what: str, log: str) -> None:
    code = child.wait()
    if code != 0:
        logger.warning("a background build process of %s ended with code %s (its output: %s)", what, code, log)


def build_finished(gid) -> None:
    """Say (stderr, logger) that the background build this process started for ``gid``
    has filled the cache, once."""
    b = _BUILDS.get(gid)
    if b is None or b.get("reported"):
        return
    b["reported"] = True
    dt = time.perf_counter() - b["t0"]
    print(f"planner: {b['what']} compiled in the background in {dt:.0f} s; the solves use them from now on",
          file=sys.stderr, flush=True)
    logger.info("background build of %s finished in %.1f s", b["what"], dt)


@contextlib.contextmanager
def _group_lock(gid, what: str):
    """Hold group ``gid``'s build lock while this process compiles its kernels ``what`` (so
    that no background build starts on them meanwhile); if a build holds it, say so on
    stderr and wait until it ends (its kernels are then in the cache)."""
    path = _lock_path(gid)
    if path is None:
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:  # pragma: no cover
        fd = None
    if fd is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            print(f"planner: waiting for the background build of {what} ...", file=sys.stderr, flush=True)
            logger.info("waiting for the background build of %s", what)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)  # blocks until the build's processes have ended
            except OSError:  # pragma: no cover
                os.close(fd)
                fd = None
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)


# ---------------------------------------------------------------------------------------
# threads: the calling thread plus helpers, chunks claimed dynamically
# ---------------------------------------------------------------------------------------
#: estimated serial time of one unit of work [µs] on one thread (the paper's SE(3) example
#: on a 2.6 GHz core, benchmarks/bench_threads.py): an interval of the chart data, of the
#: energy alone, with its gradient, with gradient and Gauss–Newton matrix; a point of a
#: clearance grid per obstacle; a curve sample; an entry of the banded matrix
COST_US = {"chart": 0.5, "energy": 1.8, "gradient": 2.6, "hessian": 8.7, "clearance sample": 0.034,
           "curve sample": 0.43, "banded entry": 0.003}
#: a call estimated to take less than this [µs] on one thread runs on one thread: below
#: it, waking a helper and sharing the chunks costs about what they save (the measured
#: crossover, benchmarks/results/threads.md)
PARALLEL_MIN_US = 200.0

_LOCAL = threading.local()
#: how long [µs] the caller polls the chunk counter for a helper finishing its last
#: chunk before it blocks, and an idle helper polls for its next job
_CHUNK_WAIT_US = 60.0
_IDLE_WAIT_US = 150.0


def chunk_count(units: int, per_chunk: int, most: int = 64) -> int:
    """Chunks of about ``per_chunk`` units (at least 1, at most ``most``). The split
    depends on the size only, not on the threads, so results are the same bit for bit
    whichever threads run the chunks."""
    return max(1, min(most, units // per_chunk))


@contextlib.contextmanager
def use_threads(n):
    """Within the block, the kernels this Python thread calls run on ``n`` threads
    (None: the automatic choice of :func:`thread_count`)."""
    old = getattr(_LOCAL, "threads", None)
    _LOCAL.threads = None if n is None else max(1, int(n))
    try:
        yield
    finally:
        _LOCAL.threads = old


def _ncpu() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


_NCPU = _ncpu()


def max_threads() -> int:
    """The most threads a call may use: the usable cores, capped by numba's thread count
    (``NUMBA_NUM_THREADS``, or :func:`numba.set_num_threads` in this thread once numba's
    threading layer runs) and by ``PLANNER_THREADS`` if set to a number."""
    from numba.np.ufunc import parallel

    # numba.get_num_threads() would start numba's threading layer: read it only once running
    started = getattr(parallel, "_is_initialized", True)
    cap = numba.get_num_threads() if started else numba.config.NUMBA_NUM_THREADS
    env = os.environ.get("PLANNER_THREADS", "")
    if env.isdigit() and int(env) > 0:
        cap = min(cap, int(env))
    return max(1, min(_NCPU, cap))


_IDLE = [-1.0, 1]


def idle_cores() -> int:
    """Cores not busy with other work: the usable cores minus the other runnable tasks
    (Linux: /proc/loadavg's instantaneous count, less the calling thread and this
    process's busy helper threads), at least 1; read at most every 20 ms."""
    now = time.monotonic()
    if now - _IDLE[0] < 0.02:
        return _IDLE[1]
    try:
        with open("/proc/loadavg", "rb") as f:
            running = int(f.read().split()[3].split(b"/")[0])
        idle = max(1, _NCPU - max(0, running - 1 - sum(_HELPERS.busy)))
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        idle = _NCPU
    _IDLE[0], _IDLE[1] = now, idle
    return idle


def thread_count(work_us: float, threads=None) -> int:
    """Threads for a call estimated to take ``work_us`` µs on one thread: ``threads`` if
    given, else the count set by :func:`use_threads`, else one below
    :data:`PARALLEL_MIN_US` and otherwise the idle cores (never more than
    :func:`max_threads`): helpers that would compete with other processes for a core
    slow the call down instead of speeding it up."""
    if threads is None:
        threads = getattr(_LOCAL, "threads", None)
    if threads is not None:
        return max(1, threads)
    if work_us < PARALLEL_MIN_US:
        return 1
    cap = max_threads()
    return 1 if cap == 1 else min(cap, idle_cores())


class _Job:
    __slots__ = ("fn", "args", "number", "closed", "error")

    def __init__(self, fn, args, number):
        self.fn = fn
        self.args = args
        self.number = number
        self.closed = False  # the caller has returned: a helper not yet started skips it
        self.error = None


def _helper(q, slot):
    """A helper thread: takes jobs from its queue and calls their kernel (which claims
    chunks until none are left). Between jobs it polls without the GIL for a while
    (:func:`_await_job`), then blocks on the queue. It does nothing else in Python, so it
    is ready for the next call of a burst a few µs after its caller."""
    last = 0  # the number of the last job taken; the caller writes the next's in signal[slot]
    i = slot // 8
    while True:
        try:
            job = q.get_nowait()
        except queue.Empty:
            if _HELPERS.idle_spins:
                _await_job(_HELPERS.signal, slot, last, _HELPERS.gate, _HELPERS.idle_spins)
            try:
                job = q.get_nowait()
            except queue.Empty:
                job = q.get()
        last = job.number
        if job.closed:
            continue
        _HELPERS.busy[i] = True
        try:
            job.fn(*job.args)
        except BaseException as e:  # pragma: no cover - the kernels do not raise
            job.error = e
        _HELPERS.busy[i] = False


class _Helpers:
    """Helper threads (started on first use, blocked on their queues when idle) and the
    lock that gives them to one call at a time."""

    def __init__(self):
        self.lock = threading.Lock()
        self.queues = []
        self.busy = []  # per helper: not blocked on its queue (each writes its own entry)
        self.signal = np.zeros(8 * 64, dtype=np.int64)  # helper i's latest job at [8i] (own cache line)
        self.gate = np.zeros(8, dtype=np.int64)  # the job whose caller is inside its kernel
        self.jobs = 0
        self.idle_spins = self.chunk_spins = 0  # polls per wait (0 until the kernels are compiled)

    def calibrate(self):
        """Polls per wait from the time 10⁵ polls take here."""
        c = np.zeros(2, dtype=np.int64)
        t = time.perf_counter()
        _await_chunks(c, 1, 100000)
        per = max((time.perf_counter() - t) / 100000, 1e-10)
        self.chunk_spins = int(_CHUNK_WAIT_US * 1e-6 / per)
        self.idle_spins = int(_IDLE_WAIT_US * 1e-6 / per)

    def submit(self, k, job):
        """Give ``job`` to k helpers (started on first use)."""
        while len(self.queues) < k:
            slot = 8 * len(self.queues)
            q = queue.SimpleQueue()
            self.busy.append(False)
            threading.Thread(target=_helper, args=(q, slot), daemon=True,
                             name=f"planner-kernels-{len(self.queues) + 1}").start()
            self.queues.append(q)
        for i, q in enumerate(self.queues[:k]):
            q.put(job)
            self.signal[8 * i] = job.number


_HELPERS = _Helpers()
if hasattr(os, "register_at_fork"):  # a forked child has none of the parent's threads
    os.register_at_fork(after_in_child=lambda: (_HELPERS.__init__(), _BUILDS.clear()))


def run_chunks(kernel, nchunk: int, args: tuple, threads: int) -> None:
    """Run ``kernel(counter, nchunk, gate, *args)`` on ``threads`` threads: the calling
    thread and up to threads − 1 helpers call it, and each call claims chunks from the
    shared counter until none are left, and returns how many are done. The caller never
    waits for a helper that has not claimed a chunk (a helper busy elsewhere, or slow to
    start because the cores are busy, simply gets none), only for chunks a helper is still
    computing.
    While another call uses the helpers, this one runs on the calling thread alone, so any
    number of Python threads may call the kernels at once."""
    counter = np.zeros(4, dtype=np.int64)  # [next chunk, chunks done, -, job number]
    full = (counter, nchunk, _HELPERS.gate) + args
    if threads <= 1 or nchunk <= 1 or not _HELPERS.lock.acquire(blocking=False):
        kernel(*full)
        return
    try:
        _HELPERS.jobs += 1
        counter[3] = _HELPERS.jobs
        job = _Job(kernel, full, _HELPERS.jobs)
        if not _HELPERS.chunk_spins and _await_job.overloads and _await_chunks.overloads:
            _HELPERS.calibrate()
        _HELPERS.submit(min(threads, nchunk) - 1, job)
        done = 0
        try:
            done = kernel(*full)
            if done < nchunk and _HELPERS.chunk_spins:  # a helper is finishing a chunk: poll
                done = nchunk if _await_chunks(counter, nchunk, _HELPERS.chunk_spins) else done
            while done < nchunk and job.error is None:  # a helper was preempted in a chunk
                time.sleep(50e-6)
                done = nchunk if _await_chunks(counter, nchunk, 1) else done
        finally:
            job.closed = True
        if job.error is not None:  # pragma: no cover
            raise job.error
    finally:
        _HELPERS.lock.release()
