"""Benchmark scenarios.

* ``paper_se3``: the paper's SE(3) example (J = M = I), ``models/se3_two_spheres.toml``.
* ``paper_se3_hector``: the same with the hector quadrotor's inertia, ``models/se3_hector.toml``.
* ``so3_forbidden``: SO(3) with a forbidden orientation, ``models/so3_forbidden.toml``.
* ``unicycle``: the paper's unicycle, ``models/unicycle.toml``.
* ``se3_blocked``: SE(3), identity inertia, where the obstacle is really in the way: the
  geodesic from (−2, 0, 0) to (2, 0, 0) in 2 s (rest to rest, a quarter turn about the x
  axis, so the screw motion's path is the straight segment) passes 0.05 m from the centre
  of a sphere of radius 0.6 at (0, 0.05, 0), so the interpolation crosses it and every
  solver must go around.

Scaling families (all SE(3), identity inertia, σ = 0.5):

* :func:`waypoint_chain` — ``n`` waypoints on a helix, 0.2 s apart (3, 30, 300 waypoints).
* :func:`obstacle_field` — the paper's example with ``k`` spheres (the paper's two plus
  small spheres away from the path, deterministic positions).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import planner


def se3_blocked_problem() -> planner.Problem:
    """The straight path crosses a sphere (see the module docstring)."""
    R1 = pin.utils.rpyToMatrix(np.pi / 2, 0.0, 0.0)
    waypoints = [pin.SE3(np.eye(3), np.array([-2.0, 0.0, 0.0])), pin.SE3(R1, np.array([2.0, 0.0, 0.0]))]
    obstacles = [planner.Sphere([0.0, 0.05, 0.0], 0.6, 0.5)]
    return planner.Problem(planner.SE3(), [0.0, 2.0], waypoints, np.zeros(6), np.zeros(6), sigma=0.5,
                           obstacles=obstacles)


def unicycle_problem():
    """The paper's unicycle, or None (with the reason) if planner.unicycle is not usable."""
    try:
        return planner.bundled("unicycle").problem, ""
    except Exception as exc:  # pragma: no cover - depends on the other engineer's work
        return None, f"planner.unicycle not usable: {exc}"


def waypoint_chain(n: int, spacing: float = 0.2) -> planner.Problem:
    """``n`` waypoints on a helix (radius 1 m, 0.35 rad and 0.08 m up per waypoint, heading
    along the tangent), ``spacing`` seconds apart, zero end velocities."""
    times = spacing * np.arange(n)
    waypoints = []
    for i in range(n):
        s = 0.35 * i
        p = np.array([np.cos(s), np.sin(s), 0.08 * i])
        waypoints.append(pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, s + np.pi / 2), p))
    return planner.Problem(planner.SE3(), times, waypoints, np.zeros(6), np.zeros(6), sigma=0.5)


def obstacle_field(k: int) -> planner.Problem:
    """The paper's example with ``k`` ≥ 2 spheres: its two, plus k − 2 small spheres of
    radius 0.1 m on a deterministic grid far (> 1.5 m) from the paper's optimal path."""
    base = planner.bundled("se3_two_spheres").problem
    obs = list(base.obstacles)
    if k > 2:
        rng = np.random.default_rng(1234)
        ref = planner.solve(base, dt=0.02).positions(np.linspace(0, 1.87, 200))
        while len(obs) < k:
            c = rng.uniform([-8, -4, -6], [6, 10, 8])
            if np.min(np.linalg.norm(ref - c, axis=1)) > 1.5 and np.linalg.norm(c) > 1.2 and np.linalg.norm(c - 2) > 1.6:
                obs.append(planner.Sphere(c, 0.1, 0.05))
    return planner.Problem(base.space, base.times, [base.space.to_user_point(w) for w in base.waypoints],
                           base.v0, base.vT, sigma=base.sigma, obstacles=obs)


def main_scenarios() -> dict:
    """name -> (problem or None, reason if None)."""
    uni, why = unicycle_problem()
    return {
        "paper_se3": (planner.bundled("se3_two_spheres").problem, ""),
        "paper_se3_hector": (planner.bundled("se3_hector").problem, ""),
        "so3_forbidden": (planner.bundled("so3_forbidden").problem, ""),
        "unicycle": (uni, why),
        "se3_blocked": (se3_blocked_problem(), ""),
    }
