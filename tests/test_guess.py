"""A collision-free initial guess is built when the obstacle-free interpolation would
cross an obstacle; the result never touches one."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.direct import collision_free_guess, geodesic_guess, internal_waypoints
from planner.discretisation import Mesh, fine_clearance


def _straight_through_sphere():
    W = [pin.SE3(np.eye(3), np.array([-3.0, 0, 0])), pin.SE3(np.eye(3), np.array([3.0, 0, 0]))]
    v = pin.Motion(np.array([3.0, 0, 0]), np.zeros(3))
    return planner.Problem(planner.SE3(), [0, 2], W, v, v, sigma=0.1, obstacles=[planner.Sphere([0, 0, 0], 1.0, 0.5)])


def test_straight_path_through_the_centre_of_a_sphere():
    p = _straight_through_sphere()
    traj = planner.solve(p, dt=0.01)
    assert np.all(traj.clearance(32) > 0)
    assert np.linalg.norm(traj.positions(1.0)) > 1.0
    assert np.max(traj.waypoint_errors()) < 1e-12


@pytest.mark.parametrize("side", [1, -1])
def test_repair_guess_is_clear_and_takes_the_side(side):
    p = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1,
                        obstacles=[planner.Sphere([0, 0], 1.0, 0.5)])
    mesh = Mesh.build(p.times, 0.05)
    X, V, A = geodesic_guess(p, mesh, internal_waypoints(p))
    assert fine_clearance(p, mesh, X, V, A)[0] < 0
    X, V, A = collision_free_guess(p, mesh, X, V, A, sides={0: side})
    assert fine_clearance(p, mesh, X, V, A)[0] > 0
    assert np.sign(X[mesh.knots.size // 2, 1]) == side
    traj = planner.solve(p, dt=0.05, sides={0: side})
    assert np.sign(traj.positions(1.0)[1]) == side
    assert np.all(traj.clearance(32) > 0)


def test_forbidden_orientation_on_the_geodesic():
    S = planner.SO3(np.diag([1.0, 2.0, 3.0]))
    Q = pin.exp3(np.array([0, 0, 1.0]))
    p = planner.Problem(S, [0, 2], [np.eye(3), pin.exp3(np.array([0, 0, 2.0]))], np.zeros(3), np.zeros(3),
                        obstacles=[planner.ForbiddenOrientation(Q, 0.05, radius=0.2)])
    traj = planner.solve(p, dt=0.02)
    assert np.all(traj.clearance(32) > 0)
    assert traj.info.converged
