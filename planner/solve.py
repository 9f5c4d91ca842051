"""``planner.solve``: one entry point for every method, and one guard on every result.

Every method's trajectory passes the same post-conditions before it is returned
(:func:`check_result`): through the waypoints, with the end velocities, clear of every
obstacle on a grid 16 times finer than the knots, and inside the space's own limits (a
robot's joint limits and self-collision pairs). A method that cannot meet them raises
:class:`~planner.errors.SolverError`; a trajectory that fails them is never returned.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .direct import solve_direct
from .errors import ProblemError, SolverDiagnostics, SolverError
from .explore import explore as _explore
from .explore_seeds import explore_seeds
from .paper_method import solve_paper
from .problem import Problem
from .progress import callback_scope
from .shooting import solve_shooting
from .timing import optimize_waypoint_times
from .trajectory import Trajectory

#: method name -> solver(problem, dt=..., **options) -> Trajectory
METHODS: dict[str, Callable[..., Trajectory]] = {
    "direct": solve_direct,
    "shooting": solve_shooting,
    "paper": solve_paper,
}

#: waypoint error [in the space's distance] above which a result is rejected
WAYPOINT_TOL = 1e-6


def check_result(problem: Problem, traj: Trajectory, method: str = "") -> Trajectory:
    """Raise SolverError unless ``traj`` meets the planner's post-conditions (see the module
    docstring); return it otherwise. The obstacles are checked on a grid 16 times finer
    than the knots, refined where a dip could fall between its samples
    (:meth:`Trajectory.contact_clearance`), unless the knots' clearances and the speed
    bound prove the curve clear at every t (:meth:`Trajectory.proven_clear`); a robot's
    self pairs and joint limits by its space's own check (:meth:`planner.joint_space.JointSpace.check_trajectory`: self pairs
    on a grid 4 times finer, without that refinement)."""
    diag = SolverDiagnostics(method or traj.info.method, traj.info.iterations, traj.info.residual,
                             list(traj.info.cost_history))
    scale = 1.0 + float(np.max(np.abs(problem.space.configuration(problem.waypoints))))
    if traj.max_waypoint_error() > WAYPOINT_TOL * scale:
        err = traj.waypoint_errors()
        i = int(np.argmax(err))
        diag.message = "waypoint missed"
        raise SolverError(f"trajectory misses waypoints[{i}] by {err[i]:.3g}", diag)
    if problem.obstacles and not traj.proven_clear():  # (else clear at every t)
        clr = traj.contact_clearance(16).min(axis=1, initial=np.inf)  # (refined near contact)
        if np.any(clr <= 0):
            j = int(np.argmin(clr))
            diag.message = "collision"
            ob = problem.obstacles[j]
            raise SolverError(f"trajectory touches obstacle {j} ({ob.kind}, clearance {clr[j]:.3g} {ob.unit})", diag)
    problem.space.check_trajectory(traj)
    return traj


def solve(
    problem: Problem,
    method: str = "direct",
    dt: float = 0.01,
    explore: bool = False,
    optimize_times: bool = False,
    callback: Callable[..., object] | None = None,
    **options,
) -> Trajectory:
    """Solve a planning problem.

    Args:
        problem: a :class:`~planner.problem.Problem`.
        method: ``"direct"`` (Gauss–Newton on a C² Hermite discretisation),
            ``"shooting"`` (multiple shooting on the necessary conditions) or ``"paper"``
            (the paper's single shooting with symplectic Euler, a baseline).
        dt: knot spacing [s].
        explore: search the discrete homotopy choices (long/short rotations, heading
            windings, sides of obstacles; see :mod:`planner.explore`) and return the
            lowest-J trajectory, with ``homotopy`` and ``alternatives`` attached. The
            default keeps the shortest rotations and the direct interpolation.
        optimize_times: also choose the interior waypoint times (first and last fixed,
            order kept) that minimise J (:mod:`planner.timing`); ``traj.waypoint_times``
            holds them and ``traj.cost`` is J there.
        callback: ``callback(info)`` once per solver iteration, with a
            :class:`planner.progress.Iteration` (solver, iteration, cost, residual, step,
            alpha); nested solves (explore, optimised times) report too. The reports also
            go to the ``"planner"`` logger at INFO (:mod:`planner.progress`).
        **options: passed to the method (``guess``, ``tol``, ``max_iter``, ``verbose``
            (print one line per iteration), ...).

    Returns:
        A :class:`~planner.trajectory.Trajectory` that meets :func:`check_result`.

    Raises:
        ProblemError: bad input (unknown method, bad dt, a method the space does not
            support, ...).
        SolverError: the method could not produce a valid trajectory.
    """
    if not isinstance(problem, Problem):
        raise ProblemError(f"problem: expected a planner.Problem, got {type(problem).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        raise ProblemError(f"method: unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    space = problem.space
    if method != "direct" and not space.supports_shooting:
        raise ProblemError(
            f"method: {method!r} is not available on {space.name} (its necessary conditions are "
            f"not implemented for a configuration-dependent metric); use method='direct'"
        )
    if optimize_times and explore:
        raise ProblemError("optimize_times: cannot be combined with explore=True yet")
    with callback_scope(callback):
        if optimize_times:
            traj = optimize_waypoint_times(problem, dt=dt, **options)
            if method != "direct":
                traj = METHODS[method](traj.problem, dt=dt, guess=traj, **options)
            return check_result(traj.problem, traj, method)
        if explore and space.sampled_homotopies:  # robots: local minima from distinct seeds
            traj = explore_seeds(problem, dt=dt, **options)
        elif explore:
            traj = _explore(problem, method=method, dt=dt, solver=solve, **options)
        else:
            own = space.solver_for(method)
            traj = (own or METHODS[method])(problem, dt=dt, **options)
    return check_result(problem, traj, method)
