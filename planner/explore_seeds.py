"""Several local minima of a robot problem: solve from several sampling-based seeds.

A robot in clutter has no discrete list of homotopy classes to enumerate (unlike a
rotation's long or short way, or a disk's two sides); its local minima are reached from
collision-free starts in different corridors. :func:`explore_seeds` solves the problem
from the default start (the joint-space geodesic, or a seed if that collides) and from
up to ``count`` distinct OMPL seeds (:func:`planner.seeding.seeds`: different RRTConnect
runs whose knots differ by more than a Hausdorff distance), and returns the lowest-J
trajectory, with every start listed in ``alternatives`` as the other spaces' explore does.
"""

from __future__ import annotations

import numpy as np

from .direct import solve_direct
from .discretisation import Mesh
from .errors import SolverError
from .explore import Alternative, ExplorationReport
from .problem import Problem
from .seeding import seed_nodal_data, seeds
from .trajectory import Trajectory


def explore_seeds(problem: Problem, dt: float = 0.01, count: int = 4, seed: int | None = 0,
                  plan_time: float = 2.0, **options) -> Trajectory:
    """The lowest-J solution over the default start and ``count`` distinct OMPL seeds.

    Raises:
        SolverError: no start could be solved.
    """
    opts = {k: v for k, v in options.items() if k in ("tol", "max_iter")}
    alts: list[Alternative] = []
    try:
        default = solve_direct(problem, dt=dt, seed=seed, plan_time=plan_time, **opts)
        alts.append(Alternative(None, default.cost, "solved", default, "default start"))
    except SolverError as exc:
        alts.append(Alternative(None, np.inf, f"dropped: {str(exc).splitlines()[0][:80]}", None, "default start"))
    mesh = Mesh.build(problem.times, dt)
    found = 0
    try:
        for k, X in enumerate(seeds(problem, mesh, count, seed=seed, plan_time=plan_time)):
            found += 1
            label = f"OMPL seed {k}"
            try:
                guess = Trajectory(problem, mesh, *seed_nodal_data(problem, mesh, X, verify=False))
                traj = solve_direct(problem, dt=dt, guess=guess, **opts)
                alts.append(Alternative(None, traj.cost, "solved", traj, label))
            except SolverError as exc:
                alts.append(Alternative(None, np.inf, f"dropped: {str(exc).splitlines()[0][:80]}", None, label))
    except SolverError as exc:  # no seed at all in the time budget
        alts.append(Alternative(None, np.inf, f"no seed: {str(exc).splitlines()[0][:80]}", None, "OMPL seeds"))
    alts.sort(key=lambda a: a.cost)
    best = alts[0]
    if best.trajectory is None:
        raise SolverError("explore: no start could be solved (" + "; ".join(a.status for a in alts) + ")")
    chosen = best.trajectory
    chosen.homotopy = None
    chosen.homotopy_description = best.description
    chosen.alternatives = alts
    chosen.exploration = ExplorationReport(None, None, alts, len(alts))
    chosen.info.notes["explored_seeds"] = found
    return chosen
