"""Several local minima: search the discrete homotopy choices and keep the best.

The energy has one local minimum per homotopy class the solver can reach: on SO(3) and
SE(3) each segment may turn the short way (|angle| ≤ π, the default) or the long way
(the same axis, angle − 2π·sign); on SE(2) the heading may wind by 0, +2π or −2π per
segment; and a path may pass an obstacle in its way on either side.

Strategy (not 3^N blindly): greedy coordinate descent. Start from the default class
(shortest rotations, the direct interpolation); a space with its own solvers
(``space.solver_for``) is solved through them, with no obstacle sides (the Unicycle is
not one: it runs the shared direct solver, windings and sides included); sweep the segments in order and, for each
one, solve the alternatives with every other choice kept, on a coarse mesh with a loose
tolerance and an iteration cap (a candidate that does not converge there is dropped);
keep any choice that lowers J. Then flip the side of each obstacle that the current
class's obstacle-free path crosses. Sweep again until a sweep changes nothing (at most
``passes`` sweeps). The energy couples neighbouring segments only through the C²
junctions at the waypoints, so the best choice for one segment depends weakly on the
others; the cost is O(N·k) coarse solves for N segments with k choices each, plus two
solves at the requested dt (the winner and the default, both returned).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constraint.solve import relaxed_problem
from .direct import internal_waypoints, solve_direct
from .discretisation import Mesh, fine_clearance
from .errors import ProblemError, SolverError
from .groups import so3_left_jacobian_inv
from .problem import Problem
from .progress import report
from .trajectory import Trajectory


@dataclass(frozen=True)
class HomotopyClass:
    """Discrete choices that select a local minimum.

    Attributes:
        turns: per segment: 0 = shortest rotation / no extra winding; on SO(3)/SE(3)
            1 = the long way round; on SE(2) ±1 = an extra ±2π of heading.
        sides: ((obstacle index, ±1), ...) for obstacles that the obstacle-free path
            crosses: the side the initial detour takes (+1 the natural one).
    """

    turns: tuple[int, ...]
    sides: tuple[tuple[int, int], ...] = ()

    def describe(self, homotopy: str | None) -> str:
        """Readable form; ``homotopy``: the space's kind of choice (``Space.homotopy``)."""
        if homotopy == "rotation":
            seg = ", ".join("long" if t else "short" for t in self.turns)
        elif homotopy == "winding":
            seg = ", ".join(f"{t:+d}·2π" if t else "0" for t in self.turns)
        else:
            seg = "-"
        s = f"segments: [{seg}]"
        if self.sides:
            s += "; sides: " + ", ".join(f"obstacle {j}: {'natural' if d > 0 else 'mirrored'}" for j, d in self.sides)
        return s


@dataclass
class Alternative:
    """One explored class: its J on the exploration mesh, and the trajectory if kept."""

    homotopy: HomotopyClass
    cost: float
    status: str = "solved"
    trajectory: Trajectory | None = None
    description: str = ""


@dataclass
class ExplorationReport:
    chosen: HomotopyClass
    default: HomotopyClass
    alternatives: list = field(default_factory=list)
    solves: int = 0


def _choices(homotopy: str | None) -> tuple[int, ...]:
    return {"rotation": (0, 1), "winding": (0, 1, -1)}.get(homotopy, (0,))


def _long_way(space, xi: np.ndarray) -> np.ndarray | None:
    """The other one-parameter subgroup with the same end point: angle θ → θ − 2π."""
    w = xi[space.rotation_slice]
    th = np.linalg.norm(w)
    if th < 1e-6:
        return None
    w2 = w * (th - 2 * np.pi) / th
    if space.position_dim == 0:  # a pure rotation (SO(3))
        return w2
    rel = space.exp(xi)
    v = so3_left_jacobian_inv(w2) @ rel[:3, 3]
    return np.concatenate([v, w2])


def _solver_args(problem: Problem, cls: HomotopyClass) -> dict:
    space = problem.space
    args: dict = {} if _own_solvers(problem) else {"sides": dict(cls.sides) or None}
    if space.homotopy == "winding":
        args["windings"] = list(cls.turns)
    elif space.homotopy == "rotation":
        W = internal_waypoints(problem)
        segs = []
        for i, t in enumerate(cls.turns):
            xi = space.difference(W[i], W[i + 1])
            if t:
                alt = _long_way(space, xi)
                if alt is None:
                    raise ProblemError(f"segment {i}: no long-way rotation (the rotation is the identity)")
                xi = alt
            segs.append(xi)
        args["log_segments"] = segs
    return args


def _own_solvers(problem: Problem) -> bool:
    """Whether the space brings its own direct solver (``space.solver_for("direct")``): then
    every solve goes through it."""
    return problem.space.solver_for("direct") is not None


def _solve_class(problem: Problem, method: str, dt: float, cls: HomotopyClass, **options):
    args = _solver_args(problem, cls)
    if _own_solvers(problem):
        if method != "direct":
            options = dict(options)
            options["guess"] = problem.space.solver_for("direct")(
                problem, dt=dt, **args, **{k: v for k, v in options.items() if k in ("tol", "max_iter")})
            return problem.space.solver_for(method)(problem, dt=dt, **options)
        return problem.space.solver_for("direct")(problem, dt=dt, **args, **options)
    return solve_direct(problem, dt=dt, **args, **options)


def _crossed_obstacles(problem: Problem, dt: float, cls: HomotopyClass) -> list[int]:
    """Obstacles that the obstacle-free solution of this class crosses (on a space with a
    velocity constraint, that of the relaxed space, whose start the sides steer; none for
    spaces with their own solvers)."""
    if not problem.obstacles or _own_solvers(problem):
        return []
    if problem.space.velocity_constraint is not None:
        # the sides steer the start on the relaxed space (planner.constraint.solve): its path
        problem = relaxed_problem(problem)
    free = problem.without_obstacles()
    try:
        traj = solve_direct(free, dt=dt, tol=1e-6, max_iter=30, **{k: v for k, v in _solver_args(problem, cls).items() if k != "sides"})
    except SolverError:
        return []
    clr = fine_clearance(problem, traj.mesh, traj.X, traj.V, traj.A, 8)
    return [j for j, c in enumerate(clr) if c <= 0]


def explore(
    problem: Problem,
    method: str = "direct",
    dt: float = 0.01,
    coarse_dt: float = 0.05,
    passes: int = 2,
    verbose: bool = False,
    solver=None,
    **options,
) -> Trajectory:
    """Solve the alternatives, return the trajectory with the lowest J.

    ``solver``: the function that solves the final class with a method other than
    ``"direct"`` from the direct solution (``planner.solve`` passes itself).

    The returned trajectory has ``homotopy`` (its :class:`HomotopyClass`),
    ``homotopy_description`` and ``alternatives`` (every explored class with its J on the
    exploration mesh; the default's and the winner's entries carry their trajectories at
    the requested dt), sorted by J.
    """
    space = problem.space
    n_seg = problem.num_segments
    choices = _choices(space.homotopy)
    steps = np.maximum(np.round(np.diff(problem.times) / coarse_dt), 4)
    cdt = float(max(dt, np.min(np.diff(problem.times) / steps)))
    Mesh.build(problem.times, dt)  # validate dt early
    cache: dict[HomotopyClass, Alternative] = {}
    report_solves = 0

    def cost_of(cls: HomotopyClass) -> float:
        nonlocal report_solves
        if cls in cache:
            return cache[cls].cost
        report_solves += 1
        try:
            traj = _solve_class(problem, "direct", cdt, cls, tol=1e-6, max_iter=40)
            alt = Alternative(cls, traj.cost, "solved", description=cls.describe(space.homotopy))
        except (SolverError, ProblemError) as exc:
            alt = Alternative(cls, np.inf, f"dropped: {str(exc).splitlines()[0][:80]}", description=cls.describe(space.homotopy))
        cache[cls] = alt
        report("explore", report_solves, f"[explore] {alt.description}: J = {alt.cost:.6g} ({alt.status})",
               cost=alt.cost, verbose=verbose)
        return alt.cost

    default = HomotopyClass(tuple([0] * n_seg))
    best = default
    best_cost = cost_of(best)
    for _ in range(max(1, passes)):
        changed = False
        for i in range(n_seg):
            for c in choices:
                if c == best.turns[i]:
                    continue
                turns = list(best.turns)
                turns[i] = c
                cand = HomotopyClass(tuple(turns), best.sides)
                J = cost_of(cand)
                if J < best_cost * (1 - 1e-9):
                    best, best_cost, changed = cand, J, True
        for j in _crossed_obstacles(problem, cdt, best):
            sides = dict(best.sides)
            sides[j] = -sides.get(j, 1)
            cand = HomotopyClass(best.turns, tuple(sorted(sides.items())))
            J = cost_of(cand)
            if J < best_cost * (1 - 1e-9):
                best, best_cost, changed = cand, J, True
        if not changed:
            break
    if not np.isfinite(best_cost):
        raise SolverError("explore: no class could be solved")

    def final(cls: HomotopyClass) -> Trajectory:
        if _own_solvers(problem):
            return _solve_class(problem, method, dt, cls, **options)
        traj = solve_direct(problem, dt=dt, **_solver_args(problem, cls), **{k: v for k, v in options.items() if k in ("tol", "max_iter")})
        if method != "direct":
            traj = solver(problem, method=method, dt=dt, guess=traj, **options)
        return traj

    chosen = final(best)
    cache[best].trajectory = chosen
    cache[best].cost = chosen.cost
    if best != default:
        try:
            dtraj = final(default)
            cache[default].trajectory = dtraj
            cache[default].cost = dtraj.cost
        except SolverError as exc:
            cache[default].status = f"failed at dt={dt}: {exc}"
    alts = sorted(cache.values(), key=lambda a: a.cost)
    chosen.homotopy = best
    chosen.homotopy_description = best.describe(space.homotopy)
    chosen.alternatives = alts
    chosen.exploration = ExplorationReport(best, default, alts, report_solves)
    return chosen
