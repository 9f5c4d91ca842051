"""The direct method: Newton / Gauss–Newton on the discrete energy of a C² Hermite curve.

Unknowns are the nodal data (x_k, v_k, a_k) of :mod:`planner.discretisation`; waypoint
knots keep x_k = x_i and the end knots keep v = v0, vT, so the waypoints and the end
velocities hold exactly. Each iteration solves a block-banded system H c = −g (bandwidth
6·dim, banded Cholesky, O(M) per iteration; the factor is reused while the iteration
contracts fast) for a variation field c, and updates on the group,
x_k ← x_k·Exp(α η_k), with the body velocity and its derivative moved to first order with
it. The line search refuses any step that puts a quadrature point inside an obstacle (the
potentials are +∞ on the surface).

The matrix (issue 17): Newton's, the symmetric part of the second variation
(:func:`planner.discretisation.newton_point_matrices`: the ⟨𝕀w₂, δ²w₂⟩ and σ-terms and
the potentials' whole Hessians along the exponential), or Gauss–Newton's (residual
Jacobians plus the potentials' PSD Hessians, always positive semi-definite). The
safeguard ("hybrid", measured against a Levenberg–Marquardt shift alone in
benchmarks/bench_newton.py): Newton where its matrix is positive definite and its full
step is taken; where the Cholesky factorisation fails or the line search shortens a
Newton step, Gauss–Newton, and back to Newton after a full Gauss–Newton step (on a fine
mesh, where Newton's matrix costs more, only once Gauss–Newton contracts slowly; once a
level has seen Gauss–Newton's full steps contract slowly near its solution, the ladder's
finer levels start with Newton's matrix, as Gauss–Newton's would contract as slowly there:
one full step contracting slower than ×0.3 with |g| 100× below the level's start, noted
``slow_gauss_newton`` in that level's notes); a
Levenberg–Marquardt shift H + μ|diag H| if even that matrix is not positive definite, or
after a shortened step; it is dropped after a full step whose decrease the model predicted
(the ratio of actual to predicted decrease near 1), else it decays by ×10 per full step.
Two rules for the problems where that alternation stalls (seeded random problems beyond
the suite's, benchmarks/results/stress.md): full Gauss–Newton steps that crawl along a flat
valley (each contracting slower than ×0.9 and aligned with the last) are doubled while J
falls; a level whose Newton steps the line search has shortened four times (Newton and
Gauss–Newton steps alternating along a curved valley) goes on as a trust region: a new
Newton matrix at every step, shifted by μ|diag H| with μ from the ratio of actual to
predicted decrease (Nielsen's update).
With ``PLANNER_NEWTON=corrected`` (off by default), Newton steps get one defect correction
with the gradient's directional derivative along the step in the solver's retraction (one
more gradient evaluation, :func:`_corrected_step`): the second variation is the Jacobian of
that system only up to the interpolation error, which makes the coarse levels' Newton tails
linear (×0.05–0.07 per step at h ≈ 0.1); corrected, they are quadratic, but each correction
costs about what the iteration it saves does (benchmarks/results/newton.md, 2026-12-24).
"""

from __future__ import annotations

import os
import time

import numpy as np

from . import compiled, kernels
from .clearance_bound import proven_clear
from .discretisation import Mesh, _evaluate, evaluate_curve, fine_clearance
from .errors import ProblemError, SolverDiagnostics, SolverError
from .groups import Euclidean
from .problem import Problem
from .progress import report
from .push_out import collision_free_guess
from .trajectory import SolverInfo, Trajectory


#: rounds of local mesh refinement where a converged curve dips between quadrature points
REFINEMENTS = 3
#: the transfer takes a coarse level refined where it dipped only if J rose by at most this
#: fraction: a larger rise is another way round the obstacles (on random SE(2) clutter the
#: rejected ones rose by 92 % and 108 %, the kept ones by at most 6 %; the push-out keeps
#: the coarse solution's sides)
REFINED_RISE = 0.1
#: Levenberg–Marquardt shift μ of the Jacobi-scaled matrix (H + μ|diag H|): its floor, and
#: its first value when the banded Cholesky fails or a step is shortened
MU_MIN = 1e-12
MU_FIRST = 1e-4
#: after a full step whose decrease was within this factor of the model's prediction (ratio
#: ρ in (RHO_GOOD, 1/RHO_GOOD)), the shift drops to MU_MIN; otherwise it falls ×10 per full
#: step and rises ×10 per shortened one
RHO_GOOD = 0.5
#: after this many shortened Newton steps a level keeps Newton's matrix, as a trust region
THRASH = 4
#: full Gauss–Newton steps contracting slower than this crawl: the next is doubled while J falls
CRAWL_RATE = 0.9
#: ... and at least this cosine with the step before
ALIGNED = 0.9
#: the longest step a crawl doubles to, in units of the full step
EXPAND_MAX = 1024.0
#: J-stationary stop on spaces with a cost resolution (robots, :func:`_gauss_newton`): the
#: pace of J over STATIONARY_WINDOW iterations, extrapolated over STATIONARY_HORIZON more,
#: would lower J by less than STATIONARY_REL of itself (the horizon: the iteration budget
#: this rule was measured with, benchmarks/results/stress_robot.md)
STATIONARY_WINDOW = 10
STATIONARY_REL = 1e-6
STATIONARY_HORIZON = 100
#: the geometric-tail stop needs |g| below this fraction of the level's first |g|
TAIL_GRADIENT = 1e-2
#: the direct method's default iteration budget per level (a curved, nearly flat valley of
#: J took 107 on one random SE(3) problem in 18,100, benchmarks/results/stress.md; the
#: budget binds only where a level would otherwise end unconverged)
MAX_ITER = 200
#: the iteration budget of the stages whose solution only starts the next one (the coarse
#: levels, their refinement and the obstacle-free start: ending unconverged there is no
#: error); at most ``max_iter``
STAGE_MAX_ITER = 100
#: step tolerance of the ladder's coarse levels (their solutions only start the next level)
COARSE_TOL = 1e-3
#: step tolerance of the obstacle-free level: like a coarse level's, its solution only
#: starts the level with the obstacles (after the repair where it crosses one)
FREE_TOL = COARSE_TOL
#: the Newton steps' defect correction (:func:`_corrected_step`, ``PLANNER_NEWTON=corrected``;
#: off by default: on the paper's examples it saves at most the iterations it costs, see
#: benchmarks/results/newton.md): the size max|εc| of its finite-difference step along c,
#: and the relative correction below which a level stops correcting (its matrix is then as
#: good as the Jacobian)
CORRECTION_FD = 1e-6
CORRECTION_MIN = 1e-2
#: Gauss–Newton's contraction rate above which a full step leads to Newton
NEWTON_RATE = 0.3
#: below this estimated extra cost [µs] of the matrix, Newton rebuilds it at every step
NEWTON_REBUILD_US = 50.0


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def internal_waypoints(problem: Problem, windings=None) -> np.ndarray:
    """Waypoints as the solver pins them. On SE(2) the heading is unwrapped so that each
    segment turns the short way, plus 2π·windings[i] on segment i."""
    W = problem.waypoints.copy()
    if problem.space.unwrapped_heading:
        th = W[:, 2].copy()
        wnd = np.zeros(problem.num_segments) if windings is None else np.asarray(windings, float)
        for i in range(1, th.size):
            th[i] = th[i - 1] + _wrap(W[i, 2] - th[i - 1]) + 2 * np.pi * wnd[i - 1]
        W[:, 2] = th
    return W


def geodesic_guess(problem: Problem, mesh: Mesh, waypoints: np.ndarray, log_segments=None):
    """Nodal data along one-parameter subgroups x_i·Exp(s ξ_i) between waypoints.

    Args:
        log_segments: optional ξ_i per segment (to choose another homotopy class);
            default log(x_i⁻¹ x_{i+1}), the shortest rotation.
    """
    space = problem.space
    M = mesh.num_intervals
    V = np.zeros((M + 1, space.dim))
    A = np.zeros((M + 1, space.dim))
    wk = mesh.waypoint_knots
    if log_segments is not None:
        logs = np.asarray(log_segments, float)
    elif compiled.supports_space(space):
        logs = compiled.difference(space, waypoints[:-1], waypoints[1:])
    else:
        logs = space.difference(waypoints[:-1], waypoints[1:])
    seg = np.append(mesh.segment_of_interval, problem.num_segments - 1)  # segment of each knot
    T = np.diff(problem.times)
    s = (mesh.knots - problem.times[seg]) / T[seg]
    seg_vel = logs / T[:, None]
    V[:] = seg_vel[seg]
    xis = s[:, None] * logs[seg]
    if compiled.supports_space(space):
        X = compiled.integrate(space, waypoints[seg], xis)
    else:
        X = space.integrate(waypoints[seg], xis)
    X[wk] = waypoints
    for i in range(1, problem.num_segments):
        V[wk[i]] = 0.5 * (seg_vel[i - 1] + seg_vel[i])
    V[0] = problem.v0
    V[-1] = problem.vT
    return X, V, A


class _Layout:
    """The banded Gauss–Newton system's layout, built once per mesh: which nodal unknowns
    are pinned (waypoint points, end velocities). Interval k's local 6n×6n block couples
    knots k and k+1, i.e. global unknowns k·3n … k·3n + 6n − 1, so its local entry (r, c)
    lands in the banded (lower) storage at ab[r − c, k·3n + c]."""

    def __init__(self, problem: Problem, mesh: Mesh):
        n = problem.space.dim
        M = mesh.num_intervals
        self.b = b = 3 * n
        self.M = M
        self.N = (M + 1) * b
        self.bw = 2 * b
        free = np.ones((M + 1, 3, n), dtype=bool)
        free[mesh.waypoint_knots, 0, :] = False
        free[0, 1, :] = False
        free[-1, 1, :] = False
        self.free = free.reshape(-1)


def _assemble_gradient(ev, layout: _Layout):
    """Global gradient (zero on pinned unknowns)."""
    g = np.empty(layout.N)
    compiled.assemble_gradient(ev.gradient, layout.free, g)
    return g


def _strategy() -> str:
    """The matrix strategy, PLANNER_NEWTON (for the measurements, benchmarks/bench_newton.py):
    "hybrid" (default; Newton with a Gauss–Newton fallback), "corrected" (hybrid, with the
    Newton steps' defect correction, :func:`_corrected_step`), "lm" (Newton with a
    Levenberg–Marquardt shift only), "gn" (Gauss–Newton only, the solver before Newton).
    Returns the matrix strategy ("corrected" is "hybrid"'s)."""
    s = os.environ.get("PLANNER_NEWTON", "hybrid")
    return "hybrid" if s == "corrected" else s


def _corrects_steps() -> bool:
    """Whether Newton steps get the defect correction (``PLANNER_NEWTON=corrected``)."""
    return os.environ.get("PLANNER_NEWTON", "") == "corrected"


def _cheap_matrix(mesh: Mesh) -> bool:
    """Whether the Newton matrix costs about what an iteration's overhead does (small
    meshes: a new one at every step pays; on fine meshes the chord rule decides)."""
    return mesh.num_intervals * (kernels.COST_US["hessian"] - kernels.COST_US["gradient"]) < NEWTON_REBUILD_US


def _first_matrix(problem: Problem, mesh: Mesh, gauss_newton_slow: bool = False):
    """The matrix kind of a level's first evaluation: Newton on small meshes, Gauss–Newton
    (cheaper; the solver moves to Newton where it contracts slowly) on fine ones, but
    Newton there too where a coarser level of the same problem found Gauss–Newton slow
    near its solution (``gauss_newton_slow``: its notes' ``slow_gauss_newton``)."""
    if problem.space.transcription is not None:
        return True
    if (_cheap_matrix(mesh) or gauss_newton_slow or _strategy() == "lm") and _strategy() != "gn":
        return "newton"
    return "gauss-newton"


def _matrix_evaluation(problem, mesh, X, V, A, ev, kind):
    """``ev`` (the evaluation at X, V, A) with its matrix of ``kind`` ("newton",
    "gauss-newton"; True: the transcription's own): Gauss–Newton's from a Newton
    evaluation is the one it kept (:attr:`CurveEvaluation.gauss_newton`), else a new
    evaluation."""
    if kind is True:
        ev.hessian = ev.matrix_builder()
        return ev
    if kind == "gauss-newton" and ev.hessian is not None and ev.matrix_kind == "newton" and ev.gauss_newton:
        # the Gauss–Newton matrix the Newton evaluation kept (no second evaluation)
        ev.hessian, ev.gauss_newton, ev.matrix_kind = ev.gauss_newton(), None, "gauss-newton"
        return ev
    ev.hessian = ev.gauss_newton = None
    return _evaluate(problem, mesh, X, V, A, True, kind)


def _assemble(ev, layout: _Layout, damping: float, keep: bool = False):
    """Global gradient and Jacobi-scaled banded (lower) Gauss–Newton matrix: LAPACK's
    lower band storage ab[r − c, c] = H[r, c], pinned rows and columns replaced by the
    identity, the diagonal times (1 + damping), then ab ← S ab S with S = diag(H)^{-1/2}
    (the unknowns η, η', η'' have very different magnitudes)."""
    g = _assemble_gradient(ev, layout)
    # Fortran order: LAPACK factorises it in place (a reused buffer, see compiled.scratch)
    ab = compiled.scratch("banded", (layout.bw, layout.N), order="F")
    s = np.empty(layout.N)
    compiled.assemble_banded(np.ascontiguousarray(ev.hessian), layout.free, float(damping), ab, s)
    if not keep:
        ev.hessian = ev.gauss_newton = None  # consumed (the buffers are reused by the next matrix)
    return g, ab, s


def _retract(space, X, V, A, c: np.ndarray, alpha: float):
    """x ← x·Exp(αη), v ← v + α(η' + [v, η]), v' ← v' + α(η'' + [v', η] + [v, η'])
    (compiled where :mod:`planner.kernels` has the group, else the numpy reference)."""
    if compiled.supports_space(space):
        return compiled.retract(space, X, V, A, c, alpha)
    return _retract_reference(space, X, V, A, c, alpha)


def _retract_reference(space, X, V, A, c: np.ndarray, alpha: float):
    """The numpy reference of :func:`_retract`."""
    n = space.dim
    c = alpha * c.reshape(X.shape[0], 3, n)
    eta, deta, ddeta = c[:, 0], c[:, 1], c[:, 2]
    br = space.algebra.bracket
    Xn = space.integrate(X, eta)
    Vn = V + deta + br(V, eta)
    An = A + ddeta + br(A, eta) + br(V, deta)
    return Xn, Vn, An


def _corrected_step(problem, mesh, fixed, X, V, A, g, c, cb, sc):
    """One defect correction of the Newton step c = −H⁻¹g: c + H⁻¹(−g − J c), J c the
    directional derivative of the gradient in the solver's retraction (one gradient
    evaluation at x·Exp(εc), forward difference). Returns (step, relative correction
    max|δc|/max|c|, or None where the point off the curve was not evaluated).

    H, the second variation along the Hermite field of the step, is not that Jacobian:
    the retraction moves the curve by a field equal to the Hermite field only up to the
    interpolation error (O(h²) for smooth steps, O(1) next to the pinned knots; see
    tests/test_newton.py), so the plain Newton iteration converges linearly at that rate
    (≈ 0.05–0.07 per step on the ladder's coarse levels, h ≈ 0.1), on top of its quadratic
    term. With J c exact the corrected step is the Newton step of the retracted system up to
    (‖I − H⁻¹J‖)², which restores the quadratic convergence."""
    cn = float(np.abs(c).max())
    if not cn > 0:
        return c, None
    eps = CORRECTION_FD / cn
    Xe, Ve, Ae = _retract(problem.space, X, V, A, c, eps)
    eve = _evaluate(problem, mesh, Xe, Ve, Ae, True, False)
    if not eve.feasible:
        return c, None
    r = -g - (_assemble_gradient(eve, fixed) - g) / eps
    dc = sc * compiled.band_solve(cb, fixed.b, sc * r)
    q = float(np.abs(dc).max()) / cn
    cc = c + dc
    if q > 0.5 or not float(g @ cc) < 0:  # not a small correction, or no descent: the plain step
        return c, q
    return cc, q


def _j_stationary(history: list, it: int, max_iter: int, gnorm: float, gnorm0: float) -> str | None:
    """Whether J is stationary on a space whose distances are not smooth (a robot's hull
    and box contacts: the witness features switch, the gradient jumps and the steps cycle
    or contract slowly, while J no longer moves); the note to stop with, else None.

    ``history``: J after each iteration (more than :data:`STATIONARY_WINDOW` of them);
    ``it``: this iteration; ``gnorm``, ``gnorm0``: |g| now and at the level's start.
    Extrapolated, J would fall by less than :data:`STATIONARY_REL` of itself:

    - at the pace of the last STATIONARY_WINDOW iterations over another
      :data:`STATIONARY_HORIZON` of them (a fixed horizon, the same test at every
      iteration); or
    - from STATIONARY_WINDOW iterations before that horizon (or ``max_iter`` if lower)
      on, where the alternative was no answer under the budget it was measured with, by
      the geometric tail Δ·r/(1 − r) of its last three decreases Δ where they contract
      (r < 1), and only once |g| is below :data:`TAIL_GRADIENT` of the level's start.
      The tail estimate, taken at every iteration, stopped crawls that went on to lower
      J by up to 1.4e-3 of itself; without the gradient condition it stopped UR5 seed
      72's final level at J 1737 with |g| 6× its start, which its refinement rounds then
      took to 675 (benchmarks/results/stress_robot.md).
    """
    J = abs(history[-1])
    pace = (history[-1 - STATIONARY_WINDOW] - history[-1]) / STATIONARY_WINDOW
    if pace * STATIONARY_HORIZON < STATIONARY_REL * J:
        return "J stationary"
    d = np.diff(history[-4:])
    if min(max_iter, STATIONARY_HORIZON) - it < STATIONARY_WINDOW and np.all(d < 0) and gnorm < TAIL_GRADIENT * gnorm0:
        r = max(d[1] / d[0], d[2] / d[1])
        if r < 1 and -d[2] * r / (1 - r) < STATIONARY_REL * J:
            return "J stationary (geometric tail, late in the level)"
    return None


def gauss_newton(
    problem: Problem,
    mesh: Mesh,
    X,
    V,
    A,
    tol: float = 1e-10,
    max_iter: int = MAX_ITER,
    verbose: bool = False,
    label: str = "direct",
):
    """Minimise the discrete energy from nodal data (X, V, A). Returns (X, V, A, info).
    See :func:`_gauss_newton`."""
    X, V, A, info, _ = _gauss_newton(problem, mesh, X, V, A, tol, max_iter, verbose, label)
    return X, V, A, info


def _gauss_newton(problem, mesh, X, V, A, tol=1e-10, max_iter=MAX_ITER, verbose=False, label="direct", ev=None):
    """:func:`gauss_newton`, also returning the :class:`CurveEvaluation` of the result;
    ``ev``: the evaluation of (X, V, A) with its gradient and matrix, if already made.

    Minimise the discrete energy from nodal data (X, V, A). Returns (X, V, A, info).

    The matrix is Newton's or Gauss–Newton's (see the module docstring for the switch
    between them, :func:`_strategy`); ``info.notes`` has the |g| of every iteration
    ("gnorms"), the switches and Levenberg–Marquardt shifts. The banded Cholesky factor is
    kept across iterations while full steps contract well (a chord iteration: same fixed
    point, each iteration then costs one gradient evaluation and one banded
    back-substitution; it still pays on fine meshes, where the first matrix of a level
    serves all its steps); it is rebuilt at the current point when a step is shortened by
    the line search or the contraction slows (as Newton's where the last step was full).
    Convergence: a full step below ``tol`` × (1 + max |v|), or the remaining distance
    θ/(1 − θ)·|step| predicted from the contraction rate θ of the last two steps below a
    tenth of that. On spaces whose J has a resolution (``space.cost_resolution``: a
    robot's GJK distances, not smooth where witness features switch), with obstacles,
    also when J is stationary: the model decrease of a full step is below that
    resolution, or J's pace over the last :data:`STATIONARY_WINDOW` iterations,
    extrapolated over :data:`STATIONARY_HORIZON` more, would lower it by less than
    :data:`STATIONARY_REL` of itself, or (from :data:`STATIONARY_WINDOW` iterations
    before that horizon, or ``max_iter`` if lower, and with |g| below
    :data:`TAIL_GRADIENT` of the level's first) the geometric tail of its contracting
    decreases would (``info.notes["stopped"]`` says which).
    """
    space = problem.space
    fixed = _Layout(problem, mesh)
    if ev is None:
        ev = _evaluate(problem, mesh, X, V, A, True, _first_matrix(problem, mesh))
    if not ev.feasible:
        raise SolverError(
            "initial guess touches an obstacle",
            SolverDiagnostics(method=label, message="infeasible start"),
        )
    history = [ev.cost]
    damping = MU_MIN
    gnorm = np.inf
    step_norm = np.inf
    prev_step = np.inf
    met = False  # the convergence test was met
    gnorms = []
    trace = []  # |g| at every iteration's start, then at the end point
    notes = {"gnorms": trace}
    factor = None  # (Cholesky factor of the scaled banded matrix, scaling)
    # rounding level of the summed energy (grows like √(number of quadrature points))
    slack = max(1e-14, 20 * np.finfo(float).eps * np.sqrt(mesh.num_intervals * 5.0))
    if problem.obstacles:  # the space's own evaluation noise (a robot's GJK distances)
        slack = max(slack, problem.space.cost_resolution)
    it = 0
    shifts = 0  # Levenberg–Marquardt shifts raised (the matrix was not positive definite)
    # the built-in transcriptions have the Newton matrix; start with it (the ladder's
    # levels start near their solution), fall back to Gauss–Newton where it fails
    strategy = _strategy()
    builtin = problem.space.transcription is None
    can_newton = builtin and strategy != "gn"
    base_kind = "gauss-newton" if builtin else True  # without Newton: the transcription's matrix
    cheap = _cheap_matrix(mesh)
    if can_newton and ev.hessian is not None:
        mode = ev.matrix_kind
    else:
        mode = "newton" if can_newton and (cheap or strategy == "lm") else "gauss-newton"
    switches = 0
    # Newton steps get the defect correction until it proves negligible (not on Rⁿ, where the
    # curve is linear in the nodal data and the matrix is the Jacobian)
    correct = _corrects_steps() and can_newton and not isinstance(space, Euclidean)
    corrections = 0
    factor_mu = MU_MIN
    cut_newton = 0  # Newton steps the line search shortened (each a switch to Gauss–Newton)
    shifting = False  # after THRASH of them: Newton with the shift as a trust region
    nu = 2.0  # the shift's growth factor on a shortened step (Nielsen)
    crawling = False  # the last step, full and Gauss–Newton's, was about as long as the one before
    prev_c = np.zeros(0)  # the last step's direction
    expansions = 0  # steps doubled along a crawl
    for it in range(1, max_iter + 1):
        if factor is None:
            if ev.hessian is None or (builtin and ev.matrix_kind != mode):
                ev = _matrix_evaluation(problem, mesh, X, V, A, ev, mode if can_newton else base_kind)
            while True:
                g, ab, sc = _assemble(ev, fixed, damping, keep=True)
                cb, info_ = compiled.band_cholesky(ab, fixed.b)
                if info_ == 0 or damping > 1e12:
                    break
                if mode == "newton" and strategy == "hybrid" and not shifting:
                    # not positive definite (off the minimum): Gauss–Newton from here
                    mode = "gauss-newton"
                    switches += 1
                    ev = _matrix_evaluation(problem, mesh, X, V, A, ev, mode)
                    continue
                # not positive definite: shift it, H + μ|diag H|, and raise μ until the
                # banded Cholesky succeeds (Levenberg–Marquardt)
                damping = max(damping * 10, MU_FIRST)
                shifts += 1
            ev.hessian = ev.gauss_newton = None  # consumed (the buffers are reused by the next matrix)
            if info_ != 0:
                break
            factor = (cb, sc)
            factor_mu = damping  # (the correction needs an unshifted matrix)
            fresh = True
        else:
            g = _assemble_gradient(ev, fixed)
            fresh = False
        gnorm = float(np.abs(g).max())
        trace.append(gnorm)
        cb, sc = factor
        c = sc * compiled.band_solve(cb, fixed.b, -sc * g)
        if correct and mode == "newton" and factor_mu <= MU_MIN:
            cc, q = _corrected_step(problem, mesh, fixed, X, V, A, g, c, cb, sc)
            corrections += cc is not c  # (applied; not where the plain step is kept)
            c = cc
            if q is not None and q < CORRECTION_MIN:
                correct = False
        slope = float(g @ c)
        if slope >= 0 and not fresh:  # the old matrix gives no descent: rebuild it
            factor = None
            continue
        alpha = 1.0
        accepted = False
        # a full step contracting slower than 0.3 will rebuild the matrix at its end point:
        # evaluate it there with the matrix at once (not twice, see below)
        rebuild = (shifting or (mode == "newton" and cheap)
                   or (np.isfinite(prev_step) and float(np.abs(c).max()) > 0.3 * prev_step))
        # (the matrix built at once is Newton's where a full step leads to Newton, see below)
        kind = "newton" if can_newton and (mode == "newton" or strategy == "hybrid") else base_kind
        while alpha > 1e-10:
            Xn, Vn, An = _retract(space, X, V, A, c, alpha)
            evn = _evaluate(problem, mesh, Xn, Vn, An, True, kind if (rebuild and alpha == 1.0) else False)
            if evn.feasible:
                if evn.cost <= ev.cost + 1e-4 * alpha * slope + slack * abs(ev.cost):
                    accepted = True
                else:
                    gn = _assemble_gradient(evn, fixed)
                    if np.abs(gn).max() < (1 - 1e-4 * alpha) * gnorm and evn.cost <= ev.cost * (1 + 1e-9) + 1e-12:
                        accepted = True
            if accepted:
                break
            if not fresh:
                break  # retry from here with a new matrix before shortening the step
            alpha *= 0.5
        if not accepted:
            if not fresh:
                factor = None
                continue
            break
        if (crawling and mode == "gauss-newton" and builtin and alpha == 1.0
                and float(c @ prev_c) > ALIGNED * float(np.linalg.norm(c) * np.linalg.norm(prev_c))):
            # the full Gauss–Newton steps crawl (each about as long as the last and along it:
            # a flat valley, where the matrix's curvature, without the second variation's
            # indefinite terms, is far above J's): go on along the step, doubling it while J
            # falls (the trials evaluate J alone; the built-in transcriptions, where it was
            # measured: benchmarks/results/stress.md)
            best = evn.cost
            while alpha < EXPAND_MAX:
                Xt, Vt, At = _retract(space, X, V, A, c, 2 * alpha)
                evt = _evaluate(problem, mesh, Xt, Vt, At, False, False)
                if not (evt.feasible and evt.cost < best - slack * abs(best)):
                    break
                alpha *= 2
                best = evt.cost
                expansions += 1
            if alpha > 1.0:
                Xn, Vn, An = _retract(space, X, V, A, c, alpha)
                evn = _evaluate(problem, mesh, Xn, Vn, An, True, kind if rebuild else False)
        prev_c = c
        step_norm = float(np.abs(alpha * c).max())
        X, V, A, ev = Xn, Vn, An, evn
        if fresh and shifting:
            # Levenberg–Marquardt as a trust region (Nielsen's update of the shift): ρ, the
            # actual decrease over the shifted model's, ½(−gᵀc + μ cᵀ|D|c) with D = diag H
            # (the scaling is of the shifted diagonal, sc² = 1/(|D|(1 + μ)))
            pred = 0.5 * (-slope + damping / (1.0 + damping) * float(np.sum((c / sc) ** 2)))
            rho = (history[-1] - ev.cost) / pred if pred > 0 else 0.0
            if alpha >= 1.0 and rho > 0:
                damping = max(damping * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), MU_MIN)
                nu = 2.0
            else:
                damping = max(damping, MU_FIRST) * nu
                nu *= 2.0
        elif fresh:  # the shift follows how well the (shifted) model predicted the step
            # ρ: the actual decrease over the model's, −½gᵀc for the full step of a new factor
            rho = (history[-1] - ev.cost) / (-0.5 * slope) if slope < 0 else 0.0
            if alpha == 1.0 and RHO_GOOD < rho < 1.0 / RHO_GOOD:
                damping = MU_MIN  # the model held over the whole step: no shift from here
            else:
                damping = max(damping * 0.1, MU_MIN) if alpha >= 1.0 else max(damping * 10, MU_FIRST)
        history.append(ev.cost)
        report(label, it, f"[{label}] it {it:3d}  J = {ev.cost:.10g}  |g| = {gnorm:.2e}  step = {step_norm:.2e}  "
               f"alpha = {alpha:g}  {'new ' if fresh else ''}{mode}", cost=ev.cost, residual=gnorm, step=step_norm,
               alpha=alpha, verbose=verbose)
        first = not np.isfinite(prev_step)
        rate = 1.0 if first else step_norm / prev_step
        # (after a doubled step the next step's ratio to it measures the doubling, not a
        # contraction: the next iteration has no rate, like a level's first)
        prev_step = step_norm if alpha <= 1.0 else np.inf
        step_mode = mode  # the matrix of this step (the switches below are for the next)
        stop = tol * (1 + float(np.abs(V).max()))
        if alpha == 1.0 and (step_norm < stop or (rate < 0.5 and rate / (1 - rate) * step_norm < 0.1 * stop)):
            # converged: this step is below the tolerance, or the distance to the fixed point
            # that the observed contraction rate θ predicts, θ/(1 − θ)·|step| (Hairer &
            # Wanner's criterion for simplified Newton iterations), is below a tenth of it
            met = True
            break
        resolution = problem.space.cost_resolution if problem.obstacles else 0.0
        if (alpha == 1.0 and resolution > 0 and -0.5 * slope < 0.1 * resolution * abs(ev.cost)
                and step_norm < 1e3 * stop):
            # the full step's model decrease −½ gᵀc is below a tenth of the resolution of J
            # itself (a robot's GJK distances): further iterations cannot be told apart
            met = True
            notes["stopped"] = "model decrease below the cost resolution"
            break
        if resolution > 0 and len(history) > STATIONARY_WINDOW:
            stationary = _j_stationary(history, it, max_iter, gnorm, trace[0])
            if stationary:
                met = True
                notes["stopped"] = stationary
                break
        gnorms.append(gnorm)
        if (len(gnorms) > 3 and gnorms[-1] > 0.9 * gnorms[-4]
                and max(abs(c - history[-1]) for c in history[-4:]) <= slack * abs(history[-1])):
            # rounding floor: over three iterations neither |g| fell by 10 % nor J moved
            # beyond its rounding level (fine meshes: the chart data's differences of
            # nearby points carry the points' rounding, amplified by 1/h² in ξ'')
            met = True
            notes["stopped"] = "rounding floor of the gradient"
            break
        if can_newton and strategy == "hybrid" and not shifting:
            if mode == "newton" and alpha < 1.0:
                mode = "gauss-newton"  # the Newton model did not hold over the step
                switches += 1
                cut_newton += 1
                if cut_newton >= THRASH:
                    # Newton → (shortened) → Gauss–Newton → Newton … over and over (a long
                    # valley of J with negative curvature): the level goes on with a new
                    # Newton matrix at every step, shifted to H + μ|diag H| with μ driven by
                    # the ratio of actual to predicted decrease (a trust region, above)
                    shifting = True
                    mode = "newton"
                    damping = max(damping, MU_FIRST)
                    nu = 2.0
                    notes["shifted_newton"] = it
            elif mode == "gauss-newton" and alpha >= 1.0 and (cheap or (not first and rate > NEWTON_RATE)):
                # a full step: the local regime, where Newton's matrix gives quadratic
                # convergence instead of Gauss–Newton's linear (on a fine mesh only where
                # Gauss–Newton's contraction is slow: there its matrix costs more)
                if not first and rate > NEWTON_RATE and gnorm < 1e-2 * trace[0]:
                    # slow near the solution (|g| down 100×, not the global phase): the
                    # omitted second-order terms matter on this problem (the ladder's finer
                    # levels then start with Newton's matrix)
                    notes["slow_gauss_newton"] = True
                mode = "newton"
                switches += 1
                factor = None
        if mode == "newton" and cheap:
            factor = None  # a new matrix at every Newton step on a small mesh
        if alpha < 1.0 or (not first and rate > 0.3) or shifting:
            factor = None
        crawling = alpha == 1.0 and not first and rate > CRAWL_RATE and step_mode == "gauss-newton"
    g = _assemble_gradient(ev, fixed)
    gnorm = float(np.abs(g).max())
    trace.append(gnorm)
    if shifts:
        notes["shifts"] = shifts
    if switches:
        notes["switches"] = switches
    if corrections:
        notes["corrections"] = corrections
    if expansions:
        notes["expansions"] = expansions
    converged = met or step_norm < 1e-6 * (1 + float(np.abs(V).max())) or gnorm < 1e-8 * (1 + ev.cost)
    info = SolverInfo(method=label, iterations=it, residual=gnorm, cost_history=history, converged=converged, notes=notes)
    return X, V, A, info, ev


def _repair(problem: Problem, mesh: Mesh, X, V, A, repair_args=None):
    """The space's own guess repair if it has one (a robot's sampling-based seed), else
    :func:`collision_free_guess`; ``repair_args``: ``sides``, ``seed``, ``plan_time``."""
    repair = problem.space.guess_repair or collision_free_guess
    return repair(problem, mesh, X, V, A, **(repair_args or {}))


def dipping_intervals(problem: Problem, traj: Trajectory, samples_per_interval: int = 16) -> np.ndarray:
    """Intervals on which the curve comes within zero clearance of an obstacle between
    the quadrature points (on a grid ``samples_per_interval`` times finer than the knots,
    refined where a dip may fall between the samples: :meth:`Trajectory.contact_clearance`);
    none where the curve is proved clear from its knots (:meth:`Trajectory.proven_clear`)."""
    if traj.proven_clear():
        return np.zeros(0, dtype=np.intp)
    return np.nonzero(np.any(traj.contact_clearance(samples_per_interval) <= 0, axis=0))[0]


def solve_direct(
    problem: Problem,
    dt: float = 0.01,
    guess: Trajectory | None = None,
    tol: float | None = None,
    max_iter: int = MAX_ITER,
    verbose: bool = False,
    windings=None,
    log_segments=None,
    sides=None,
    steps=None,
    seed: int | None = 0,
    plan_time: float = 2.0,
) -> Trajectory:
    """Solve ``problem`` by the direct method (see module docstring).

    Args:
        dt: target knot spacing [s]; each segment gets round(T_i/dt) ≥ 2 equal steps.
        guess: optional initial trajectory (any Trajectory on the same space; resampled).
        tol: step tolerance (relative) for convergence (default: the space's
            ``default_tol``, 1e-8; 1e-6 on a robot's joint space, whose distances limit the
            attainable accuracy).
        max_iter: iteration limit of the final level and of each refinement round (the
            coarse levels and the obstacle-free start: at most :data:`STAGE_MAX_ITER`).
        verbose: print one line per iteration.
        windings: SE(2) only: extra 2π turns of the heading per segment.
        log_segments: initial one-parameter subgroups per segment (homotopy class).
        sides: {obstacle index: ±1}: on which side a repaired initial guess passes an
            obstacle that the obstacle-free interpolation crosses (without it, each pass
            through an obstacle on the side of its offset from the centre,
            :func:`planner.push_out.collision_free_guess`).
        seed: random seed of a sampling-based initial guess (robots in clutter: OMPL,
            :mod:`planner.seeding`); the same seed gives the same result.
        plan_time: time budget [s] of each segment's sampling query.
        steps: optional number of equal knot intervals on each segment (instead of
            round(T_i/dt); the waypoint-time optimisation keeps it fixed so that J is a
            smooth function of the times).

    Raises:
        SolverError: no convergence, or no collision-free trajectory.

    A space with a velocity constraint (``space.velocity_constraint``, the unicycle) is
    solved by its constrained transcription's SQP (:mod:`planner.constraint.solve`), which
    starts from this method's solution of the relaxed problem and shares its mesh and ladder.
    """
    if tol is None:
        tol = problem.space.default_tol
    if problem.space.velocity_constraint is not None:
        return problem.space.transcription.solve(problem, dt, guess, tol, max_iter, verbose, windings,
                                                 log_segments, sides)
    first = not compiled.COMPILING
    with compiled.fixed_dispatch():  # one path for the whole solve
        # a first use: the kernels compile in the background (the group operations use them
        # whatever the obstacles are)
        reference = compiled.building(problem.space)
        try:
            repair_args = {"sides": sides, "seed": seed, "plan_time": plan_time}
            traj = _solve_direct(problem, dt, guess, tol, max_iter, verbose, windings, log_segments, repair_args,
                                 steps)
        finally:
            compiled.trim_scratch()
    if first and compiled.COMPILING:  # this solve compiled the kernels (first use)
        traj.info.notes["includes_compilation"] = True
    if reference:
        traj.info.notes["kernels_building"] = True
    return traj


def _solve_direct(problem, dt, guess, tol, max_iter, verbose, windings, log_segments, repair_args, steps=None):
    t_start = time.perf_counter()
    if steps is None:
        mesh = Mesh.build(problem.times, dt)
    else:
        mesh = Mesh.from_steps(problem.times, _checked_steps(steps, problem))
    ev0 = None
    W = internal_waypoints(problem, windings)
    stage_iter = min(max_iter, STAGE_MAX_ITER)
    if guess is not None:
        X, V, A = _from_guess(problem, mesh, guess, W)
        if problem.obstacles and not _clear(problem, mesh, X, V, A):
            X, V, A = _repair(problem, mesh, X, V, A, repair_args)
    else:
        levels = _coarse_meshes(problem, dt)
        if levels:
            # coarse-to-fine: the Hermite curve is accurate to high order, so a solve on a
            # coarse mesh resampled at the next level's knots leaves little for that level
            # (levels about 10x apart, the first at ~0.1 s)
            Xc, Vc, Ac, evc = _initial_data_evaluated(problem, levels[0], W, log_segments, stage_iter, repair_args)
            slow = False  # a level found Gauss–Newton slow near its solution (_first_matrix)
            for lv, coarse in enumerate(levels):
                if lv > 0:
                    Xc, Vc, Ac, evc = _transfer(problem, levels[lv - 1], coarse, Xc, Vc, Ac, evc, W, log_segments,
                                                stage_iter, repair_args, slow)
                Xc, Vc, Ac, cinfo, evc = _gauss_newton(problem, coarse, Xc, Vc, Ac, tol=COARSE_TOL, max_iter=stage_iter,
                                                       label="direct/coarse", ev=evc)
                slow = slow or bool(cinfo.notes.get("slow_gauss_newton"))
            X, V, A, ev0 = _transfer(problem, levels[-1], mesh, Xc, Vc, Ac, evc, W, log_segments, stage_iter, repair_args,
                                     slow)
        else:
            X, V, A, ev0 = _initial_data_evaluated(problem, mesh, W, log_segments, stage_iter, repair_args)
    X, V, A, info, ev = _gauss_newton(problem, mesh, X, V, A, tol=tol, max_iter=max_iter, verbose=verbose, ev=ev0)
    traj = Trajectory._from_evaluation(problem, mesh, X, V, A, info, ev)
    if problem.obstacles:
        traj = _refined_where_dipping(problem, mesh, traj, W, tol, max_iter, verbose, repair_args)
    info = traj.info
    info.solve_time = time.perf_counter() - t_start
    diag = SolverDiagnostics("direct", info.iterations, info.residual, info.cost_history)
    if not info.converged:
        diag.message = "not converged"
        raise SolverError("direct method did not converge", diag)
    return traj


def _refined_where_dipping(problem: Problem, mesh: Mesh, traj: Trajectory, W, tol: float, max_iter: int,
                           verbose: bool = False, repair_args=None, label: str = "direct"):
    """Between-sample safety: up to :data:`REFINEMENTS` rounds in which the intervals
    where ``traj`` dips into an obstacle between its quadrature points (and their
    neighbours) are split in four and the level is solved again from the current
    solution (pushed out where it is inside an obstacle). Returns the trajectory (on its
    refined mesh, ``traj.mesh``); its info sums the rounds' iterations, with
    ``refined_intervals`` in its notes. Raises SolverError as :func:`_gauss_newton`
    does."""
    info = traj.info
    for _ in range(REFINEMENTS):
        bad = dipping_intervals(problem, traj)
        if bad.size == 0:
            break
        bad = np.unique(np.clip(np.concatenate([bad - 1, bad, bad + 1]), 0, mesh.num_intervals - 1))
        mesh = mesh.refined(bad, parts=4)
        X, V, A = _from_guess(problem, mesh, traj, W)
        if not _clear(problem, mesh, X, V, A):
            pushed = _pushed_resample(problem, mesh, X, V, A)
            X, V, A = pushed if pushed is not None else _repair(problem, mesh, X, V, A, repair_args)
        X, V, A, more, ev = _gauss_newton(problem, mesh, X, V, A, tol=tol, max_iter=max_iter, verbose=verbose,
                                          label=label)
        more.iterations += info.iterations
        more.cost_history = info.cost_history + more.cost_history
        more.notes["refined_intervals"] = info.notes.get("refined_intervals", 0) + int(bad.size)
        info = more
        traj = Trajectory._from_evaluation(problem, mesh, X, V, A, info, ev)
    return traj


def _transfer(problem, coarse: Mesh, mesh: Mesh, X, V, A, ev, W, log_segments, max_iter, repair_args=None,
              gauss_newton_slow: bool = False):
    """Nodal data on ``mesh`` resampled from the solution on ``coarse``, with its
    evaluation (gradient and the matrix :func:`_first_matrix` picks: the next solve starts
    from it); where the resampled curve is not clear of the obstacles (the coarse curve
    dips into one between its quadrature points), the coarse level refined where it dips
    and solved again (:func:`_refined_where_dipping`, resampled if that solution is clear
    between its samples and its resampling on the fine grid; not on a space with its own
    ``resample_repair``, a robot's; not where J rose by more than :data:`REFINED_RISE`),
    else the resampled curve pushed clear
    (:func:`_pushed_resample`), or if that fails the geodesic / repaired data.
    (The pushed start was measured 20× above the solution's J on a random SE(3) problem,
    benchmarks/results/stress.md.)"""
    first = _first_matrix(problem, mesh, gauss_newton_slow)

    def evaluated_if_clear(X, V, A):
        """(X, V, A, their evaluation on ``mesh``), or None where that curve touches an
        obstacle at the quadrature points or on the fine grid."""
        ev = _evaluate(problem, mesh, X, V, A, True, first)
        if problem.obstacles and not (ev.feasible and _clear_grid(problem, mesh, X, V, A, ev.chart)):
            return None
        return X, V, A, ev

    coarse_traj = Trajectory._from_evaluation(problem, coarse, X, V, A, None, ev)
    X, V, A = _from_guess(problem, mesh, coarse_traj, W)
    out = evaluated_if_clear(X, V, A)
    if out is not None:
        return out
    # the coarse curve is clear at its own quadrature points, not between them: the coarse
    # level refined where it dips and solved again (a solution clear between its samples,
    # which the resampling keeps), else the resampled curve pushed clear (a space with its
    # own resample repair, a robot's, goes to that at once)
    if problem.space.resample_repair is None:
        try:
            refined = _refined_where_dipping(problem, coarse, coarse_traj, W, COARSE_TOL, max_iter,
                                             repair_args=repair_args, label="direct/coarse")
        except SolverError:
            refined = coarse_traj
        if (refined is not coarse_traj and refined.cost <= (1 + REFINED_RISE) * coarse_traj.cost
                and dipping_intervals(problem, refined).size == 0):
            out = evaluated_if_clear(*_from_guess(problem, mesh, refined, W))
            if out is not None:
                return out
    pushed = _pushed_resample(problem, mesh, X, V, A, checked=False)
    if pushed is not None:
        out = evaluated_if_clear(*pushed)  # (the check, on this evaluation)
        if out is not None:
            return out
    return _initial_data_evaluated(problem, mesh, W, log_segments, max_iter, repair_args)


def _pushed_resample(problem: Problem, mesh: Mesh, X, V, A, checked: bool = True):
    """A solution resampled on a finer mesh (the ladder's next level, a refined mesh) that
    dips into an obstacle between its old quadrature points, pushed clear: by the space's
    ``resample_repair`` (a robot's knots along its distance gradients,
    :func:`planner.robot_push.pushed_clear`), else by the push-out
    (:func:`collision_free_guess`) with its natural sides (it is already on the sides its
    solve chose, where the caller's ``sides`` would mirror them again). None if that fails
    or leaves the curve touching an obstacle at its quadrature points or on the fine grid,
    or if the space has neither (its own ``guess_repair`` ignores the curve): the caller
    then starts anew. ``checked=False``: the space's repair is not checked here (a caller
    that evaluates the result anyway checks it on that evaluation)."""
    repair = problem.space.resample_repair
    if repair is not None:
        out = repair(problem, mesh, X, V, A)
        return out if out is not None and (not checked or _clear(problem, mesh, *out)) else None
    if problem.space.guess_repair is not None:
        return None
    try:
        return collision_free_guess(problem, mesh, X, V, A)  # (clear when it returns)
    except SolverError:
        return None


def _coarse_meshes(problem: Problem, dt: float, coarse_dt: float = 0.1, min_steps: int = 4, ratio: float = 12.0):
    """Meshes of the coarse-to-fine ladder below the requested step, coarsest first: about
    ``coarse_dt`` spacing (≥ min_steps per segment), then 10× finer while that stays more
    than ``ratio``× coarser than dt (e.g. dt = 0.01: [0.1]; 0.001: [0.1, 0.01];
    0.0001: [0.1, 0.01, 0.001]). Empty when dt is not much finer than coarse_dt."""
    durations = np.diff(problem.times)
    fine = np.round(durations / dt)
    out = []
    steps = np.maximum(np.round(durations / coarse_dt), min_steps)
    while np.sum(fine) >= 2 * np.sum(steps):
        out.append(Mesh.from_steps(problem.times, steps.astype(int)))
        if np.sum(fine) < ratio * np.sum(steps):
            break
        steps = steps * 10
    return out


def _initial_data(problem: Problem, mesh: Mesh, W, log_segments, max_iter: int, repair_args=None):
    """Geodesic nodal data; if it crosses an obstacle, the obstacle-free solution; if that
    crosses too, a repaired (pushed-out) version of it. Returns (X, V, A)."""
    return _initial_data_evaluated(problem, mesh, W, log_segments, max_iter, repair_args)[:3]


def _initial_data_evaluated(problem: Problem, mesh: Mesh, W, log_segments, max_iter: int, repair_args=None):
    """:func:`_initial_data` as (X, V, A, ev): ev is the evaluation of the geodesic data
    with its gradient and first matrix when the solve starts from them, else None. Where
    the geodesic is infeasible even without the obstacles (a robot's straight joint path
    through its own links, or past a joint limit), the space's repair (a robot's sampled
    seed) starts the solve instead."""
    X, V, A = geodesic_guess(problem, mesh, W, log_segments)
    ev = _evaluate(problem, mesh, X, V, A, True, _first_matrix(problem, mesh))
    if ev.feasible and (not problem.obstacles or _clear_grid(problem, mesh, X, V, A, ev.chart)):
        return X, V, A, ev
    if problem.obstacles:
        free = problem.without_obstacles()
        try:
            X, V, A, _ = gauss_newton(free, mesh, X, V, A, tol=FREE_TOL, max_iter=max_iter, label="direct/free")
        except SolverError:
            pass  # the geodesic is infeasible without the obstacles too (a robot's self pairs)
    if not _clear(problem, mesh, X, V, A):
        # (without obstacles: the geodesic crosses a robot's self pair or a joint limit)
        X, V, A = _repair(problem, mesh, X, V, A, repair_args)
    return X, V, A, None


def _clear(problem: Problem, mesh: Mesh, X, V, A) -> bool:
    """True if the curve is outside every obstacle at the quadrature points and on a fine grid."""
    ev = evaluate_curve(problem, mesh, X, V, A)
    return ev.feasible and _clear_grid(problem, mesh, X, V, A, ev.chart)


def _clear_grid(problem: Problem, mesh: Mesh, X, V, A, chart=None) -> bool:
    """True if the curve is outside every obstacle on a grid 8 times finer than the knots
    (at once where its knots prove it clear at every t, :func:`proven_clear`)."""
    if proven_clear(problem, mesh, X, V, A, chart):
        return True
    return bool(np.all(fine_clearance(problem, mesh, X, V, A, 8, chart) > 0))


def _checked_steps(steps, problem: Problem) -> np.ndarray:
    k = np.asarray(steps)
    if k.shape != (problem.num_segments,) or not np.issubdtype(k.dtype, np.integer) or np.any(k < 2):
        raise ProblemError(f"steps: expected {problem.num_segments} integers >= 2 (intervals per segment), got {steps!r}")
    return k


def _from_guess(problem: Problem, mesh: Mesh, guess, W):
    """Nodal data at the new knots from a user guess (a Trajectory)."""
    if not isinstance(guess, Trajectory):
        raise ProblemError(f"guess: expected a planner Trajectory, got {type(guess).__name__}")
    if guess.space.name != problem.space.name or guess.space.dim != problem.space.dim:
        raise ProblemError(f"guess: trajectory is on {guess.space.name}, problem on {problem.space.name}")
    x, v, a, _ = guess.state(np.clip(mesh.knots, guess.t0, guess.tf))
    # pinned waypoints, in the guess's homotopy class (on SE(2): its heading winding)
    x[mesh.waypoint_knots] = problem.space.nearest_representative(W, x[mesh.waypoint_knots])
    v[0], v[-1] = problem.v0, problem.vT
    return x, v, a
