"""Initial guesses of the unicycle's direct methods: unwrapped targets, tangent curves, warm starts.

Targets (:func:`unicycle_targets`): the waypoints with headings unwrapped so that each
segment turns the short way, plus optional extra 2π windings per segment.

Tangent-curve guess (:func:`_planar_guess` for the dense formulation, :func:`_knot_guess`
for the banded one). Per segment i a quintic Hermite planar curve c(τ) through P_i, P_{i+1}
with c' = s_i e(θ_i) at the ends (s_i the mean of the neighbouring chord speeds, the end
speeds at T_0, T_N) and c'' = u ω e⊥(θ) at T_0, T_N (0 in between). A curve whose
velocity is u e(θ) has

    u = ±|c'|,  u' = c'·c''/u,  u'' = (|c''|² + c'·c''' − u'²)/u,
    ω = (c' × c'')/u²,  ω' = (c' × c''')/u² − 2(c' × c'')u'/u³,
    ω'' = (c'' × c''' + c' × c'''')/u² − 4(c' × c''')u'/u³ − 2(c' × c'')u''/u³ + 6(c' × c'')u'²/u⁴,

so (u, ω) and their derivatives at the knots follow from the curve's. Where the tangent is
unusable (turning on the spot, cusps) θ is instead the quintic with θ' = ω at the ends and u
the quintic between the end speeds (the SQP then moves the positions in place).

Warm starts (:func:`_nodal_from_trajectory`, :func:`_banded_from_trajectory`): a
trajectory's one-sided Hermite data (and, banded, its knot poses) at the knots.
"""

from __future__ import annotations

import numpy as np

from ..errors import ProblemError, SolverDiagnostics, SolverError
from ..interpolation import hermite_basis
from ..problem import Problem
from .quadrature import wrap

#: knot spacing of the coarse level of the direct methods' two-level solve [s]
COARSE_DT = 0.04

#: speed scales of the successive tangent-curve guesses (the first collision-free one is used)
GUESS_SCALES = (1.0, 0.7, 1.4, 0.5, 2.0)


def unicycle_targets(problem: Problem, theta_path=None) -> np.ndarray:
    """Waypoints with unwrapped headings: each segment turns the short way (default)."""
    W = problem.waypoints.copy()
    th = W[:, 2].copy()
    for i in range(1, th.size):
        th[i] = th[i - 1] + wrap(W[i, 2] - th[i - 1])
    W[:, 2] = th
    return W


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


def targets_from_guess(problem: Problem, targets: np.ndarray, guess) -> np.ndarray:
    """``targets`` with each heading moved by a multiple of 2π to the nearest of the
    ``guess`` trajectory's heading at the waypoint time (the guess fixes the windings)."""
    from .trajectory import UnicycleTrajectory

    if not isinstance(guess, UnicycleTrajectory):
        raise ProblemError(f"guess: expected a UnicycleTrajectory, got {type(guess).__name__}")
    th_guess = guess.state_arrays(problem.times)["theta"]
    targets[:, 2] = targets[:, 2] + 2 * np.pi * np.round((th_guess - targets[:, 2]) / (2 * np.pi))
    return targets


def first_feasible_guess(build, feasible) -> np.ndarray:
    """``build(scale)`` for the first scale of :data:`GUESS_SCALES` with ``feasible(z)``;
    SolverError if none is collision-free."""
    for scale in GUESS_SCALES:
        z = build(scale)
        if feasible(z):
            return z
    raise SolverError(
        "unicycle direct: could not build a collision-free initial guess (planar curves "
        "tangent to the waypoint headings all cross an obstacle); pass guess=",
        SolverDiagnostics(method="unicycle direct", message="no collision-free guess"),
    )


def _end_data(problem: Problem, targets, speed_scale):
    """Chord speeds, knot speeds s_i, headings e(θ_i) and knot accelerations of the
    tangent curves (reversing ends keep their sign)."""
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
    return chord, s, e, acc


def _segment_speeds(problem: Problem, targets, i, tau, ends, wind: bool):
    """(c, θ, u, u', u'', ω, ω', ω'') of segment i's tangent curve at local times τ (see the
    module docstring). With ``wind`` θ is the tangent's angle plus, where the targets wind an
    extra 2πn on the segment, the smooth ramp 2πn·(10τ³ − 15τ⁴ + 6τ⁵) (added to ω and its
    derivatives too); without it θ is None on the tangent branch."""
    T = problem.times
    P = targets[:, :2]
    th = targets[:, 2]
    N = problem.num_segments
    chord, s, e, acc = ends
    hseg = T[i + 1] - T[i]
    s0 = s[i] if abs(s[i]) > 1e-9 else 1e-3 * chord[i]
    s1 = s[i + 1] if abs(s[i + 1]) > 1e-9 else 1e-3 * chord[i]
    B = hermite_basis(tau, np.full(tau.shape, hseg), order=4)  # (5, n, 6)
    data = np.stack([P[i], s0 * e[i], acc[i], P[i + 1], s1 * e[i + 1], acc[i + 1]], 0)  # (6, 2)
    d0, d1, d2, d3, d4 = (B[k] @ data for k in range(5))
    sgn = np.sign(s0) if s0 != 0 else 1.0
    uu = sgn * np.linalg.norm(d1, axis=-1)
    with np.errstate(all="ignore"):
        cr = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
        dot = lambda a, b: np.sum(a * b, -1)  # noqa: E731
        u1 = dot(d1, d2) / uu
        u2 = (dot(d2, d2) + dot(d1, d3) - u1**2) / uu
        Nn, N1, N2 = cr(d1, d2), cr(d1, d3), cr(d2, d3) + cr(d1, d4)
        r = Nn / uu**2
        r1 = N1 / uu**2 - 2 * Nn * u1 / uu**3
        r2 = N2 / uu**2 - 4 * N1 * u1 / uu**3 - 2 * Nn * u2 / uu**3 + 6 * Nn * u1**2 / uu**4
        ang = np.unwrap(np.arctan2(sgn * d1[:, 1], sgn * d1[:, 0])) if wind else None
    theta = None
    if not np.all(np.isfinite([u1, u2, r, r1, r2])) or np.min(np.abs(uu)) < 1e-6 * (1 + chord[i]):
        dth = np.array([th[i], problem.v0[2] if i == 0 else (th[i + 1] - th[i]) / hseg, 0.0,
                        th[i + 1], problem.vT[2] if i == N - 1 else (th[i + 1] - th[i]) / hseg, 0.0])
        dsp = np.array([s[i], 0.0, 0.0, s[i + 1], 0.0, 0.0])
        uu, u1, u2 = B[0] @ dsp, B[1] @ dsp, B[2] @ dsp
        r, r1, r2 = B[1] @ dth, B[2] @ dth, B[3] @ dth
        theta = B[0] @ dth
    elif wind:
        ang = ang + th[i] - ang[0]
        n = ang[-1] - th[i + 1]  # extra turns the tangent does not make (a multiple of 2π)
        theta = ang - n * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        r = r - n * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / hseg
        r1 = r1 - n * (60 * tau - 180 * tau**2 + 120 * tau**3) / hseg**2
        r2 = r2 - n * (60 - 360 * tau + 360 * tau**2) / hseg**3
    return d0, theta, uu, u1, u2, r, r1, r2


def _fill_speeds(z, sl, ks, uu, u1, u2, r, r1, r2):
    """Write (u, u', ω, ω') at knots ``ks`` of a segment, the second derivatives as left
    limits at ks[1:] and the right limit at ks[0]."""
    z[sl["u"][ks]], z[sl["u1"][ks]] = uu, u1
    z[sl["r"][ks]], z[sl["r1"][ks]] = r, r1
    z[sl["u2"][ks[1:]]], z[sl["r2"][ks[1:]]] = u2[1:], r2[1:]
    z[sl["u2r"][ks[0]]], z[sl["r2r"][ks[0]]] = u2[0], r2[0]


def _fix_end_speeds(z, sl, problem: Problem):
    z[sl["u"][0]], z[sl["r"][0]] = problem.v0[0], problem.v0[2]
    z[sl["u"][-1]], z[sl["r"][-1]] = problem.vT[0], problem.vT[2]


def _planar_guess(problem: Problem, disc, targets, speed_scale=1.0):
    """Nodal data (dense formulation, :class:`~planner.unicycle.direct_dense.UnicycleDiscretisation`)
    of the tangent curves through the waypoints."""
    mesh = disc.mesh
    ends = _end_data(problem, targets, speed_scale)
    z = np.zeros(disc.nz)
    sl = disc.slots
    for i in range(problem.num_segments):
        k0, k1 = mesh.waypoint_knots[i], mesh.waypoint_knots[i + 1]
        ks = np.arange(k0, k1 + 1)
        tau = (mesh.knots[ks] - problem.times[i]) / (problem.times[i + 1] - problem.times[i])
        _, _, *speeds = _segment_speeds(problem, targets, i, tau, ends, wind=False)
        _fill_speeds(z, sl, ks, *speeds)
    _fix_end_speeds(z, sl, problem)
    return z


def _knot_guess(problem: Problem, lay, targets, speed_scale=1.0) -> np.ndarray:
    """Banded unknowns (:class:`~planner.unicycle.banded.BandedLayout`) of the tangent curves
    through the waypoints: knot positions on the curve, knot headings its tangent's angle
    plus the winding ramp. The poses need not be consistent with (u, ω): the SQP closes the
    defects."""
    mesh = lay.mesh
    ends = _end_data(problem, targets, speed_scale)
    z = np.zeros(lay.nz)
    sl = lay.slots
    for i in range(problem.num_segments):
        k0, k1 = mesh.waypoint_knots[i], mesh.waypoint_knots[i + 1]
        ks = np.arange(k0, k1 + 1)
        tau = (mesh.knots[ks] - problem.times[i]) / (problem.times[i + 1] - problem.times[i])
        d0, theta, *speeds = _segment_speeds(problem, targets, i, tau, ends, wind=True)
        z[sl["p"][ks, 0]], z[sl["p"][ks, 1]], z[sl["p"][ks, 2]] = d0[:, 0], d0[:, 1], theta
        _fill_speeds(z, sl, ks, *speeds)
    z[sl["p"][mesh.waypoint_knots]] = targets
    _fix_end_speeds(z, sl, problem)
    return z


def _hermite_data_from_trajectory(z, sl, traj, t):
    """Write the one-sided Hermite data of ``traj``'s u and ω at the knots ``t`` into ``z``
    (left limits; right limits of the second derivatives where the layout doubles them)."""
    eps = 1e-12 * max(1.0, abs(t[-1]))
    left = traj.state_arrays(np.clip(t - eps, t[0], t[-1]))
    right = traj.state_arrays(np.clip(t + eps, t[0], t[-1]))
    for name in ("u", "r"):
        z[sl[name]], z[sl[name + "1"]], z[sl[name + "2"]] = left[name][:, 0], left[name][:, 1], left[name][:, 2]
        z[sl[name + "2r"]] = np.where(sl[name + "2r"] != sl[name + "2"], right[name][:, 2], z[sl[name + "2r"]])


def _nodal_from_trajectory(disc, traj) -> np.ndarray:
    """Dense-formulation nodal data sampled from a trajectory."""
    z = np.zeros(disc.nz)
    _hermite_data_from_trajectory(z, disc.slots, traj, disc.mesh.knots)
    _fix_end_speeds(z, disc.slots, disc.problem)
    return z


def _banded_from_trajectory(lay, traj, targets) -> np.ndarray:
    """Banded unknowns sampled from a trajectory (knot poses, one-sided Hermite data)."""
    mesh = lay.mesh
    z = np.zeros(lay.nz)
    sl = lay.slots
    t = mesh.knots
    cur = traj.state_arrays(t)
    z[sl["p"][:, 0]], z[sl["p"][:, 1]], z[sl["p"][:, 2]] = cur["p"][:, 0], cur["p"][:, 1], cur["theta"]
    _hermite_data_from_trajectory(z, sl, traj, t)
    z[sl["p"][mesh.waypoint_knots]] = targets
    _fix_end_speeds(z, sl, lay.problem)
    return z
