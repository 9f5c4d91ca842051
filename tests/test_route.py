"""Sampled routes round spheres (planner/route.py): the start where the push-out fails
(the solves that need one: tests/test_hard_random.py, dense SE(2) scenes 69 and 188)."""

import numpy as np

import planner
from planner import route
from planner.discretisation import Mesh


def _wall_problem(velocity=None):
    """Euclidean(2) from (0, 0) over (3, 0) to (3, 2); across the first segment a wall of
    three disks 0.02 apart (narrower than twice the routes' clearance)."""
    obs = [planner.Sphere([1.5, y], 0.3, tau=0.01, velocity=velocity) for y in (-0.62, 0.0, 0.62)]
    return planner.Problem(planner.Euclidean(2), [0.0, 2.0, 3.0], [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]],
                           np.zeros(2), np.zeros(2), obstacles=obs)


def test_route_goes_round_the_wall_with_its_clearance():
    C = np.array([[1.5, y] for y in (-0.62, 0.0, 0.62)])
    R = np.full(3, 0.3)
    S = (C, C, R)  # static spheres: capsules whose ends coincide
    a, b = np.array([0.0, 0.0]), np.array([3.0, 0.0])
    P = route._route(a, b, S, 0.05, seed=0, segment=0)
    assert P is not None
    assert np.array_equal(P[0], a) and np.array_equal(P[-1], b)
    assert route._polyline_clear(P, S, 0.025)  # (at least half the clearance, densely)
    assert np.max(np.abs(P[:, 1])) > 0.92 - 0.3  # round the end of the wall, not through a gap
    Q = route._route(a, b, S, 0.05, seed=0, segment=0)
    assert np.array_equal(P, Q)  # the same seed, the same route


def test_routed_points_replace_only_the_crossing_segment():
    pb = _wall_problem()
    mesh = Mesh.build(pb.times, 0.1)
    X = np.interp(mesh.knots, pb.times, pb.waypoints[:, 0])[:, None] * [1, 0] + \
        np.interp(mesh.knots, pb.times, pb.waypoints[:, 1])[:, None] * [0, 1]
    Xr = route.routed_points(pb, mesh, X, seed=0)
    wk = mesh.waypoint_knots
    assert np.array_equal(Xr[wk], X[wk])  # the waypoints stay
    assert np.array_equal(Xr[wk[1]:], X[wk[1]:])  # the clear second segment keeps its points
    S = route._capsules(pb, 0.0, 2.0)
    assert route._polyline_clear(Xr[: wk[1] + 1], S, 0.0)
    assert not route._polyline_clear(X[: wk[1] + 1], S, 0.0)


def test_a_moving_sphere_is_routed_round_its_sweep():
    """A disk crossing the first segment's line at 0.1 m/s: the route keeps clear of the
    capsule it sweeps over the segment's 2 s (so of the disk at every time); where the sweep
    covers a waypoint there is no static route."""
    pb = _wall_problem(velocity=[0.0, 0.1])
    mesh = Mesh.build(pb.times, 0.1)
    X = np.interp(mesh.knots, pb.times, pb.waypoints[:, 0])[:, None] * [1, 0] + \
        np.interp(mesh.knots, pb.times, pb.waypoints[:, 1])[:, None] * [0, 1]
    Xr = route.routed_points(pb, mesh, X, seed=0)
    wk = mesh.waypoint_knots
    S = route._capsules(pb, 0.0, 2.0)
    assert np.allclose(S[1] - S[0], [[0.0, 0.2]] * 3)  # the sweep: 0.1 m/s over 2 s
    assert route._polyline_clear(Xr[: wk[1] + 1], S, 0.0)
    covered = planner.Problem(pb.space, pb.times, pb.waypoints, pb.v0, pb.vT,
                              obstacles=[planner.Sphere([3.0, -0.25], 0.2, tau=0.01, velocity=[0.0, 0.25])])
    assert route.routed_points(covered, mesh, X) is None  # over waypoint 1's place at t = 1 s
