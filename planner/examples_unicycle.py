"""The paper's unicycle example (section 4, Problem 3) and the planar rigid body beside it.

The paper prints twists as (a, b1, b2) = (ω, vx, vy); planner orders them (vx, vy, ω).

As printed the data are NOT admissible for the unicycle:

* v(0) = (a, b) = (1, 1, 1) and v(2.28) = (−1, 1, 1) have lateral velocity vy = b2 = 1,
  which violates the knife-edge constraint vy = 0;
* the waypoint γ(1.33) = (1.5, 1.5, 2π/3) lies inside the second disk (radius √2 centred
  at (2, 2)): its distance to the centre is 0.707 < 1.414, so V₂ < 0 there and every
  curve through it crosses the obstacle.

:func:`paper_unicycle_problem` uses the nearest admissible data: vy set to 0 keeping vx
and ω (v0 = (1, 0, 1), vT = (1, 0, −1)), and the waypoint moved along the ray from (2, 2)
through (1.5, 1.5) to (0.9, 0.9): distance 1.1·√2 = 1.556 from (2, 2) (clearance 0.141 m to
disk 2) and 0.9·√2 = 1.273 from the origin (clearance 0.273 m to disk 1). Along that ray
the admissible points form the gap between the disks, (0.707, 0.707)–(1, 1); (0.9, 0.9)
is just outside disk 2 with a tenth of its radius to spare and leaves room to pass between
the disks. The heading 2π/3 is kept.
"""

from __future__ import annotations

import numpy as np

from .errors import ProblemError
from .groups import SE2
from .obstacles import Sphere
from .problem import Problem
from .unicycle import Unicycle

#: the moved waypoint (x, y) of γ(1.33), see the module docstring
ADMISSIBLE_WAYPOINT_1 = (0.9, 0.9)


def paper_unicycle_printed() -> dict:
    """The paper's unicycle data exactly as printed.

    Returns:
        dict with keys ``mass`` (m = 1), ``inertia`` (J = 2), ``sigma`` (0.5), ``h``
        (0.01, the paper's step), ``obstacles`` (list of (center, radius, tau):
        ((0, 0), 1, 1.7) and ((2, 2), √2, 0.9)), ``times`` (0, 1.33, 1.92, 2.28),
        ``waypoints`` ((x, y, θ): (2, −1, π/3), (1.5, 1.5, 2π/3), (0.5, 3.5, π/2),
        (3.5, 5.25, 0)), ``v0_paper`` / ``vT_paper`` (as printed, (a, b1, b2) =
        (ω, vx, vy)): (1, 1, 1) and (−1, 1, 1), and ``v0`` / ``vT`` the same in planner's
        (vx, vy, ω) order: (1, 1, 1) and (1, 1, −1).
    """
    v0p = (1.0, 1.0, 1.0)
    vTp = (-1.0, 1.0, 1.0)
    reorder = lambda a: (a[1], a[2], a[0])  # noqa: E731  (ω, vx, vy) -> (vx, vy, ω)
    return {
        "mass": 1.0,
        "inertia": 2.0,
        "sigma": 0.5,
        "h": 0.01,
        "obstacles": [((0.0, 0.0), 1.0, 1.7), ((2.0, 2.0), float(np.sqrt(2.0)), 0.9)],
        "times": (0.0, 1.33, 1.92, 2.28),
        "waypoints": [
            (2.0, -1.0, np.pi / 3),
            (1.5, 1.5, 2 * np.pi / 3),
            (0.5, 3.5, np.pi / 2),
            (3.5, 5.25, 0.0),
        ],
        "v0_paper": v0p,
        "vT_paper": vTp,
        "v0": reorder(v0p),
        "vT": reorder(vTp),
    }


def _obstacles(data):
    return [Sphere(c, r, tau) for c, r, tau in data["obstacles"]]


def printed_problem_errors() -> list[ProblemError]:
    """Build the printed unicycle problem and collect why it is rejected.

    Each inadmissible item is tried on its own (the rest made admissible), so every
    reason is reported: the lateral velocity in v0, the lateral velocity in vT, and the
    waypoint inside the second disk.

    Returns:
        the list of :class:`ProblemError` raised (3 for the printed data).
    """
    d = paper_unicycle_printed()
    fixed = admissible_data()
    errors = []
    variants = [
        dict(v0=d["v0"]),
        dict(vT=d["vT"]),
        dict(waypoints=d["waypoints"]),
    ]
    for change in variants:
        args = dict(fixed)
        args.update(change)
        try:
            _build(Unicycle(d["mass"], d["inertia"]), args)
        except ProblemError as exc:
            errors.append(exc)
    return errors


def build_printed_problem() -> Problem:
    """The printed data as a unicycle problem: raises the first ProblemError (v0's vy)."""
    d = paper_unicycle_printed()
    return _build(Unicycle(d["mass"], d["inertia"]), d)


def admissible_data() -> dict:
    """The printed data with the minimal fixes (see the module docstring)."""
    d = paper_unicycle_printed()
    wps = list(d["waypoints"])
    wps[1] = (ADMISSIBLE_WAYPOINT_1[0], ADMISSIBLE_WAYPOINT_1[1], wps[1][2])
    d["waypoints"] = wps
    d["v0"] = (d["v0"][0], 0.0, d["v0"][2])
    d["vT"] = (d["vT"][0], 0.0, d["vT"][2])
    return d


def _build(space, d) -> Problem:
    return Problem(space, d["times"], [np.array(w) for w in d["waypoints"]], d["v0"], d["vT"],
                   sigma=d["sigma"], obstacles=_obstacles(d))


def paper_unicycle_problem() -> Problem:
    """The paper's unicycle example with the nearest admissible data: v0 = (1, 0, 1),
    vT = (1, 0, −1) (vx, vy, ω), γ(1.33) = (0.9, 0.9, 2π/3); m = 1, J = 2, σ = 0.5,
    τ₁ = 1.7 (unit disk at the origin), τ₂ = 0.9 (radius √2 at (2, 2))."""
    d = admissible_data()
    return _build(Unicycle(d["mass"], d["inertia"]), d)


def paper_planar_body_problem() -> Problem:
    """The free planar rigid body (``SE2(mass=1, inertia=2)``, no velocity constraint) on
    the same admissible data, for the side-by-side with the unicycle; solve it with
    ``planner.solve(problem, method="direct")``."""
    d = admissible_data()
    return _build(SE2(d["mass"], d["inertia"]), d)
