"""The paper's problems as the tests use them: the bundled scenario files
(``planner.bundled``), variants derived from them, and the unicycle's data as printed.

The scenario files in ``models/`` are the only copy of the problems; this module only
derives from them (another inertia, another forbidden-orientation cone, no obstacle) and
keeps the paper's printed unicycle data, which is not admissible and so cannot be a
scenario file.

Twists in the paper are written (angular a, linear b); planner uses Pinocchio's
(linear, angular) order, so the paper's (a, b) becomes Motion(b, a).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import planner
from planner.models import load_example_robot_urdf
from planner.obstacles import ForbiddenOrientation, Sphere


def rot_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the y axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _with(problem: planner.Problem, space=None, obstacles=None) -> planner.Problem:
    """``problem`` with another space (same inertia layout) and/or other obstacles."""
    sp = problem.space if space is None else space
    return planner.Problem(sp, problem.times, list(problem.space.to_user_points(problem.waypoints)),
                           problem.space.to_user_velocity(problem.v0),
                           problem.space.to_user_velocity(problem.vT), sigma=problem.sigma,
                           obstacles=problem.obstacles if obstacles is None else obstacles)


# ------------------------------------------------------------------------------ SE(3)
def hector_inertia() -> pin.Inertia:
    """The hector quadrotor's base-link inertia, read through Pinocchio from
    example-robot-data's URDF (m = 1.477 kg); the inertia of models/se3_hector.toml."""
    model = load_example_robot_urdf("hector_description", "quadrotor_base.urdf")
    return model.inertias[1].copy()  # the free-flyer body: joint 1's inertia, body frame


def paper_se3_problem(inertia: pin.Inertia | None = None) -> planner.Problem:
    """The paper's SE(3) example (models/se3_two_spheres.toml), with another body
    inertia if ``inertia`` is given (None: the paper's J = M = I)."""
    p = planner.bundled("se3_two_spheres").problem
    return p if inertia is None else _with(p, space=planner.SE3(inertia))


# ------------------------------------------------------------------------------ SO(3)
def so3_forbidden_problem(tau: float = 0.02, radius: float = 0.25) -> planner.Problem:
    """models/so3_forbidden.toml with the cone's ``tau`` and ``radius`` [rad] replaced."""
    p = planner.bundled("so3_forbidden").problem
    if tau == 0.02 and radius == 0.25:
        return p
    (ob,) = p.obstacles
    return _with(p, obstacles=[ForbiddenOrientation(ob.Q, tau=tau, radius=radius)])


def so3_free_problem(inertia=None) -> planner.Problem:
    """models/so3_forbidden.toml without its obstacle (and another inertia if given)."""
    p = planner.bundled("so3_forbidden").problem
    return _with(p, space=None if inertia is None else planner.SO3(inertia), obstacles=[])


# --------------------------------------------------------------------------- unicycle
def paper_unicycle_problem() -> planner.Problem:
    """The paper's unicycle with the nearest admissible data (models/unicycle.toml)."""
    return planner.bundled("unicycle").problem


def paper_planar_body_problem() -> planner.Problem:
    """The free planar body SE2(1, 2) on the unicycle's data (models/planar_body.toml)."""
    return planner.bundled("planar_body").problem


def paper_unicycle_printed() -> dict:
    """The paper's unicycle data exactly as printed (section 4, Problem 3).

    Not admissible: v(0) = (a, b) = (1, 1, 1) and v(2.28) = (−1, 1, 1) have lateral
    velocity vy = b2 = 1 (the knife edge wants vy = 0), and γ(1.33) = (1.5, 1.5, 2π/3)
    lies inside the second disk (0.707 m from (2, 2), radius √2). models/unicycle.toml
    holds the nearest admissible data: vy set to 0, the waypoint moved to (0.9, 0.9).

    Returns:
        dict with ``mass`` (1), ``inertia`` (2), ``sigma`` (0.5), ``h`` (0.01, the paper's
        step), ``obstacles`` ((center, radius, tau) per disk), ``times``, ``waypoints``
        ((x, y, θ)), ``v0_paper``/``vT_paper`` as printed ((ω, vx, vy)) and ``v0``/``vT``
        in planner's (vx, vy, ω) order.
    """
    v0p, vTp = (1.0, 1.0, 1.0), (-1.0, 1.0, 1.0)
    reorder = lambda a: (a[1], a[2], a[0])  # (ω, vx, vy) -> (vx, vy, ω)
    return {
        "mass": 1.0, "inertia": 2.0, "sigma": 0.5, "h": 0.01,
        "obstacles": [((0.0, 0.0), 1.0, 1.7), ((2.0, 2.0), float(np.sqrt(2.0)), 0.9)],
        "times": (0.0, 1.33, 1.92, 2.28),
        "waypoints": [(2.0, -1.0, np.pi / 3), (1.5, 1.5, 2 * np.pi / 3), (0.5, 3.5, np.pi / 2),
                      (3.5, 5.25, 0.0)],
        "v0_paper": v0p, "vT_paper": vTp, "v0": reorder(v0p), "vT": reorder(vTp),
    }


def _printed_build(d: dict) -> planner.Problem:
    return planner.Problem(planner.Unicycle(d["mass"], d["inertia"]), d["times"],
                           [np.array(w) for w in d["waypoints"]], d["v0"], d["vT"],
                           sigma=d["sigma"], obstacles=[Sphere(c, r, t) for c, r, t in d["obstacles"]])


def build_printed_problem() -> planner.Problem:
    """The printed data as a unicycle problem: raises the first ProblemError (v0's vy)."""
    return _printed_build(paper_unicycle_printed())


def printed_problem_errors() -> list[planner.ProblemError]:
    """Why the printed data are rejected, one ProblemError per reason (v0's vy, vT's vy,
    the waypoint inside disk 2): each printed item tried alone on the admissible data."""
    d = paper_unicycle_printed()
    ok = planner.bundled("unicycle").problem
    fixed = dict(d, v0=tuple(ok.v0), vT=tuple(ok.vT),
                 waypoints=[tuple(w) for w in ok.space.to_user_points(ok.waypoints)])
    errors = []
    for change in ({"v0": d["v0"]}, {"vT": d["vT"]}, {"waypoints": d["waypoints"]}):
        try:
            _printed_build({**fixed, **change})
        except planner.ProblemError as exc:
            errors.append(exc)
    return errors
