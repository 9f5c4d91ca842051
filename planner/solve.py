"""``planner.solve``: one entry point for every method."""

from __future__ import annotations

from .errors import ProblemError
from .problem import Problem
from .trajectory import Trajectory

METHODS = ("direct",)


def solve(problem: Problem, method: str = "direct", dt: float = 0.01, **options) -> Trajectory:
    """Solve a planning problem.

    Args:
        problem: a :class:`~planner.problem.Problem`.
        method: ``"direct"`` (Gauss–Newton on a C² Hermite discretisation).
        dt: knot spacing [s].
        **options: passed to the method (``guess``, ``tol``, ``max_iter``, ``verbose``).

    Returns:
        A :class:`~planner.trajectory.Trajectory`.

    Raises:
        ProblemError: bad input (unknown method, bad dt, ...).
        SolverError: the method could not produce a valid trajectory.
    """
    if not isinstance(problem, Problem):
        raise ProblemError(f"problem: expected a planner.Problem, got {type(problem).__name__}")
    if method == "direct":
        from .direct import solve_direct

        return solve_direct(problem, dt=dt, **options)
    raise ProblemError(f"method: unknown method {method!r}; valid methods: {', '.join(METHODS)}")
