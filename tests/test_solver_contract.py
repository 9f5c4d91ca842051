"""The solver's contract: user guesses, failures raised with diagnostics, never a
trajectory that touches an obstacle."""

import numpy as np
import pytest

import planner
from paper_data import paper_se3_problem


def test_user_guess_is_accepted_and_gives_the_same_answer():
    p = paper_se3_problem()
    coarse = planner.solve(p, dt=0.05)
    a = planner.solve(p, dt=0.02)
    b = planner.solve(p, dt=0.02, guess=coarse)
    assert b.cost == pytest.approx(a.cost, rel=1e-10)
    t = np.linspace(0, 1.87, 200)
    assert np.max(np.abs(a.positions(t) - b.positions(t))) < 1e-8


def test_bad_guess_type():
    with pytest.raises(planner.ProblemError, match="guess: expected a planner Trajectory"):
        planner.solve(paper_se3_problem(), dt=0.05, guess=np.zeros(3))


def test_non_convergence_raises_with_diagnostics():
    p = paper_se3_problem()
    with pytest.raises(planner.SolverError) as exc:
        planner.solve(p, dt=0.01, max_iter=1, tol=1e-14)
    d = exc.value.diagnostics
    assert d.method == "direct"
    assert d.iterations >= 1
    assert len(d.cost_history) >= 1 and np.isfinite(d.residual)
    assert "did not converge" in str(exc.value)


def test_guess_inside_an_obstacle_is_repaired():
    """A user guess that crosses an obstacle is pushed out before the solve."""
    p0 = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1)
    straight = planner.solve(p0, dt=0.05)
    p = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1,
                        obstacles=[planner.Sphere([0, 0], 1.0, 0.5)])
    traj = planner.solve(p, dt=0.05, guess=straight)
    assert np.all(traj.clearance(32) > 0)


def test_se2_guess_keeps_its_heading_winding():
    """A guess that winds once more than the short way is solved in its own class: the
    pinned waypoints take the guess's representative of each heading."""
    space = planner.SE2(mass=1.0, inertia=2.0)
    p = planner.Problem(space, [0, 1, 2], [[0, 0, 0], [1, 1, 3.0], [2, 0, 0.5]], [1, 0, 0], [1, 0, 0], sigma=0.2)
    wound = planner.solve(p, dt=0.05, windings=[1, 0])
    again = planner.solve(p, dt=0.05, guess=wound)
    assert again.cost == pytest.approx(wound.cost, rel=1e-9)
    assert again.points(1.0)[2] == pytest.approx(wound.points(1.0)[2], abs=1e-8)
    assert abs(again.points(1.0)[2] - planner.solve(p, dt=0.05).points(1.0)[2]) == pytest.approx(2 * np.pi, abs=1e-6)
    assert np.max(again.waypoint_errors()) < 1e-12
