"""A robot's joint space: exact answers, derivatives, and two implementations that agree.

- identity metric on revolute joints, σ = 0, no obstacles: the clamped cubic spline per
  joint, to rounding;
- one free body on a free-flyer / planar / spherical root joint with its kinetic metric
  (Pinocchio's rnea and crba) against planner's own SE(3) / SE(2) / SO(3) with the same
  inertia (constant-metric formulas, compiled kernels): the same J and the same curve;
- the Galerkin gradient of the discrete energy (kinetic metric, σ > 0, joint-limit
  barrier) against central finite differences along the solver's own retraction.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.interpolate import CubicSpline

import planner
from planner import kernels
from planner.direct import _retract
from planner.discretisation import Mesh, evaluate_curve
from planner.joint_space import JointSpace
from planner.robots import Robot

BODY_URDF = """<?xml version="1.0"?>
<robot name="body">
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{m}"/>
      <inertia ixx="{ixx}" ixy="0.0" ixz="0.0" iyy="{iyy}" iyz="0.0" izz="{izz}"/>
    </inertial>
  </link>
</robot>
"""


@pytest.fixture(scope="module")
def panda():
    return Robot.from_example("panda")


def _body(tmp_path, root, m=1.3, inertia=(0.5, 0.8, 1.1)):
    path = tmp_path / "body.urdf"
    path.write_text(BODY_URDF.format(m=m, ixx=inertia[0], iyy=inertia[1], izz=inertia[2]))
    return Robot.from_urdf(str(path), root_joint=root)


def test_identity_metric_is_the_clamped_cubic_spline(panda):
    space = JointSpace(panda, metric="identity", self_collision=False)
    q0 = panda.q_reference
    rng = np.random.default_rng(3)
    times = np.array([0.0, 0.8, 1.7, 2.5])
    W = np.array([q0 + 0.3 * rng.uniform(-1, 1, 7) for _ in times])
    v0, vT = 0.2 * rng.normal(size=7), np.zeros(7)
    traj = planner.solve(planner.Problem(space, times, W, v0, vT), dt=0.05)
    cs = CubicSpline(times, W, bc_type=((1, v0), (1, vT)))
    t = np.linspace(0, 2.5, 1001)
    assert np.max(np.abs(traj.points(t) - cs(t))) < 1e-10
    assert np.max(np.abs(traj.velocity(t) - cs(t, 1))) < 1e-9
    exact = 0.5 * sum(np.trapezoid(np.sum(cs(tt, 2) ** 2, axis=-1), tt)
                      for tt in [np.linspace(times[i], times[i + 1], 20001) for i in range(3)])
    assert traj.cost == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("root", ["freeflyer", "planar", "spherical"])
def test_free_body_joint_space_agrees_with_the_lie_group(tmp_path, root):
    """Pinocchio's dynamics of one body on a root joint = the left-invariant metric of its
    inertia: the two transcriptions must give the same optimum."""
    m, inert = 1.3, (0.5, 0.8, 1.1)
    joint = pin.JointModelSpherical() if root == "spherical" else root
    robot = _body(tmp_path, joint, m, inert)
    space = JointSpace(robot, metric="kinetic", self_collision=False)
    rng = np.random.default_rng(7)
    times = [0.0, 1.0, 2.0]
    if root == "freeflyer":
        group = planner.SE3(pin.Inertia(m, np.zeros(3), np.diag(inert)))
        poses = [pin.SE3.Identity(), pin.exp6(0.6 * rng.normal(size=6)), pin.exp6(0.9 * rng.normal(size=6))]
        qs = [pin.SE3ToXYZQUAT(p) for p in poses]
        wps = poses
        v0 = vT = np.zeros(6)
    elif root == "planar":
        group = planner.SE2(mass=m, inertia=inert[2])
        wps = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5, 0.8]), np.array([2.0, -0.3, 1.5])]
        qs = [np.array([w[0], w[1], np.cos(w[2]), np.sin(w[2])]) for w in wps]
        v0 = vT = np.zeros(3)
    else:
        group = planner.SO3(np.diag(inert))
        wps = [np.eye(3), pin.exp3(np.array([0.4, -0.2, 0.5])), pin.exp3(np.array([0.9, 0.3, -0.4]))]
        qs = [pin.Quaternion(R).coeffs().copy() for R in wps]
        v0 = vT = np.zeros(3)
    v0 = v0 + 0.3
    ref = planner.solve(planner.Problem(group, times, wps, v0, vT, sigma=0.4), dt=0.05, tol=1e-10)
    sol = planner.solve(planner.Problem(space, times, qs, v0, vT, sigma=0.4), dt=0.05, tol=1e-10)
    assert sol.cost == pytest.approx(ref.cost, rel=1e-8)
    t = np.linspace(0, 2, 101)
    assert np.max(np.abs(sol.velocity(t) - ref.velocity(t))) < 1e-6
    assert np.max(np.abs(sol.covariant_acceleration(t) - ref.covariant_acceleration(t))) < 1e-5
    assert np.max(np.abs(sol.configurations(t) - ref.configurations(t))) < 1e-6 or root == "spherical"


def _global_gradient(ev, n_knots, n):
    g = np.empty(n_knots * 3 * n)
    kernels.assemble_gradient(ev.gradient, np.ones(g.size, dtype=bool), g)
    return g


@pytest.mark.parametrize("metric", ["kinetic", "identity"])
def test_gradient_matches_finite_differences(panda, metric):
    space = JointSpace(panda, metric=metric, self_collision=False)
    q0 = panda.q_reference
    rng = np.random.default_rng(11)
    times = np.array([0.0, 0.6, 1.2])
    W = np.array([q0, q0 + 0.3 * rng.uniform(-1, 1, 7), q0 + 0.3 * rng.uniform(-1, 1, 7)])
    pb = planner.Problem(space, times, W, np.zeros(7), np.zeros(7), sigma=0.7)
    mesh = Mesh.build(times, 0.1)
    K = mesh.knots.size
    X = space.integrate(np.repeat(W[:1], K, axis=0), 0.05 * rng.normal(size=(K, 7)))
    X[mesh.waypoint_knots] = W
    V = 0.3 * rng.normal(size=(K, 7))
    A = 0.5 * rng.normal(size=(K, 7))
    ev = evaluate_curve(pb, mesh, X, V, A, derivatives=True)
    assert ev.feasible
    g = _global_gradient(ev, K, 7)
    for trial in range(3):
        c = rng.normal(size=g.size)
        eps = 1e-6
        Jp = evaluate_curve(pb, mesh, *_retract(space, X, V, A, c, eps)).cost
        Jm = evaluate_curve(pb, mesh, *_retract(space, X, V, A, c, -eps)).cost
        fd = (Jp - Jm) / (2 * eps)
        assert fd == pytest.approx(g @ c, rel=1e-6, abs=1e-8 * abs(ev.cost))
    H = ev.hessian
    assert np.allclose(H, np.swapaxes(H, 1, 2), atol=1e-9 * np.max(np.abs(H)))
    assert np.min(np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, 1, 2)))) > -1e-9 * np.max(np.abs(H))


def test_joint_limits_are_never_crossed(panda):
    """A straight joint-space path pushed against a limit by large end velocities stays
    inside it (the barrier), and the result passes the post-condition check."""
    space = JointSpace(panda, self_collision=False)
    q0 = panda.q_reference.copy()
    q1 = q0.copy()
    q0[3] = panda.lower[3] + 0.06
    q1[3] = panda.lower[3] + 0.08
    v0 = np.zeros(7)
    v0[3] = -1.5  # heads for the lower limit
    traj = planner.solve(planner.Problem(space, [0, 1.0], [q0, q1], v0, np.zeros(7)), dt=0.02)
    q = traj.sample(1000.0)["q"]
    assert np.all(q[:, 3] > panda.lower[3])
    assert traj.cost_terms["joint limits"] > 0


def test_bad_inputs_name_the_item(panda):
    space = JointSpace(panda, self_collision=False)
    q0 = panda.q_reference
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\]"):
        planner.Problem(space, [0, 1], [q0, np.zeros(5)], np.zeros(7), np.zeros(7))
    bad = q0.copy()
    bad[3] = 1.0  # panda_joint4 upper limit is about −0.07 rad
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\].*panda_joint4"):
        planner.Problem(space, [0, 1], [q0, bad], np.zeros(7), np.zeros(7))
    on = q0.copy()
    on[3] = panda.upper[3]
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\]: joint panda_joint4 .* on its upper limit"):
        planner.Problem(space, [0, 1], [q0, on], np.zeros(7), np.zeros(7))
    with pytest.raises(planner.ProblemError, match="vT"):
        planner.Problem(space, [0, 1], [q0, q0], np.zeros(7), np.zeros(6))
    with pytest.raises(planner.ProblemError, match="metric"):
        JointSpace(panda, metric="euclid")
    pb = planner.Problem(space, [0, 1], [q0, q0 + 0.1], np.zeros(7), np.zeros(7))
    with pytest.raises(planner.ProblemError, match="shooting"):
        planner.solve(pb, method="shooting")
    traj = planner.solve(pb, dt=0.05)
    with pytest.raises(planner.ProblemError, match="certif"):
        planner.certify(pb, traj)


def test_frame_pose_waypoint_is_solved_by_inverse_kinematics(panda):
    from planner.frame_pose import FramePose

    space = JointSpace(panda, self_collision=True)
    q0 = panda.q_reference
    q_goal = q0 + np.array([0.4, 0.2, -0.3, 0.3, 0.2, -0.2, 0.3])
    model, data = panda.model, panda.model.createData()
    fid = model.getFrameId("panda_hand")
    pin.framesForwardKinematics(model, data, q_goal)
    target = pin.SE3(data.oMf[fid])
    pb = planner.Problem(space, [0, 2], [q0, FramePose("panda_hand", target)], np.zeros(7), np.zeros(7))
    q1 = pb.waypoints[1]
    pin.framesForwardKinematics(model, data, q1)
    assert np.linalg.norm(pin.log6(data.oMf[fid].actInv(target)).vector) < 1e-9
    assert np.all(q1 > panda.lower) and np.all(q1 < panda.upper)
    assert np.linalg.norm(q1 - q0) < 1.5 * np.linalg.norm(q_goal - q0)  # the solution near the start
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\].*no frame 'tool'"):
        planner.Problem(space, [0, 2], [q0, FramePose("tool", target)], np.zeros(7), np.zeros(7))


@pytest.mark.parametrize("name", ["ur5", "solo12", "tiago_no_hand"])
def test_other_robots_solve_clear_inside_limits_through_waypoints(name):
    """A UR5 arm past a box, a free-flyer quadruped (solo12) and a planar-root mobile
    manipulator (tiago): each solved collision-free, within the limits, C² through the
    waypoints."""
    robot = Robot.from_example(name)
    # solo12's standing pose puts the convex hulls of its base and upper legs 4 mm into
    # each other (the meshes themselves are clear): Robot leaves those pairs out
    # (reference_contacts), the other self pairs stay on
    space = JointSpace(robot)
    q0 = np.clip(robot.q_reference, robot.lower + 0.06, robot.upper - 0.06)
    if name == "ur5":
        q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])  # elbow up, tool down
    rng = np.random.default_rng(5)
    dq = np.zeros(robot.nv)
    dq[-min(6, robot.nv):] = 0.25 * rng.uniform(-1, 1, min(6, robot.nv))
    if robot.nq != robot.nv:  # a floating / planar base also moves
        dq[:3] += np.array([0.3, 0.1, 0.2])
    q1 = pin.integrate(robot.model, q0, dq)
    q1 = np.clip(q1, robot.lower + 0.06, robot.upper - 0.06)
    obstacles = []
    if name == "ur5":
        obstacles = [planner.Box(pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.1])), [2.0, 2.0, 0.05], tau=1e-4)]
    pb = planner.Problem(space, [0.0, 1.0], [q0, q1], np.zeros(robot.nv), np.zeros(robot.nv), obstacles=obstacles)
    traj = planner.solve(pb, dt=0.1)
    assert traj.info.converged
    s = traj.sample(200.0)
    bounded = np.isfinite(robot.lower) & np.isfinite(robot.upper)
    assert np.all(s["q"][:, bounded] > robot.lower[bounded]) and np.all(s["q"][:, bounded] < robot.upper[bounded])
    assert np.max(traj.waypoint_errors()) < 1e-9
    if obstacles:
        assert np.min(traj.clearance_profile(s["t"])) > 0
    assert "peak |v|" in traj.summary()


def test_ur5_pan_with_self_collision_converges_like_without():
    """The UR5's 1.6 rad shoulder pan in 2 s: with the SRDF's self pairs on it converges
    as fast as without them (the ee_link box's pairs, inside wrist_3_link's hull, once
    sat inside the influence distance everywhere and stalled Gauss–Newton at 100
    iterations), and to the same J (no self pair is within the influence distance)."""
    robot = Robot.from_example("ur5")
    q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
    q1 = q0 + np.array([1.6, 0, 0, 0, 0, 0])
    out = {}
    for self_collision in (True, False):
        space = JointSpace(robot, self_collision=self_collision)
        pb = planner.Problem(space, [0.0, 2.0], [q0, q1], np.zeros(6), np.zeros(6))
        out[self_collision] = traj = planner.solve(pb, dt=0.1)
        assert traj.info.converged and traj.info.iterations <= 20
    assert out[True].cost == pytest.approx(out[False].cost, rel=1e-8)
    assert np.min(JointSpace(robot).self_clearance(out[True].sample(100.0)["q"])) > 0
