"""A robot's resampled curve pushed clear along the distance gradients
(planner/robot_push.py): the knots of the failing intervals move, the rest stay."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.discretisation import Mesh, nodal_from_points
from planner.robot_push import pushed_clear
from planner.seeding import _bad_intervals


@pytest.fixture(scope="module")
def ur5_space():
    return planner.JointSpace(planner.Robot.from_example("ur5"))


def _dipping_problem(space):
    """The UR5 on a straight joint path over 2 s, and a sphere placed so that the arm at
    the middle knot is 3 mm inside it (the depth a grazing solution dips between samples)."""
    q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
    q1 = q0 + np.array([1.2, 0.3, -0.2, 0.0, 0.0, 0.0])
    mesh = Mesh.build(np.array([0.0, 2.0]), 0.1)
    X = q0 + (mesh.knots / 2.0)[:, None] * (q1 - q0)
    model = space.model
    data = model.createData()
    mid = mesh.knots.size // 2
    pin.framesForwardKinematics(model, data, X[mid])
    frame = model.getFrameId(model.frames[-1].name)
    p = data.oMf[frame].translation
    for off in ([0.0, 0.0, 0.12], [0.0, 0.0, -0.12], [0.12, 0.0, 0.0], [0.0, 0.12, 0.0], [-0.12, 0.0, 0.0]):
        c = p + np.array(off)  # a point near the tool, clear of the arm
        rc = space.collision([planner.Sphere(c, 1e-3, 1e-3)])
        d0 = float(np.min(rc.distances(X[mid])[: rc.num_pairs - len(space.robot.self_collision_pairs)]))
        if d0 > 0.02:
            break
    r = d0 + 1e-3 + 3e-3
    pb = planner.Problem(space, [0.0, 2.0], [q0, q1], np.zeros(6), np.zeros(6),
                         obstacles=[planner.Sphere(c, r, 1e-3)])
    V, A = nodal_from_points(space, mesh.knots, X)
    V[0] = V[-1] = 0.0
    return pb, mesh, X, V, A, mid


def test_pushed_clear_moves_only_the_failing_knots(ur5_space):
    pb, mesh, X, V, A, mid = _dipping_problem(ur5_space)
    rc = ur5_space.collision(pb.obstacles)
    assert np.min(rc.distances(X[mid])) == pytest.approx(-3e-3, abs=1e-6)
    bad = _bad_intervals(pb, mesh, X, V, A, np.arange(mesh.num_intervals), 16)
    assert bad.size > 0
    out = pushed_clear(pb, mesh, X, V, A)
    assert out is not None
    Xp, Vp, Ap = out
    assert _bad_intervals(pb, mesh, Xp, Vp, Ap, np.arange(mesh.num_intervals), 16).size == 0
    moved = np.any(Xp != X, axis=1)
    assert moved[mid] and not moved[0] and not moved[-1]  # the waypoints stay
    near = np.zeros_like(moved)
    for k in bad:
        near[max(k - 6, 0):k + 8] = True  # (the rounds may widen the set a little)
    assert not np.any(moved & ~near)
    assert np.array_equal(Vp, V) and np.array_equal(Ap, A)
    assert np.min(rc.distances(Xp[mid])) > 0
    assert np.max(np.abs(Xp - X)) < 0.1  # a nudge [rad], not a new path


def test_a_straight_path_through_the_robot_itself_gets_a_sampled_start():
    """No obstacles, two self-clear Panda waypoints (benchmarks/stress_robot.py's seed 49)
    whose straight joint path passes the hand through the base link (−30 mm): the
    geodesic start is infeasible, which used to stop the solve at once ("initial guess
    touches an obstacle"); now the space's sampled seed starts it, and the answer keeps
    every self pair apart."""
    space = planner.JointSpace(planner.Robot.from_example("panda"))
    W = np.array([[-0.59369, 0.399004, 0.856139, -2.885091, 1.518354, 3.587768, 0.051033],
                  [-1.758698, 1.576932, 1.23437, -2.9218, 2.174331, 3.6025, 0.256091]])
    pb = planner.Problem(space, [0.0, 2.186435], W, np.zeros(7), np.zeros(7))
    s = np.linspace(0.0, 1.0, 101)[:, None]
    assert np.min(space.self_clearance(W[0] + s * (W[1] - W[0]))) < -0.02
    traj = planner.solve(pb, dt=0.05)
    q = traj.configurations(np.linspace(traj.t0, traj.tf, 1001))
    assert np.min(space.self_clearance(q)) > 0
    assert np.max(traj.waypoint_errors()) < 1e-9
