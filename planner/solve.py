"""``planner.solve``: one entry point for every method."""

from __future__ import annotations

import importlib

from .errors import ProblemError
from .problem import Problem
from .trajectory import Trajectory

#: method name -> "module:function" implementing it for the Riemannian spaces
METHODS = {
    "direct": "planner.direct:solve_direct",
    "shooting": "planner.shooting:solve_shooting",
    "paper": "planner.paper_method:solve_paper",
}


def _load(spec: str):
    module, func = spec.split(":")
    return getattr(importlib.import_module(module), func)


def solve(
    problem: Problem, method: str = "direct", dt: float = 0.01, explore: bool = False, **options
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
        **options: passed to the method (``guess``, ``tol``, ``max_iter``, ``verbose``, ...).

    Returns:
        A :class:`~planner.trajectory.Trajectory`.

    Raises:
        ProblemError: bad input (unknown method, bad dt, ...).
        SolverError: the method could not produce a valid trajectory.
    """
    if not isinstance(problem, Problem):
        raise ProblemError(f"problem: expected a planner.Problem, got {type(problem).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        raise ProblemError(f"method: unknown method {method!r}; valid methods: {', '.join(METHODS)}")
    if explore:
        from .explore import explore as _explore

        return _explore(problem, method=method, dt=dt, **options)
    # spaces with velocity constraints (sub-Riemannian) bring their own solvers
    custom = getattr(problem.space, "solve_methods", None)
    if custom is not None:
        return custom(problem, method=method, dt=dt, **options)
    return _load(METHODS[method])(problem, dt=dt, **options)
