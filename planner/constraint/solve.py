"""The direct method on a space with a velocity constraint: start, ladder, SQP.

:func:`solve_constrained` is what :func:`planner.direct.solve_direct` runs when the space
declares ``velocity_constraint`` (its ``transcription`` is a :class:`ConstrainedHermite`).
It shares the direct method's mesh, coarse-to-fine ladder (:func:`planner.direct._coarse_meshes`),
waypoint unwrapping and windings (:func:`planner.direct.internal_waypoints`) and its whole
Riemannian pipeline for the start:

* **Start** (no ``guess``): the *relaxed* problem — the same data on the space without its
  constraint (the unicycle's free planar body, planar SE(2) with the same m, J) — is solved
  by the shared Gauss–Newton method on the first mesh of the ladder, with its collision-free
  start (geodesic; obstacle-free solve; push-out repair with the ``sides`` of
  :mod:`planner.explore`). Its nodal data (X, V, A; v'' from differences of v') start the SQP
  of :mod:`planner.constraint.sqp`, whose pinned targets drive the constrained components
  of v, v', v'' to 0: a predictor–corrector continuation from the relaxed curve onto the
  constraint, each step kept clear of the obstacles. If that fails, the knife-edge curve
  along the relaxed path (:func:`tangent_start`); and if that fails too, the next relaxed
  start of :func:`relaxed_starts` (other sides of the disks in the way, a grid path among the
  disks, the disks grown from below), each tried the same two ways.
* **Ladder**: the solution on each mesh, resampled at the next mesh's knots (poses, v, v',
  v'' of the curve; the defect multipliers — costates, independent of the mesh — of the
  interval holding each new interval's midpoint), starts the next SQP, down to ``dt``.
* ``guess``: any SE(2)-like trajectory (a Unicycle's, an SE2's: its poses, v, v', v''
  resampled at the knots; its lateral velocity is driven to 0 like a relaxed start's) or
  (times, poses) arrays (poses interpolated by cubic splines, velocities from them).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import CubicSpline

from .. import compiled
from ..direct import (COARSE_TOL, MAX_ITER, STAGE_MAX_ITER, _coarse_meshes, _wrap, gauss_newton, internal_waypoints,
                      solve_direct)
from ..discretisation import Mesh
from ..errors import ProblemError, SolverDiagnostics, SolverError
from ..evaluation import CurveEvaluation
from ..obstacles import Sphere
from ..problem import Problem
from ..trajectory import Trajectory
from .planar_seed import planar_seed
from .sqp import FINE_CTOL, sqp
from .trajectory import ConstrainedTrajectory
from .transcription import Layout, curve, evaluate, second_derivatives_from


def with_constrained_kernels(problem: Problem, solve, *args):
    """``solve(*args)`` (a constrained solve of ``problem``) on one path for the whole solve
    (:func:`planner.compiled.fixed_dispatch`): the compiled constrained kernels, or their
    numpy twins while a background build compiles them (a first use starts it). Notes in
    the trajectory's ``info.notes`` "kernels_building" (the numpy twins ran, or the relaxed
    start's group kernels were being built) or "includes_compilation" (this process
    compiled the kernels in this solve, ``PLANNER_COMPILE=wait``)."""
    was = compiled.COMPILED_CONSTRAINED
    with compiled.fixed_dispatch():
        building = compiled.constrained_building()
        building = compiled.building(problem.space) or building  # (both looked at: a first use starts both)
        traj = solve(*args)
    if compiled.COMPILED_CONSTRAINED and not was:
        traj.info.notes["includes_compilation"] = True
    if building:
        traj.info.notes["kernels_building"] = True
    return traj


def relaxed_problem(problem: Problem) -> Problem:
    """The same problem on ``problem.space.relaxed()`` (the space without its velocity
    constraint): already validated, no re-check."""
    free = Problem.__new__(Problem)
    free.__dict__.update(problem.__dict__)
    free.space = problem.space.relaxed()
    free._derived = {}
    return free


def check_problem(problem: Problem) -> None:
    """ProblemError unless the transcription applies: disk (Sphere) obstacles only (static or
    moving)."""
    for j, ob in enumerate(problem.obstacles):
        if not isinstance(ob, Sphere):
            raise ProblemError(
                f"obstacles[{j}]: the {problem.space.name} solvers support Sphere (disk) obstacles only, got {ob!r}")


def _targets(lay: Layout, z: np.ndarray) -> np.ndarray:
    target = z.copy()
    target[lay.constrained] = 0.0
    return target


def _with_obstacles(problem: Problem, obstacles) -> Problem:
    out = Problem.__new__(Problem)
    out.__dict__.update(problem.__dict__)
    out.obstacles = tuple(obstacles)
    out._derived = {}
    return out


def _distances(problem: Problem, traj) -> np.ndarray:
    """Smallest distance of the trajectory's positions to each disk centre (16 samples per
    knot interval; a moving disk's centre at each sample's time)."""
    mesh = traj.mesh
    tau = np.arange(16) / 16
    t = np.concatenate([(mesh.knots[:-1, None] + tau[None, :] * mesh.h[:, None]).reshape(-1), mesh.knots[-1:]])
    p = traj.positions(t)
    ts = t - problem.times[0]
    return np.array([float(np.min(np.linalg.norm(p - ob.center_at(ts), axis=-1))) for ob in problem.obstacles])


def _grown_start(relaxed: Problem, mesh: Mesh, tr, max_iter: int, rounds: int = 40):
    """The relaxed solution with the disks grown from below: from ``tr``, the obstacle-free
    solution (which may cross them), Gauss–Newton solves with every disk's radius raised towards
    its own by 0.7 of the current curve's distance to spare, each from the last solution
    (collision-free for the new radii by construction). In a tight gap the potentials of both
    sides centre the curve as the disks grow."""
    X, V, A = tr.X, tr.V, tr.A
    rad = np.array([ob.radius for ob in relaxed.obstacles])
    r = np.minimum(rad, 0.5 * _distances(relaxed, tr))
    for _ in range(rounds):
        grown = _with_obstacles(relaxed, [Sphere(ob.center, ri, ob.tau, ob.velocity) for ob, ri in zip(relaxed.obstacles, r)])
        X, V, A, _ = gauss_newton(grown, mesh, X, V, A, tol=1e-6, max_iter=max_iter, label="direct/grown")
        tr = Trajectory(grown, mesh, X, V, A)
        if np.all(r >= rad):
            return tr
        dist = _distances(relaxed, tr)
        r_new = np.minimum(rad, r + 0.7 * (dist - r))
        if np.all(r_new <= r * (1 + 1e-9)):
            break
        r = r_new
    raise SolverError("could not grow the obstacles to their size from the obstacle-free solution",
                      SolverDiagnostics(method="direct/relaxed", message="no collision-free start"))


def _planar_start(relaxed: Problem, mesh: Mesh, W, max_iter: int):
    """The relaxed solution from the grid-path seed of :mod:`planner.constraint.planar_seed`,
    or None if that seed's curve is not clear of the disks."""
    try:
        X, V, A = planar_seed(relaxed, mesh, W)
    except SolverError:
        return None
    if not np.all(Trajectory(relaxed, mesh, X, V, A).clearance(8) > 0):
        return None
    X, V, A, _ = gauss_newton(relaxed, mesh, X, V, A, tol=1e-5, max_iter=max_iter, label="direct/seed")
    return Trajectory(relaxed, mesh, X, V, A)


def _side_choices(relaxed: Problem, mesh: Mesh, windings, log_segments, max_iter: int, sides):
    """``sides`` first, then the sides with one, two, … of the disks that the obstacle-free
    solution crosses mirrored (and that solution, for :func:`_grown_start`)."""
    import itertools

    free = solve_direct(relaxed.without_obstacles(), dt=float(np.max(mesh.h)), steps=np.diff(mesh.waypoint_knots),
                        tol=1e-6,
                        max_iter=max_iter, windings=windings, log_segments=log_segments)
    clr = _distances(relaxed, free) - np.array([ob.radius for ob in relaxed.obstacles])
    crossed = [j for j in range(len(relaxed.obstacles)) if clr[j] <= 0]
    base = dict(sides or {})
    out = []
    for n in range(1, len(crossed) + 1):
        for flip in itertools.combinations(crossed, n):
            sd = dict(base)
            for j in flip:
                sd[j] = -base.get(j, 1)
            out.append(sd)
    return out, free


def relaxed_starts(problem: Problem, mesh: Mesh, W, windings, log_segments, max_iter: int, sides):
    """Relaxed solutions on ``mesh`` (trajectories of the space without its constraint), each
    computed only when the previous one did not lead to a solution: the shared direct method's
    (see the module docstring); then, where its collision-free start fails or the solve from
    it does, the same with the other side of one, two, … of the disks in the way; from a grid
    path among the disks (:func:`planner.constraint.planar_seed.planar_seed`); with the disks
    grown from below."""
    relaxed = relaxed_problem(problem)
    steps = np.diff(mesh.waypoint_knots)

    def attempt(sd):
        try:  # dt: the mesh's own step (no ladder below it)
            return solve_direct(relaxed, dt=float(np.max(mesh.h)), steps=steps, tol=1e-5, max_iter=max_iter,
                                windings=windings, log_segments=log_segments, sides=sd)
        except SolverError:
            return None

    tr = attempt(sides)
    if tr is not None:
        yield tr
    if not problem.obstacles:
        return
    choices, free = _side_choices(relaxed, mesh, windings, log_segments, max_iter, sides)
    for sd in choices:
        tr = attempt(sd)
        if tr is not None:
            yield tr
    tr = _planar_start(relaxed, mesh, W, max_iter)
    if tr is not None:
        yield tr
    try:
        yield _grown_start(relaxed, mesh, free, max_iter)
    except SolverError:
        return


def _solve_from_relaxed(problem: Problem, mesh: Mesh, W, windings, log_segments, sides, tol, max_iter, verbose,
                        label, notes, ctol=FINE_CTOL):
    """The first level of a solve without a guess: from each relaxed start in turn, the
    continuation onto the constraint, else the knife-edge curve along its path
    (:func:`tangent_start`); the first converged solve."""
    out = None
    # (the relaxed solves only start the level: the stages' budget, as in planner.direct)
    stage_iter = min(max_iter, STAGE_MAX_ITER)
    for n, rel in enumerate(relaxed_starts(problem, mesh, W, windings, log_segments, stage_iter, sides)):
        for kind in ("continuation", "tangent"):
            data = nodal_from_guess(problem, mesh, rel, W) if kind == "continuation" else tangent_start(
                problem, mesh, rel, W)
            try:
                res = _solve_level(problem, mesh, data, None, tol, max_iter, verbose, label, ctol)
            except SolverError:  # the start touches an obstacle
                continue
            out = out or res
            if res[3].converged:
                if n or kind != "continuation":
                    notes["start"] = f"relaxed start {n}, {kind}"
                return res
    if out is None:
        raise SolverError("no collision-free start on the constraint",
                          SolverDiagnostics(label, message="no collision-free start"))
    return out


def tangent_start(problem: Problem, mesh: Mesh, traj, W):
    """Nodal data (X, V, A, S_left, S_right) on ``mesh`` of the knife-edge curve along the
    path of ``traj`` (a relaxed solution): the heading is the path's direction (reversed where
    the relaxed body moves backwards), u = ±|ṗ|, ω = θ' — quintic splines of the path sampled 8
    times per knot interval —; the waypoint poses pinned (their headings may differ from the
    path's: the SQP closes the defects)."""
    from scipy.interpolate import make_interp_spline

    t = np.union1d(np.linspace(traj.t0, traj.tf, 8 * mesh.num_intervals + 1), mesh.knots)
    x, v, _, _ = traj.state(t)
    c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
    pd = np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], -1)  # world velocity
    ang = np.arctan2(pd[:, 1], pd[:, 0])
    back = np.cos(ang - x[:, 2]) < 0  # moving backwards relative to the body
    ang = np.where(back, ang + np.pi, ang)
    ang = x[:, 2] + _wrap(ang - x[:, 2])
    speed = np.linalg.norm(pd, axis=1) * np.where(back, -1.0, 1.0)
    th_s = make_interp_spline(t, ang, k=5)
    u_s = make_interp_spline(t, speed, k=5)
    P_s = make_interp_spline(t, x[:, :2], k=5)
    tk = mesh.knots
    X = np.concatenate([P_s(tk), th_s(tk)[:, None]], axis=1)
    z0 = np.zeros(tk.size)
    V = np.stack([u_s(tk), z0, th_s(tk, 1)], -1)
    A = np.stack([u_s(tk, 1), z0, th_s(tk, 2)], -1)
    S = np.stack([u_s(tk, 2), z0, th_s(tk, 3)], -1)
    X[mesh.waypoint_knots] = W
    V[0], V[-1] = problem.v0, problem.vT
    return X, V, A, S, S.copy()


def as_constrained(traj: Trajectory) -> ConstrainedTrajectory:
    """The :class:`ConstrainedTrajectory` through the nodal data (X, V, A) of a plain
    Trajectory of a constrained space (v'' from its ``chart`` slot, else from differences
    of v')."""
    lay = Layout(traj.problem, traj.mesh)
    chart = traj._chart if isinstance(traj._chart, tuple) and len(traj._chart) == 2 else None
    Sl, Sr = chart if chart is not None else second_derivatives_from(traj.mesh, traj.A)
    z = lay.pack(traj.X, traj.V, traj.A, Sl, Sr)
    return ConstrainedTrajectory(traj.problem, lay, z, traj.info, evaluate(lay, z, 0))


def nodal_from_guess(problem: Problem, mesh: Mesh, guess, W):
    """Nodal data (X, V, A, S_left, S_right) at the knots of ``mesh`` from a user guess (see
    the module docstring); the waypoint poses in the guess's heading winding."""
    space = problem.space
    if isinstance(guess, Trajectory) and not isinstance(guess, ConstrainedTrajectory) and \
            guess.space.velocity_constraint is not None:
        # nodal data of this space made outside the solver (planner.timing.retimed_guess):
        # the transcription's curve through them (the base class's chart curve does not apply)
        guess = as_constrained(guess)
    if isinstance(guess, ConstrainedTrajectory):
        X, V, A, Sl, Sr = guess.knot_data(mesh.knots)
    elif isinstance(guess, Trajectory):
        if guess.space.dim != space.dim or not guess.space.unwrapped_heading:
            raise ProblemError(f"guess: trajectory is on {guess.space.name}, problem on {space.name}")
        X, V, A, _ = guess.state(np.clip(mesh.knots, guess.t0, guess.tf))
        Sl, Sr = second_derivatives_from(mesh, A)
    elif isinstance(guess, (tuple, list)) and len(guess) == 2:
        try:
            tg = np.asarray(guess[0], float)
            P = np.asarray(guess[1], float)
        except (TypeError, ValueError):
            raise ProblemError("guess: expected (times, poses) arrays of numbers") from None
        if tg.ndim != 1 or P.shape != (tg.size, 3) or tg.size < 2 or np.any(np.diff(tg) <= 0):
            raise ProblemError(f"guess: expected increasing times (T,) and poses (T, 3) (x, y, theta), got "
                               f"shapes {tg.shape} and {P.shape}")
        P = P.copy()
        P[:, 2] = np.unwrap(P[:, 2])
        sp = CubicSpline(tg, P, axis=0)
        t = np.clip(mesh.knots, tg[0], tg[-1])
        X = sp(t)
        dp, ddp, dddp = sp(t, 1), sp(t, 2), sp(t, 3)
        c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
        # body velocity (and its derivatives, to first order) of the splined poses
        rot = lambda w: np.stack([c * w[:, 0] + s * w[:, 1], -s * w[:, 0] + c * w[:, 1], w[:, 2]], -1)  # noqa: E731
        V, A = rot(dp), rot(ddp)
        Sl = Sr = rot(dddp)
    else:
        raise ProblemError(f"guess: expected a planner Trajectory (SE2 or {space.name}) or (times, poses) arrays, "
                           f"got {type(guess).__name__}")
    return _pinned(problem, mesh, W, (X, V, A, Sl, Sr))


def _pinned(problem: Problem, mesh: Mesh, W, data):
    """Nodal data (X, V, A, S_left, S_right) with the pinned values exact: the waypoint poses
    (in the data's heading winding) and the end velocities."""
    X, V, A, Sl, Sr = data
    X = np.array(X, float)
    X[mesh.waypoint_knots] = problem.space.nearest_representative(W, X[mesh.waypoint_knots])
    V = np.array(V, float)
    V[0], V[-1] = problem.v0, problem.vT
    return X, V, np.array(A, float), np.array(Sl, float), np.array(Sr, float)


def _transfer_multipliers(coarse: Mesh, mesh: Mesh, mu: np.ndarray) -> np.ndarray:
    kc, _ = coarse.locate(mesh.knots[:-1] + 0.5 * mesh.h)
    return mu.reshape(-1, 3)[kc]


#: a coarse level's (relative) defect tolerance, beside its step tolerance
#: :data:`planner.direct.COARSE_TOL`: its solution only starts the next level, whose first
#: step (the change of discretisation) is about 1e-2 relative
COARSE_CTOL = 1e-8


def _solve_level(problem, mesh, data, mu, tol, max_iter, verbose, label, ctol=FINE_CTOL):
    lay = Layout(problem, mesh)
    z = lay.pack(*data)
    z, mu, info, ev = sqp(lay, z, _targets(lay, z), mu, tol=tol, max_iter=max_iter, verbose=verbose, label=label,
                          ctol=ctol)
    return lay, z, mu, info, ev


def solve_constrained(problem: Problem, dt: float = 0.01, guess=None, tol: float = 1e-9, max_iter: int = MAX_ITER,
                      verbose: bool = False, windings=None, log_segments=None, sides=None) -> ConstrainedTrajectory:
    """The direct method for a space with a velocity constraint (see the module docstring).

    Args:
        dt: target knot spacing [s]; each segment gets round(T_i/dt) ≥ 2 equal steps.
        guess: optional start (see the module docstring).
        tol: relative step tolerance.
        max_iter: SQP iteration limit per level (the relaxed starts' solves: at most
            :data:`planner.direct.STAGE_MAX_ITER`).
        windings: SE(2): extra 2π turns of the heading per segment (integers).
        log_segments: the relaxed start's one-parameter subgroups per segment.
        sides: {obstacle index: ±1}: the side of each obstacle the relaxed start's repair
            passes.

    Raises:
        ProblemError: bad dt, windings, guess, or an obstacle type the transcription lacks.
        SolverError: no collision-free start, no convergence.
    """
    t_start = time.perf_counter()
    check_problem(problem)
    if windings is not None:
        w = np.asarray(windings)
        if w.shape != (problem.num_segments,) or not np.all(np.isfinite(w)) or np.any(w != np.round(w)):
            raise ProblemError(f"windings: expected {problem.num_segments} integers (extra 2π turns of the heading "
                               f"per segment), got {windings!r}")
    mesh = Mesh.build(problem.times, dt)
    W = internal_waypoints(problem, windings)
    label = "direct"
    notes = {}
    if guess is not None:
        levels = [mesh]
        data = nodal_from_guess(problem, mesh, guess, W)
    else:
        levels = _coarse_meshes(problem, dt)
        if not levels:  # the continuation is worth a coarse level even at half the knots
            coarse = Mesh.from_steps(problem.times, np.maximum(np.round(np.diff(problem.times) / 0.1), 4).astype(int))
            if coarse.num_intervals < mesh.num_intervals:
                levels = [coarse]
        levels = levels + [mesh]
    mu = None
    lay = z = info = ev = None
    for lv, m_ in enumerate(levels):
        last = lv == len(levels) - 1
        lab = label if last else "direct/coarse"
        lvl_tol, lvl_ctol = (tol, FINE_CTOL) if last else (COARSE_TOL, COARSE_CTOL)
        if lv == 0 and guess is None:
            lay, z, mu, info, ev = _solve_from_relaxed(problem, m_, W, windings, log_segments, sides, lvl_tol,
                                                       max_iter, verbose, lab, notes, lvl_ctol)
        else:
            if lv > 0:
                prev = ConstrainedTrajectory(problem, lay, z, None, ev)
                # (the coarse curve meets the waypoints only to its defect tolerance: the next
                # level pins them exactly)
                data = _pinned(problem, m_, W, prev.knot_data(m_.knots))
                mu = _transfer_multipliers(lay.mesh, m_, mu)
                notes.setdefault("levels", []).append({"intervals": lay.M, "iterations": info.iterations})
            try:
                lay, z, mu, info, ev = _solve_level(problem, m_, data, mu, lvl_tol, max_iter, verbose, lab, lvl_ctol)
            except SolverError:
                if guess is not None:
                    raise
                # the coarser curve dips into a disk between its Gauss nodes: start this level afresh
                notes["restarted level"] = lv
                lay, z, mu, info, ev = _solve_from_relaxed(problem, m_, W, windings, log_segments, sides, lvl_tol,
                                                           max_iter, verbose, lab, notes, lvl_ctol)
        if not info.converged and not last:
            break
    info.solve_time = time.perf_counter() - t_start
    info.notes.update(notes)
    if not info.converged:
        diag = SolverDiagnostics(label, info.iterations, info.residual, info.cost_history, "not converged")
        raise SolverError(f"direct method did not converge on {problem.space.name} (defect "
                          f"{info.notes.get('defect', np.nan):.2e}, last step {info.notes.get('step', np.nan):.2e}"
                          + (f"; {info.notes['stopped']}" if "stopped" in info.notes else "") + ")", diag)
    th = z[12 * np.arange(lay.K) + 2][lay.mesh.waypoint_knots]
    info.notes["windings"] = np.round((np.diff(th) - _wrap(np.diff(problem.waypoints[:, 2]))) / (2 * np.pi)
                                      ).astype(int).tolist()
    info.notes["defect_multipliers"] = mu
    return ConstrainedTrajectory(problem, lay, z, info, ev, mu)


class ConstrainedHermite:
    """The transcription a space with a velocity constraint declares (``space.transcription``):
    what the shared direct-method code asks of it — :meth:`evaluate` (the curve's energy, for
    :func:`planner.discretisation.evaluate_curve`), :meth:`clearance` (for
    :func:`planner.discretisation.fine_clearance`) and :meth:`solve` (for
    :func:`planner.direct.solve_direct`).

    Nodal data come as the base class's (X, V, A); v'' (left and right limits) travels in
    the ``chart`` slot, or is estimated from differences of v' when absent (nodal data made
    outside the solver).
    """

    def _layout_and_z(self, problem, mesh, X, V, A, chart):
        Sl, Sr = chart if chart is not None else second_derivatives_from(mesh, np.asarray(A, float))
        lay = Layout(problem, mesh)
        return lay, lay.pack(X, V, A, Sl, Sr)

    def evaluate(self, problem, mesh, X, V, A, gradient=False, hessian=False, tau=None, weights=None, chart=None):
        check_problem(problem)
        lay, z = self._layout_and_z(problem, mesh, X, V, A, chart)
        ev = evaluate(lay, z, 0)
        return CurveEvaluation(ev.cost, ev.cost_terms, ev.feasible, None, None, None,
                               chart=chart if chart is not None else second_derivatives_from(mesh, np.asarray(A, float)))

    def clearance(self, problem, mesh, X, V, A, samples_per_interval: int = 8, chart=None) -> np.ndarray:
        """Minimum signed clearance to each obstacle on a grid ``samples_per_interval``
        times finer than the knots."""
        if not problem.obstacles:
            return np.zeros(0)
        Sl, Sr = chart if chart is not None else second_derivatives_from(mesh, np.asarray(A, float))
        tau = np.arange(samples_per_interval) / samples_per_interval
        t = np.concatenate([(mesh.knots[:-1, None] + tau[None, :] * mesh.h[:, None]).reshape(-1), mesh.knots[-1:]])
        x = curve(mesh, np.asarray(X, float), np.asarray(V, float), np.asarray(A, float), Sl, Sr, t, 0)[0]
        ts = t - problem.times[0]  # a moving disk's centre at each sample's time
        return np.array([float(np.min(ob.clearance(problem.space, x, ts))) for ob in problem.obstacles])

    def solve(self, problem, dt=0.01, guess=None, tol=1e-9, max_iter=MAX_ITER, verbose=False, windings=None,
              log_segments=None, sides=None):
        return with_constrained_kernels(problem, solve_constrained, problem, dt, guess, tol, max_iter, verbose,
                                        windings, log_segments, sides)
