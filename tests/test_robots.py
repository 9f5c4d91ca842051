"""planner.robots.Robot: loading example-robot-data robots with Pinocchio (offline)."""

import pickle

import numpy as np
import pinocchio as pin
import pytest

from planner.errors import ProblemError
from planner.robots import EXAMPLES, Robot, example_robot_data_dir

PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")


@pytest.fixture(scope="module")
def panda():
    return Robot.from_example("panda", locked_joints=PANDA_FINGERS)


@pytest.fixture(scope="module")
def pendulum_urdf():
    return example_robot_data_dir() / "double_pendulum_description/urdf/double_pendulum_simple.urdf"


def test_example_robot_data_dir():
    d = example_robot_data_dir()
    assert d.is_dir() and d.name == "robots"
    assert d.parents[0].name == "example-robot-data" and d.parents[1].name == "share"
    for spec in EXAMPLES.values():
        assert (d / spec.urdf).is_file()
        assert spec.srdf is None or (d / spec.srdf).is_file()


def test_panda_fingers_locked(panda):
    assert panda.name == "panda"
    assert panda.nq == panda.nv == 7
    assert panda.model.nq == 7
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert panda.lower.shape == panda.upper.shape == (7,)
    assert np.all(np.isfinite(panda.lower)) and np.all(np.isfinite(panda.upper))
    assert panda.bounded.all()
    assert panda.upper[3] == pytest.approx(-0.0698)
    assert panda.velocity_limit.shape == (7,) and np.all(np.isfinite(panda.velocity_limit))
    # the finger geometry is kept, carried by the last arm joint
    assert panda.collision_model.ngeoms == 17
    assert panda.visual_model.ngeoms == 11
    assert "Robot('panda', nq=7, nv=7, collision_geometries=17" in repr(panda)
    # the default locked joints of the example are the fingers
    assert Robot.from_example("panda").nq == 7


def test_panda_reference_from_srdf(panda):
    expected = [0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398]
    np.testing.assert_allclose(panda.q_reference, expected)
    np.testing.assert_array_equal(panda.reference, panda.q_reference)
    assert panda.full_reference.shape == (9,)
    assert panda.full_reference[7] == pytest.approx(0.001)  # finger from the SRDF state
    panda.check_configuration(panda.q_reference, "reference")


def test_panda_self_collision_pairs(panda):
    pairs = panda.self_collision_pairs
    assert len(pairs) > 10
    model, geoms = panda.model, panda.collision_model.geometryObjects
    assert [(p.first, p.second) for p in panda.collision_model.collisionPairs] == pairs
    for i, j in pairs:
        a, b = geoms[i].parentJoint, geoms[j].parentJoint
        assert i < j and a != b
        assert model.parents[a] != b and model.parents[b] != a
    names = {(geoms[i].name, geoms[j].name) for i, j in pairs}
    assert ("panda_link0_0", "panda_link1_0") not in names  # adjacent
    assert ("panda_link1_0", "panda_link2_0") not in names  # adjacent
    # pairs are usable with a fresh GeometryData
    data, cdata = panda.data(), panda.collision_data()
    assert data is not panda.data()
    assert len(cdata.collisionResults) == len(pairs)
    assert not pin.computeCollisions(panda.model, data, panda.collision_model, cdata,
                                     panda.q_reference, True)


def test_ur5():
    ur5 = Robot.from_example("ur5")
    assert ur5.nq == ur5.nv == 6
    assert len(ur5.joint_names) == 6 and ur5.joint_names[0] == "shoulder_pan_joint"
    assert ur5.collision_model.ngeoms > 0 and len(ur5.self_collision_pairs) > 0
    np.testing.assert_array_equal(ur5.q_reference, np.zeros(6))  # SRDF without states
    np.testing.assert_allclose(ur5.upper, [2 * np.pi, 2 * np.pi, np.pi] + [2 * np.pi] * 3)


def test_contained_geometries_have_no_self_pairs(panda):
    """A geometry inside another's hull on its body (a flange marker) is left out of the
    self pairs: the UR5's 1 cm ee_link box sits inside wrist_3_link's hull, the Panda's
    finger_1 boxes inside the hand's."""
    ur5 = Robot.from_example("ur5")
    for robot, expected in ((ur5, {"ee_link_0"}), (panda, {"panda_leftfinger_1", "panda_rightfinger_1"})):
        geoms = robot.collision_model.geometryObjects
        assert {geoms[g].name for g in robot.contained_geometries} == expected
        used = {g for p in robot.self_collision_pairs for g in p}
        assert not used & set(robot.contained_geometries)
    # the SRDF's other pairs are kept: 16 enabled pairs, minus ee_link's 5
    assert len(ur5.self_collision_pairs) == 11


@pytest.mark.parametrize("name", ["ur5", "panda", "solo12"])
def test_no_self_pair_is_always_within_the_influence(name):
    """Every enabled self pair leaves the default influence distance (0.1 m) somewhere in
    the joint box: a pair inside it everywhere is a permanent barrier force (the UR5's
    wrist_1–ee_link pair sat at 49.8–52.1 mm in every configuration, and the solves with
    self collision did not converge; solo12's base and upper-leg hulls overlapped in
    every configuration)."""
    from planner.robot_collision import RobotCollision

    robot = Robot.from_example(name)
    rc = RobotCollision(robot.model, robot.collision_model, [], self_pairs=robot.self_collision_pairs,
                        influence=0.1)
    rng = np.random.default_rng(0)
    lo = np.maximum(robot.lower, -np.pi)
    hi = np.minimum(robot.upper, np.pi)
    dmax = np.full(rc.num_pairs, -np.inf)
    for _ in range(300):
        q = pin.normalize(robot.model, rng.uniform(lo, hi))  # solo12's base quaternion
        dmax = np.maximum(dmax, rc.distances(q))
        if np.all(dmax > 0.1):
            break
    assert np.all(dmax > 0.1), [rc.pair_names()[k] for k in np.flatnonzero(dmax <= 0.1)]


def test_free_flyer_root():
    solo = Robot.from_example("solo12")
    assert (solo.nq, solo.nv) == (19, 18)
    assert solo.joint_names[0] == "root_joint" and len(solo.joint_names) == 13
    assert np.all(np.isinf(solo.lower[:7])) and np.all(solo.lower[:7] < 0)
    assert np.all(np.isinf(solo.upper[:7])) and np.all(solo.upper[:7] > 0)
    assert np.all(np.isinf(solo.velocity_limit[:6]))
    assert not solo.bounded[:7].any() and solo.bounded[7:].all()
    assert solo.q_reference[2] == pytest.approx(0.235)  # SRDF state "standing"
    q = solo.check_configuration(np.r_[0, 0, 1, 0, 0, 0, 2.0, np.zeros(12)], "q")
    np.testing.assert_allclose(q[3:7], [0, 0, 0, 1])  # quaternion normalised
    with pytest.raises(ProblemError, match=r"q: joint root_joint .*zero quaternion"):
        solo.check_configuration(np.zeros(19), "q")


def test_planar_root(pendulum_urdf):
    r = Robot.from_urdf(pendulum_urdf, root_joint="planar")
    assert (r.nq, r.nv) == (6, 5) and r.joint_names == ["root_joint", "joint1", "joint2"]
    assert r.model.joints[1].shortname() == "JointModelPlanar"
    assert np.all(np.isinf(r.lower[:4])) and np.all(np.isinf(r.upper[:4]))
    assert r.self_collision_pairs == []  # no SRDF
    q = r.check_configuration([1.0, 2.0, 0.0, 3.0, 0.1, 0.2], "q")  # unit complex normalised
    np.testing.assert_allclose(q, [1.0, 2.0, 0.0, 1.0, 0.1, 0.2])
    r2 = Robot.from_urdf(pendulum_urdf, root_joint=pin.JointModelPlanar())
    assert r2.nq == 6
    assert pickle.loads(pickle.dumps(r2)).nq == 6


def test_mobile_base_example():
    tiago = Robot.from_example("tiago_no_hand")
    assert tiago.joint_names[0] == "root_joint"
    assert tiago.model.joints[1].shortname() == "JointModelPlanar"
    assert "wheel_left_joint" not in tiago.joint_names
    assert tiago.nq == tiago.nv + 1


def test_unknown_robot_name():
    with pytest.raises(ProblemError, match=r"unknown example 'pandaa'.*panda.*solo12.*ur5"):
        Robot.from_example("pandaa")


def test_unknown_locked_joint():
    with pytest.raises(ProblemError, match=r"locked_joints: unknown joint 'x'; joints of "
                                           r"double_pendulum_simple: joint1, joint2"):
        Robot.from_example("double_pendulum_simple", locked_joints=("joint1", "x"))


def test_reference_and_locking(pendulum_urdf):
    r = Robot.from_urdf(pendulum_urdf, locked_joints=("joint1",), reference=[0.5, -0.25])
    assert r.nq == 1 and r.joint_names == ["joint2"]
    np.testing.assert_allclose(r.q_reference, [-0.25])
    with pytest.raises(ProblemError, match=r"reference: expected a configuration of the "
                                           r"unreduced model .* shape \(2,\), got shape \(1,\)"):
        Robot.from_urdf(pendulum_urdf, locked_joints=("joint1",), reference=[0.5])
    with pytest.raises(ProblemError, match=r"reference: joint joint2 = nan is not finite"):
        Robot.from_urdf(pendulum_urdf, reference=[0.5, np.nan])


def test_nonexistent_urdf(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(ProblemError, match=r"urdf: no such file .*nope\.urdf"):
        Robot.from_urdf(path)
    with pytest.raises(ProblemError, match=r"srdf: no such file .*nope\.srdf"):
        Robot.from_urdf(example_robot_data_dir() / EXAMPLES["ur5"].urdf,
                        srdf=tmp_path / "nope.srdf")


def test_malformed_urdf(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='broken'><link name='a'></robot>")
    with pytest.raises(ProblemError) as info:
        Robot.from_urdf(path)
    msg = str(info.value)
    assert str(path) in msg and "does not contain a valid URDF model" in msg
    assert "XML_ERROR" in msg  # urdfdom's own message, captured from stderr


def test_check_configuration_errors(panda):
    q = panda.q_reference.copy()
    q[3] = 0.3
    with pytest.raises(ProblemError) as info:
        panda.check_configuration(q, "waypoints[1]")
    assert str(info.value) == (
        "waypoints[1]: joint panda_joint4 = 0.3 rad above its upper limit -0.0698 rad"
    )
    q[3] = -3.2
    with pytest.raises(ProblemError, match=r"joint panda_joint4 = -3.2 rad below its lower"):
        panda.check_configuration(q, "q0")
    with pytest.raises(ProblemError, match=r"start: expected .* shape \(7,\), got shape \(9,\)"):
        panda.check_configuration(np.zeros(9), "start")
    with pytest.raises(ProblemError, match=r"goal: joint panda_joint2 = inf is not finite"):
        panda.check_configuration([0, np.inf, 0, -1, 0, 1, 0], "goal")
    with pytest.raises(ProblemError, match=r"goal: expected"):
        panda.check_configuration("abc", "goal")
    out = panda.check_configuration(panda.q_reference.tolist(), "q")
    assert isinstance(out, np.ndarray) and out.flags.writeable
    n = panda.neutral()
    assert np.all(n >= panda.lower) and np.all(n <= panda.upper)
    assert n[3] == pytest.approx(-0.0698)  # neutral 0 clipped into panda_joint4's range


def test_limits_normalised():
    # continuous joints: unit complex (cos, sin) coordinates, no limits
    r = Robot.from_example("double_pendulum_continuous")
    assert (r.nq, r.nv) == (4, 2)
    assert np.all(np.isinf(r.lower)) and not r.bounded.any()
    np.testing.assert_allclose(r.neutral(), [1, 0, 1, 0])
    # URDF limits 0/0 (exporter filler) read as unlimited, velocity 0 as inf
    d = Robot.from_example("double_pendulum_simple")
    assert np.all(np.isinf(d.lower)) and np.all(np.isinf(d.velocity_limit))


def test_pickle_round_trip(panda, pendulum_urdf):
    r = pickle.loads(pickle.dumps(panda))
    assert isinstance(r, Robot) and r is not panda
    assert (r.nq, r.nv, r.name) == (panda.nq, panda.nv, "panda")
    assert r.collision_model.ngeoms == panda.collision_model.ngeoms
    assert r.visual_model.ngeoms == panda.visual_model.ngeoms
    assert r.self_collision_pairs == panda.self_collision_pairs
    np.testing.assert_array_equal(r.q_reference, panda.q_reference)
    u = Robot.from_urdf(pendulum_urdf, locked_joints=("joint1",), root_joint="freeflyer",
                        reference=[0, 0, 1, 0, 0, 0, 1, 0.5, -0.25])
    u2 = pickle.loads(pickle.dumps(u))
    assert (u2.nq, u2.nv) == (8, 7) and u2.urdf == u.urdf
    np.testing.assert_array_equal(u2.q_reference, u.q_reference)


def test_hulls_are_built_once_per_mesh(monkeypatch):
    """The robot's checks at load (contained geometries, reference contacts) and every
    RobotCollision of it share one convex hull per mesh (qhull run once per point set);
    the shared hull equals a fresh build."""
    import coal
    import scipy.spatial

    from planner import robot_collision as rcm
    from planner.robot_collision import RobotCollision, mesh_hull

    monkeypatch.setattr(rcm, "_HULLS", {})
    monkeypatch.setattr(rcm, "_CLUSTER_CACHE", {})
    built = []
    real = scipy.spatial.ConvexHull

    def counting(points, *a, **k):
        built.append(len(points))
        return real(points, *a, **k)

    monkeypatch.setattr(scipy.spatial, "ConvexHull", counting)
    ur5 = Robot.from_example("ur5")
    geoms = ur5.collision_model.geometryObjects
    meshes = {np.asarray(go.geometry.vertices(), float).tobytes() for go in geoms
              if isinstance(go.geometry, coal.BVHModelBase)}
    rcs = [RobotCollision(ur5.model, ur5.collision_model, [], ur5.self_collision_pairs) for _ in range(2)]
    others = sum(not isinstance(go.geometry, coal.BVHModelBase) for go in geoms)
    assert 0 < len(meshes) <= len(built) <= len(meshes) + others and len(rcm._HULLS) == len(built)
    g = next(i for i, go in enumerate(geoms) if isinstance(go.geometry, coal.BVHModelBase))
    shared = rcs[1]._gmodel.geometryObjects[g].geometry
    assert np.array_equal(np.array(shared.points()), mesh_hull(geoms[g].geometry).vertices)
    n_before = len(built)
    monkeypatch.setattr(rcm, "_HULLS", {})
    fresh = mesh_hull(geoms[g].geometry)
    assert len(built) == n_before + 1 and np.array_equal(fresh.vertices, np.array(shared.points()))
    assert rcs[0]._clusters[g][0] is rcs[1]._clusters[g][0]  # the support clusters shared too
    assert ur5.contained_geometries == [7] and ur5.reference_contacts == []
