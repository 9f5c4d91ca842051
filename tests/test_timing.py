"""Optimal waypoint times: on Rⁿ with no obstacles J(T) is the clamped cubic spline's
energy, so the optimised times must match an independent minimisation of that closed
form; the finite-difference derivative the optimiser uses must match the closed form's."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

import planner
from planner.timing import optimize_waypoint_times

TIMES = np.array([0.0, 0.5, 1.7, 2.0])
W = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 1.0], [3.0, 3.0]])
V0, VT = np.array([0.5, 0.0]), np.zeros(2)


def spline_energy(times):
    """½∫|x''|² of the clamped cubic spline (x'' is linear on each segment)."""
    cs = CubicSpline(times, W, bc_type=((1, V0), (1, VT)))
    a = cs(times[:-1], 2)
    b = cs(times[1:], 2)
    h = np.diff(times)[:, None]
    return 0.5 * float(np.sum(h / 3 * (a * a + a * b + b * b)))


def test_times_match_the_independent_spline_optimum():
    pb = planner.Problem(planner.Euclidean(2), TIMES, W, V0, VT)
    traj = planner.solve(pb, dt=0.05, optimize_times=True)
    dmin = max(2 * 0.05, 0.05 * 2.0 / 3)
    cons = {"type": "ineq", "fun": lambda z: np.diff(np.concatenate([[0.0], z, [2.0]])) - dmin}
    ref = minimize(lambda z: spline_energy(np.concatenate([[0.0], z, [2.0]])), TIMES[1:-1],
                   method="SLSQP", constraints=[cons], options={"ftol": 1e-14, "maxiter": 200})
    assert ref.success
    assert traj.cost == pytest.approx(ref.fun, rel=1e-6)
    assert np.allclose(traj.waypoint_times[1:-1], ref.x, atol=1e-4)
    assert traj.cost == pytest.approx(spline_energy(traj.waypoint_times), rel=1e-9)
    notes = traj.info.notes["timing"]
    assert notes["initial_cost"] == pytest.approx(spline_energy(TIMES), rel=1e-9)
    assert traj.cost < 0.5 * notes["initial_cost"]
    assert np.max(traj.waypoint_errors()) < 1e-12


def test_finite_difference_derivative_matches_the_closed_form():
    """The optimiser's derivative (central differences of the solved J with the number of
    intervals per segment fixed) against central differences of the exact spline energy."""
    pb = planner.Problem(planner.Euclidean(2), TIMES, W, V0, VT)
    steps = np.array([10, 24, 6])
    h = 1e-5 * 2.0
    for i in (1, 2):
        e = np.zeros(4)
        e[i] = h
        Jp = planner.direct.solve_direct(pb.with_times(TIMES + e), steps=steps, tol=1e-12).cost
        Jm = planner.direct.solve_direct(pb.with_times(TIMES - e), steps=steps, tol=1e-12).cost
        exact = (spline_energy(TIMES + e) - spline_energy(TIMES - e)) / (2 * h)
        assert (Jp - Jm) / (2 * h) == pytest.approx(exact, rel=1e-6)


def test_obstacles_and_lie_groups_lower_j():
    """The paper's SE(3) example with its spheres: optimised interior time, lower J, still
    clear and through the waypoints."""
    from paper_data import paper_se3_problem

    pb = paper_se3_problem()
    before = planner.solve(pb, dt=0.02)
    after = planner.solve(pb, dt=0.02, optimize_times=True)
    assert after.cost < before.cost
    assert np.all(after.clearance(16) > 0)
    assert after.waypoint_times[0] == pb.times[0] and after.waypoint_times[-1] == pb.times[-1]


def test_paper_se3_optimum_at_dt_0_01():
    """dt = 0.01 on the paper's SE(3) example: SLSQP probes times that squeeze the first
    two segments to min_duration (J ~ 3.8e5), where the warm-started solve runs out of
    iterations; that probe counts with its last iterate's J (an upper bound, far above)
    and the line search backs off. The optimum: J = 334.789 at (0.377, 1.019) s (J =
    682.32 at the paper's (0.74, 1.43) s)."""
    pb = planner.bundled("se3_two_spheres").problem
    best = planner.solve(pb, dt=0.01, optimize_times=True)
    assert best.cost == pytest.approx(334.78925, rel=1e-6)
    assert best.waypoint_times[1:3] == pytest.approx([0.37718, 1.01875], abs=1e-4)
    assert np.all(best.clearance(16) > 0)
    assert best.info.notes["timing"]["unconverged_probes"] >= 1  # the far probe was met


def test_bad_input():
    pb = planner.Problem(planner.Euclidean(2), [0.0, 1.0], W[:2], V0, VT)
    with pytest.raises(planner.ProblemError, match="interior waypoint"):
        planner.solve(pb, optimize_times=True)
    pb3 = planner.Problem(planner.Euclidean(2), TIMES, W, V0, VT)
    with pytest.raises(planner.ProblemError, match="min_duration"):
        optimize_waypoint_times(pb3, dt=0.05, min_duration=1.0)
