"""Every bad input raises ProblemError (a ValueError) naming the offending item."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from paper_data import paper_se3_problem, rot_y


def se3_args(**over):
    args = dict(
        space=planner.SE3(),
        times=[0.0, 1.0, 2.0],
        waypoints=[pin.SE3.Identity(), pin.SE3(rot_y(0.3), np.array([0.0, 3.0, 0.0])), pin.SE3(np.eye(3), np.array([1.0, 5.0, 0.0]))],
        v0=pin.Motion.Zero(),
        vT=pin.Motion.Zero(),
        sigma=0.5,
        obstacles=[planner.Sphere([3.0, 0.0, 0.0], 1.0, 1.0)],
    )
    args.update(over)
    return args


def check(match, **over):
    with pytest.raises(planner.ProblemError, match=match) as exc:
        planner.Problem(**se3_args(**over))
    assert isinstance(exc.value, ValueError)


def test_valid_problem_builds():
    planner.Problem(**se3_args())


def test_times_not_increasing():
    check(r"times: not strictly increasing at times\[2\]", times=[0.0, 1.0, 1.0])


def test_lengths_differ():
    check(r"waypoints: got 3 waypoints for 4 times", times=[0.0, 1.0, 2.0, 3.0])


def test_nan_time():
    check(r"times: contains NaN", times=[0.0, np.nan, 2.0])


def test_nan_velocity():
    check(r"v0: contains NaN", v0=np.array([0, 0, np.nan, 0, 0, 0]))


def test_inf_in_waypoint():
    wps = se3_args()["waypoints"]
    wps[1] = np.eye(4); wps[1][0, 3] = np.inf
    check(r"waypoints\[1\]: contains NaN or inf", waypoints=wps)


def test_rotation_not_orthonormal():
    wps = se3_args()["waypoints"]
    M = np.eye(4); M[0, 0] = 1.1
    wps[2] = M
    check(r"waypoints\[2\].rotation: rotation is not orthonormal", waypoints=wps)


def test_reflection_rejected():
    with pytest.raises(planner.ProblemError, match=r"waypoints\[0\]: rotation has determinant"):
        planner.Problem(planner.SO3(), [0, 1], [np.diag([1.0, 1.0, -1.0]), np.eye(3)], np.zeros(3), np.zeros(3))


def test_waypoint_inside_obstacle():
    check(r"waypoints\[0\]: inside obstacle 0 \(sphere, clearance -0.5 m\)", obstacles=[planner.Sphere([0, 0, 0.5], 1.0, 1.0)])


def test_waypoint_on_obstacle():
    check(r"waypoints\[0\]: on obstacle 0", obstacles=[planner.Sphere([0, 0, 1.0], 1.0, 1.0)])


def test_sigma_negative():
    check(r"sigma: must be >= 0", sigma=-0.1)


def test_tau_and_radius():
    with pytest.raises(planner.ProblemError, match="tau: must be > 0"):
        planner.Sphere([0, 0, 0], 1.0, 0.0)
    with pytest.raises(planner.ProblemError, match="radius: must be > 0"):
        planner.Sphere([0, 0, 0], -1.0, 1.0)
    with pytest.raises(planner.ProblemError, match="tau: must be > 0"):
        planner.ForbiddenOrientation(np.eye(3), -2.0)


def test_sphere_dimension_mismatch():
    check(r"obstacles\[0\].center: expected 3 coordinates", obstacles=[planner.Sphere([0, 0], 1.0, 1.0)])


def test_forbidden_orientation_needs_rotation():
    with pytest.raises(planner.ProblemError, match=r"obstacles\[0\]: ForbiddenOrientation needs"):
        planner.Problem(planner.Euclidean(2), [0, 1], [[0, 0], [1, 1]], [0, 0], [0, 0], obstacles=[planner.ForbiddenOrientation(np.eye(3), 1.0)])


def test_inertia_not_spd():
    with pytest.raises(planner.ProblemError, match="inertia: inertia is not positive definite"):
        planner.SO3(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(planner.ProblemError, match="inertia: inertia is not symmetric"):
        planner.SO3(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(planner.ProblemError, match="inertia: expected a 6x6"):
        planner.SE3(np.eye(5))
    with pytest.raises(planner.ProblemError, match="mass: expected a positive number"):
        planner.SE2(mass=0.0)


def test_velocity_wrong_shape_or_type():
    check(r"v0: expected a body velocity of shape \(6,\)", v0=np.zeros(3))
    check(r"vT: got a SE3, expected an array", vT=pin.SE3.Identity())
    check(r"v0: got a string", v0="fast")


def test_waypoint_wrong_type():
    wps = se3_args()["waypoints"]
    wps[1] = np.zeros(3)
    check(r"waypoints\[1\]: expected a pin.SE3", waypoints=wps)


def test_dt_too_coarse_and_bad_method():
    p = paper_se3_problem()
    with pytest.raises(planner.ProblemError, match=r"dt: 0.3 s is too coarse for segment 2"):
        planner.solve(p, dt=0.3)
    with pytest.raises(planner.ProblemError, match="dt: expected a positive number"):
        planner.solve(p, dt=-0.01)
    with pytest.raises(planner.ProblemError, match=r"method: unknown method 'newton'; valid methods: direct"):
        planner.solve(p, method="newton")


def test_space_wrong_type():
    with pytest.raises(planner.ProblemError, match="space: expected a planner space"):
        planner.Problem("SE3", [0, 1], [np.eye(4), np.eye(4)], np.zeros(6), np.zeros(6))


def test_sample_outside_range():
    traj = planner.solve(planner.Problem(planner.Euclidean(1), [0, 1], [[0.0], [1.0]], [0.0], [0.0]), dt=0.1)
    with pytest.raises(planner.ProblemError, match="outside the trajectory's time range"):
        traj(1.5)
