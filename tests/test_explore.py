"""Several local minima: explore=True finds the better ones and says which it returned."""

import numpy as np
import pytest

import planner
from paper_data import paper_se3_problem


@pytest.fixture(scope="module")
def paper_explored():
    p = paper_se3_problem()
    return p, planner.solve(p, dt=0.02, explore=True), planner.solve(p, dt=0.02)


def test_paper_se3_long_way_is_better(paper_explored):
    _, best, default = paper_explored
    assert best.cost < default.cost * 0.97  # the +270° turn between R1 and R2 saves ~5 %
    assert best.homotopy.turns == (0, 1, 0)
    assert "long" in best.homotopy_description
    # the alternatives list the default's solution, at the same dt, with the same J
    d = [a for a in best.alternatives if a.homotopy.turns == (0, 0, 0)][0]
    assert d.trajectory is not None
    assert d.trajectory.cost == pytest.approx(default.cost, rel=1e-9)
    assert best.alternatives[0].trajectory is best
    costs = [a.cost for a in best.alternatives]
    assert costs == sorted(costs)
    # the chosen trajectory is a genuine solution
    assert np.all(best.clearance() > 0)
    assert np.max(best.waypoint_errors()) < 1e-12


def test_single_class_gives_same_answer():
    p = planner.Problem(planner.Euclidean(3), [0, 1, 2], [[0, 0, 0], [1, 2, 0], [2, 0, 1]], [1, 0, 0], [0, 0, 1], sigma=0.3)
    a = planner.solve(p, dt=0.05)
    b = planner.solve(p, dt=0.05, explore=True)
    assert b.cost == pytest.approx(a.cost, rel=1e-12)
    t = np.linspace(0, 2, 101)
    assert np.max(np.abs(a.points(t) - b.points(t))) < 1e-12
    assert len(b.alternatives) == 1


def test_se2_windings_are_explored():
    space = planner.SE2(mass=1.0, inertia=2.0)
    p = planner.Problem(space, [0, 1, 2], [[0, 0, 0], [1, 1, 3.0], [2, 0, 0.5]], [1, 0, 0], [1, 0, 0], sigma=0.2)
    best = planner.solve(p, dt=0.05, explore=True)
    turns = {a.homotopy.turns for a in best.alternatives}
    assert (0, 0) in turns and len(turns) >= 3
    default = planner.solve(p, dt=0.05)
    assert best.cost <= default.cost * (1 + 1e-9)
    # headings at the waypoints agree with the data modulo 2π
    th = best.points(p.times)[:, 2]
    assert np.allclose(np.angle(np.exp(1j * (th - p.waypoints[:, 2]))), 0, atol=1e-12)


def test_obstacle_sides_are_explored():
    """A disk right on the straight path: both detours are tried."""
    p = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1,
                        obstacles=[planner.Sphere([0, 0], 1.0, 0.5)])
    best = planner.solve(p, dt=0.05, explore=True)
    sides = {a.homotopy.sides for a in best.alternatives}
    assert ((0, -1),) in sides
    mirrored = [a for a in best.alternatives if a.homotopy.sides == ((0, -1),)][0]
    assert np.isfinite(mirrored.cost) and mirrored.cost > best.cost  # solved, on the far side
    assert best.positions(1.0)[1] > 0  # the cheaper detour is on the side the path already leans to
    assert np.all(best.clearance() > 0)
