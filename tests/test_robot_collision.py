"""World shapes (planner.shapes) and robot signed distances (planner.robot_collision) on
the Panda: distances against independent computations, finite-difference Jacobians and
potential gradients, the barrier's smoothness, penetration, validation and pickling."""

import pickle
import coal
import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.errors import ProblemError
from planner.models import example_robot_data_share
from planner.obstacles import ForbiddenOrientation, Sphere
from planner.robot_collision import RobotCollision, barrier
from planner.shapes import Box, Cylinder, coal_shape

SHARE = example_robot_data_share()  # the wheel's share folder (holds example-robot-data/)


def _load_panda():
    urdf = SHARE / "example-robot-data/robots/panda_description/urdf/panda.urdf"
    model, cmodel, _ = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(SHARE)])
    lock = [model.getJointId("panda_finger_joint1"), model.getJointId("panda_finger_joint2")]
    model, (cmodel,) = pin.buildReducedModel(model, [cmodel], lock, pin.neutral(model))
    return model, cmodel


def _world():
    R1 = pin.rpy.rpyToMatrix(0.3, 0.2, 0.1)
    R2 = pin.rpy.rpyToMatrix(1.2, 0.0, 0.4)
    return [
        Sphere([0.45, 0.1, 0.5], 0.08, 1.0),
        Box(pin.SE3(R1, np.array([0.3, -0.35, 0.4])), [0.2, 0.1, 0.3], 2.0),
        Cylinder(pin.SE3(R2, np.array([-0.3, 0.3, 0.6])), 0.06, 0.4, 0.5),
    ]


SELF_PAIRS = [(1, 7), (2, 8), (0, 8)]  # link1-link7, link2-hand, link0 (fixed)-hand


@pytest.fixture(scope="module")
def panda():
    return _load_panda()


@pytest.fixture(scope="module")
def rc(panda):
    model, cmodel = panda
    return RobotCollision(model, cmodel, _world(), self_pairs=SELF_PAIRS, influence=0.2)


def _random_q(model, rng):
    return rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)


def _clear_configurations(rc, rng, count, need_near=True):
    """Random q with every pair clear by > 5 mm and (optionally) some pair inside D."""
    out = []
    for _ in range(500):
        q = _random_q(rc.model, rng)
        d = rc.distances(q)
        if d.min() > 5e-3 and (not need_near or d.min() < 0.8 * rc.influence):
            out.append(q)
            if len(out) == count:
                return out
    raise AssertionError("no clear configurations found")  # pragma: no cover


# ---- shapes ---------------------------------------------------------------------------------


def test_box_cylinder_validation_names_field():
    with pytest.raises(ProblemError, match=r"size: expected 3 positive lengths"):
        Box(pin.SE3.Identity(), [0.1, 0.2], 1.0)
    with pytest.raises(ProblemError, match=r"size: expected 3 positive lengths"):
        Box(pin.SE3.Identity(), [0.1, -0.2, 0.3], 1.0)
    with pytest.raises(ProblemError, match=r"^size"):
        Box(pin.SE3.Identity(), [0.1, np.nan, 0.3], 1.0)
    with pytest.raises(ProblemError, match=r"tau: must be > 0"):
        Box(pin.SE3.Identity(), [0.1, 0.2, 0.3], 0.0)
    with pytest.raises(ProblemError, match=r"pose: expected a pin.SE3 or a 4x4 matrix"):
        Box(np.eye(3), [0.1, 0.2, 0.3], 1.0)
    bad = np.eye(4)
    bad[:3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ProblemError, match=r"pose rotation"):
        Box(bad, [0.1, 0.2, 0.3], 1.0)
    with pytest.raises(ProblemError, match=r"radius: must be > 0"):
        Cylinder(pin.SE3.Identity(), -0.1, 0.3, 1.0)
    with pytest.raises(ProblemError, match=r"length: must be > 0"):
        Cylinder(pin.SE3.Identity(), 0.1, 0.0, 1.0)
    with pytest.raises(ProblemError, match=r"tau"):
        Cylinder(pin.SE3.Identity(), 0.1, 0.3, -1.0)
    # a free-body space is refused, naming the obstacle
    with pytest.raises(ProblemError, match=r"obstacles\[0\]: a Box acts on a robot's collision geometry"):
        Box(pin.SE3.Identity(), [0.1, 0.2, 0.3], 1.0).check_space(planner.SE3(), "obstacles[0]")
    with pytest.raises(ProblemError, match=r"a Cylinder acts on a robot's"):
        Cylinder(np.eye(4), 0.1, 0.3, 1.0).check_space(planner.Euclidean(3), "obstacles[1]")
    with pytest.raises(ProblemError, match=r"no free-body potential"):
        Box(pin.SE3.Identity(), [0.1, 0.2, 0.3], 1.0).clearance(planner.SE3(), np.zeros((1, 4, 4)))

    class RobotLike:
        supports_world_shapes = True
        name = "robot"

    Box(pin.SE3.Identity(), [0.1, 0.2, 0.3], 1.0).check_space(RobotLike(), "obstacles[0]")


def test_shapes_pickle_and_geometry():
    M = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.4, 0.5, 0.6]))
    b = Box(M, [0.1, 0.2, 0.3], 2.0)
    c = Cylinder(M.homogeneous, 0.05, 0.4, 3.0)
    for s in (b, c):
        s2 = pickle.loads(pickle.dumps(s))
        assert type(s2) is type(s) and repr(s2) == repr(s)
        assert np.allclose(s2.pose.homogeneous, M.homogeneous) and s2.tau == s.tau
        assert isinstance(s2.pose, pin.SE3)
        g = s.geometry()
        assert g["kind"] == s.kind and np.allclose(g["placement"], M.homogeneous)
    assert np.allclose(b.geometry()["size"], [0.1, 0.2, 0.3])
    assert c.geometry()["radius"] == 0.05 and c.geometry()["length"] == 0.4
    assert b.unit == "m" and b.kind == "box" and c.kind == "cylinder"
    # coal conventions: Box takes full lengths, Cylinder (radius, full length)
    gb, Mb = coal_shape(b)
    assert np.allclose(gb.halfSide, [0.05, 0.1, 0.15]) and np.allclose(Mb.homogeneous, M.homogeneous)
    gc, _ = coal_shape(c)
    assert gc.radius == 0.05 and np.isclose(gc.halfLength, 0.2)
    gs, Ms = coal_shape(Sphere([1.0, 2.0, 3.0], 0.5, 1.0))
    assert gs.radius == 0.5 and np.allclose(Ms.translation, [1, 2, 3])
    with pytest.raises(ProblemError, match=r"3-D centre"):
        coal_shape(Sphere([1.0, 2.0], 0.5, 1.0), "obstacles[2]")
    with pytest.raises(ProblemError, match=r"obstacles\[1\]: a forbidden orientation cannot"):
        coal_shape(ForbiddenOrientation(np.eye(3), 1.0), "obstacles[1]")


# ---- barrier --------------------------------------------------------------------------------


def test_barrier_c2_convex_and_blows_up():
    D = 0.2
    # C² at D: values and two derivatives vanish from the left, are zero on the right
    for h in (1e-3, 1e-4, 1e-5):
        b, b1, b2 = barrier(np.array([D - h, D + h]), D)
        assert abs(b[0]) < 10 * h**3 / D**4 and abs(b1[0]) < 10 * h**2 / D**4
        assert abs(b2[0]) < 10 * h / D**4
        assert b[1] == b1[1] == b2[1] == 0.0
    # derivatives are the derivatives (central differences)
    d = np.linspace(0.01, 0.19, 37)
    e = 1e-6
    b, b1, b2 = barrier(d, D)
    bp, b1p, _ = barrier(d + e, D)
    bm, b1m, _ = barrier(d - e, D)
    assert np.allclose((bp - bm) / (2 * e), b1, rtol=1e-6)
    assert np.allclose((b1p - b1m) / (2 * e), b2, rtol=1e-6)
    # convex, decreasing, ~1/d at the surface, infinite at and below it
    dd = np.linspace(1e-6, D, 2001)
    b, b1, b2 = barrier(dd, D)
    assert np.all(b2 >= 0) and np.all(b1 <= 0) and np.all(b >= 0)
    assert np.isclose(barrier(np.array([1e-9]), D)[0][0] * 1e-9, 1.0, rtol=1e-6)
    assert np.all(np.isinf(barrier(np.array([0.0, -0.1]), D)[0]))


# ---- distances ------------------------------------------------------------------------------


def test_pairs_bookkeeping(rc, panda):
    model, cmodel = panda
    moving = [g for g in cmodel.geometryObjects if g.parentJoint != 0]
    assert rc.num_pairs == 3 * len(moving) + len(SELF_PAIRS)
    names = rc.pair_names()
    assert names[0] == (moving[0].name, "obstacle 0 (sphere)")
    assert names[2] == (moving[0].name, "obstacle 2 (cylinder)")
    assert names[-1] == ("panda_link0_0", "panda_hand_0")
    ob = rc.pair_obstacle()
    assert list(ob[:3]) == [0, 1, 2] and np.all(ob[-3:] == -1)
    tau = rc.pair_tau()
    assert list(tau[:3]) == [1.0, 2.0, 0.5]
    assert "16 moving geometries" in repr(rc)


def test_distances_match_coal_directly(rc, panda, rng):
    """Each pair's distance against coal.distance on the convex hull and the shape, placed
    from pinocchio's kinematics; the broad phase's bounds never exceed the distances."""
    model, cmodel = panda
    data = model.createData()
    gdata = cmodel.createData()
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-12
    names = rc.pair_names()
    world = _world()
    shapes = [coal_shape(o) for o in world]
    index = {g.name: k for k, g in enumerate(cmodel.geometryObjects)}
    for _ in range(3):
        q = _random_q(model, rng)
        d = rc.distances(q)
        pin.updateGeometryPlacements(model, data, cmodel, gdata, q)
        for p, (gname, oname) in enumerate(names):
            if p >= rc.num_world_pairs:
                continue
            k = index[gname]
            geom = rc._gmodel.geometryObjects[k].geometry  # the convex hull
            shape, M = shapes[rc.pair_obstacle()[p]]
            res = coal.DistanceResult()
            ref = coal.distance(geom, coal.Transform3s(gdata.oMg[k]), shape, coal.Transform3s(M), req, res)
            assert abs(d[p] - ref) < 1e-9, (gname, oname)
        assert np.all(rc._lower_bounds() <= d + 1e-12)
        # the hull contains the mesh: hull distances never exceed the mesh's
        k = index["panda_link4_0"]
        p = names.index(("panda_link4_0", "obstacle 1 (box)"))
        res = coal.DistanceResult()
        mesh = cmodel.geometryObjects[k].geometry
        dm = coal.distance(mesh, coal.Transform3s(gdata.oMg[k]), shapes[1][0], coal.Transform3s(shapes[1][1]), req, res)
        if dm > 0:
            assert d[p] <= dm + 1e-9


def _sphere_robot(model, joint, centre, radius):
    cm = pin.GeometryModel()
    cm.addGeometryObject(
        pin.GeometryObject(
            "ball", joint, model.getFrameId(model.names[joint]), pin.SE3(np.eye(3), np.asarray(centre)), coal.Sphere(radius)
        )
    )
    return cm


def test_analytic_sphere_box_cylinder_and_jacobian(panda, rng):
    """A ball on link 5 against a Sphere, a Box and a Cylinder: closed-form distances, and
    the Jacobian against the recipe −nᵀ J_lin(p) with pinocchio's LOCAL_WORLD_ALIGNED
    joint Jacobian shifted to the ball's centre."""
    model, _ = panda
    joint, centre, r = 5, np.array([0.0, 0.05, -0.1]), 0.07
    cm = _sphere_robot(model, joint, centre, r)
    world = _world()
    rc1 = RobotCollision(model, cm, world, influence=0.3)
    data = model.createData()
    for _ in range(4):
        q = _random_q(model, rng)
        d, Dq = rc1.distances_and_jacobians(q)
        pin.computeJointJacobians(model, data, q)
        oMi = data.oMi[joint]
        c = oMi.act(centre)
        # sphere
        s = world[0]
        ref = [np.linalg.norm(c - s.center) - s.radius - r]
        normals = [(s.center - c) / np.linalg.norm(s.center - c)]
        # box: point-to-box distance in the box frame
        b = world[1]
        x = b.pose.actInv(c)
        e = np.maximum(np.abs(x) - b.size / 2, 0.0)
        ref.append(np.linalg.norm(e) - r)
        closest = np.clip(x, -b.size / 2, b.size / 2)
        normals.append(b.pose.rotation @ (closest - x) / np.linalg.norm(closest - x))
        # cylinder: radial and axial excess
        cy = world[2]
        x = cy.pose.actInv(c)
        rad = np.hypot(x[0], x[1])
        er, ez = max(rad - cy.radius, 0.0), max(abs(x[2]) - cy.length / 2, 0.0)
        ref.append(np.hypot(er, ez) - r)
        assert np.all(np.array(ref) > 0)
        assert np.allclose(d, ref, atol=1e-9)
        # Jacobian recipe for the sphere and box pairs (normals known in closed form)
        J = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
        Jlin = J[:3] - pin.skew(c - oMi.translation) @ J[3:]  # v_p = v + ω × (p − o)
        for p in (0, 1):
            assert np.allclose(Dq[p], -normals[p] @ Jlin, atol=1e-9)


def test_normal_sign_convention(rc, rng):
    """coal's normal points from the robot geometry (o1) to the obstacle (o2) and
    d = nᵀ(p2 − p1), separated or penetrating."""
    model = rc.model
    q = _random_q(model, rng)
    pin.forwardKinematics(model, rc._data, q)
    pin.updateGeometryPlacements(model, rc._data, rc._gmodel, rc._gdata)
    pairs = np.arange(rc.num_pairs)
    d, n, p1, _ = rc._narrow(pairs, True)
    gd = rc._gdata
    p2 = np.array([gd.distanceResults[int(k)].getNearestPoint2() for k in pairs])
    assert np.allclose(np.einsum("ai,ai->a", n, p2 - p1), d, atol=1e-9)
    sep = d > 1e-3
    assert np.allclose(n[sep], (p2 - p1)[sep] / d[sep, None], atol=1e-6)


def _fd_jacobian(rc, q, eps):
    cols = []
    for k in range(rc.model.nv):
        e = np.zeros(rc.model.nv)
        e[k] = eps
        cols.append((rc.distances(pin.integrate(rc.model, q, e)) - rc.distances(pin.integrate(rc.model, q, -e))) / (2 * eps))
    return np.array(cols).T


def test_jacobian_finite_differences(rc, rng):
    """d(q ⊕ εη) = d + ε D η: central differences along each tangent axis, on random clear
    configurations. Polytope/sphere pairs are exact to ~1e-8 relative; cylinder pairs (GJK
    on a curved surface stops at its 1e-12 tolerance) to ~1e-5."""
    kinds = np.array(
        [b.split("(")[-1].rstrip(")") if b.startswith("obstacle") else "self" for _, b in rc.pair_names()]
    )
    worst = {}
    for q in _clear_configurations(rc, rng, 4, need_near=False):
        d, Dq = rc.distances_and_jacobians(q)
        assert np.allclose(d, rc.distances(q), atol=1e-12)
        Dfd = _fd_jacobian(rc, q, 1e-5)
        rel = np.abs(Dfd - Dq).max(axis=1) / np.maximum(np.abs(Dq).max(axis=1), 1e-2)
        for kind in set(kinds):
            worst[kind] = max(worst.get(kind, 0.0), rel[kinds == kind].max())
    assert worst["sphere"] < 1e-6 and worst["box"] < 1e-6 and worst["self"] < 1e-6, worst
    assert worst["cylinder"] < 1e-4, worst


def test_within_prunes_consistently(rc, rng):
    q = _clear_configurations(rc, rng, 1)[0]
    d, Dq = rc.distances_and_jacobians(q)
    dw, Dw = rc.distances_and_jacobians(q, within=rc.influence)
    kept = np.isfinite(dw)
    assert np.all(kept[d < rc.influence])  # every pair inside D is queried
    # witness points on a cylinder are converged to ~1e-6 (GJK on a curved surface) and
    # depend on coal's cached support guesses: same d, Jacobian rows equal to ~1e-6
    assert np.allclose(dw[kept], d[kept], atol=1e-11)
    assert np.allclose(Dw[kept], Dq[kept], rtol=0, atol=1e-5 * np.abs(Dq).max())
    assert np.all(Dw[~kept] == 0)


def test_potential_gradient_and_gauss_newton(rc, rng):
    D = rc.influence
    tau = rc.pair_tau()
    for q in _clear_configurations(rc, rng, 3):
        V, dV, H, d = rc.potential(q)
        dfull, Dq = rc.distances_and_jacobians(q)
        b, b1, b2 = barrier(dfull, D)
        assert V > 0 and np.isclose(V, tau @ b, rtol=1e-12)
        near = dfull < D
        assert np.allclose(d[near], dfull[near], atol=1e-11)
        ref = (tau * b1) @ Dq
        assert np.allclose(dV, ref, rtol=0, atol=1e-5 * np.abs(ref).max())  # cylinder rows: 1e-6
        ref = Dq.T @ ((tau * b2)[:, None] * Dq)
        assert np.allclose(H, ref, rtol=0, atol=1e-5 * np.abs(ref).max())
        assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > -1e-9 * max(1.0, np.abs(H).max())
        # finite differences of V
        eps = 1e-6
        fd = np.empty(rc.model.nv)
        for k in range(rc.model.nv):
            e = np.zeros(rc.model.nv)
            e[k] = eps
            fd[k] = (rc.potential(pin.integrate(rc.model, q, e), want=False)[0] - rc.potential(pin.integrate(rc.model, q, -e), want=False)[0]) / (2 * eps)
        assert np.allclose(fd, dV, rtol=1e-5, atol=1e-6 * np.abs(dV).max())
        assert rc.potential(q, want=False)[0] == pytest.approx(V, rel=1e-12)


def test_penetration_is_negative_and_infinite(panda):
    model, cmodel = panda
    q = pin.neutral(model)
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    hand = model.getJointId("panda_joint7")
    box = Box(pin.SE3(np.eye(3), data.oMi[hand].translation), [0.1, 0.1, 0.1], 1.0)
    rc1 = RobotCollision(model, cmodel, [box])
    d = rc1.distances(q)
    assert d.min() < -0.01
    V, dV, H, dp = rc1.potential(q)
    assert V == np.inf and dV is None and H is None and dp.min() < 0
    assert rc1.potential(q, want=False)[0] == np.inf
    # the Jacobian of a penetration depth is still the derivative of d (EPA normal)
    dd, Dq = rc1.distances_and_jacobians(q)
    p = int(np.argmin(dd))
    fd = _fd_jacobian(rc1, q, 1e-6)[p]
    assert np.allclose(fd, Dq[p], atol=1e-6)


def test_margin_and_far_world(panda, rng):
    model, cmodel = panda
    world = _world()
    rc0 = RobotCollision(model, cmodel, world)
    rcm = RobotCollision(model, cmodel, world, margin=0.03)
    q = _random_q(model, rng)
    assert np.allclose(rcm.distances(q), rc0.distances(q) - 0.03)
    far = RobotCollision(model, cmodel, [Box(pin.SE3(np.eye(3), np.array([5.0, 0, 0])), [1, 1, 1], 1.0)])
    V, dV, H, d = far.potential(q)
    assert V == 0 and np.all(dV == 0) and np.all(H == 0) and np.all(np.isinf(d))
    empty = RobotCollision(model, cmodel, [])
    assert empty.num_pairs == 0 and empty.potential(q)[0] == 0.0


def test_construction_errors(panda):
    model, cmodel = panda
    with pytest.raises(ProblemError, match=r"obstacles\[0\].center: a Sphere around a robot needs a 3-D centre"):
        RobotCollision(model, cmodel, [Sphere([0.0, 1.0], 0.1, 1.0)])
    with pytest.raises(ProblemError, match=r"obstacles\[0\]: a forbidden orientation"):
        RobotCollision(model, cmodel, [ForbiddenOrientation(np.eye(3), 1.0)])
    with pytest.raises(ProblemError, match=r"self_pairs\[0\]"):
        RobotCollision(model, cmodel, [], self_pairs=[(0, 99)])
    with pytest.raises(ProblemError, match=r"influence"):
        RobotCollision(model, cmodel, [], influence=0.0)
    with pytest.raises(ProblemError, match=r"margin"):
        RobotCollision(model, cmodel, [], margin=-1.0)


def test_robot_collision_pickles(rc, rng):
    q = _random_q(rc.model, rng)
    rc2 = pickle.loads(pickle.dumps(rc))
    assert rc2 is not rc and rc2.pair_names() == rc.pair_names()
    assert np.allclose(rc2.distances(q), rc.distances(q), atol=1e-12)


# ---- batched queries --------------------------------------------------------------------------


def _cluttered_world(rng, n_boxes=24, n_spheres=6):
    """Boxes and spheres (polytopes and balls: coal is exact on them, so the batched
    minima must equal the brute force to rounding) around the Panda."""
    out = []
    while len(out) < n_boxes:
        c = rng.uniform([-0.9, -0.9, 0.0], [0.9, 0.9, 1.1])
        if np.hypot(c[0], c[1]) < 0.25:
            continue  # keep the base free
        R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
        out.append(Box(pin.SE3(R, c), rng.uniform(0.04, 0.25, 3), float(rng.uniform(0.5, 2.0))))
    for _ in range(n_spheres):
        c = rng.uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.0])
        out.append(Sphere(c, float(rng.uniform(0.03, 0.1)), 1.0))
    return out


def _panda_pairs():
    return planner.Robot.from_example("panda").self_collision_pairs


def _trajectory(model, rng, n=400, knots=4, scale=0.6):
    """A smooth joint path through random waypoints near the reference posture."""
    q0 = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    W = q0 + scale * rng.uniform(-1, 1, size=(knots, model.nq)) * (model.upperPositionLimit - q0)
    s = np.linspace(0, knots - 1, n)
    i = np.minimum(s.astype(int), knots - 2)
    f = (s - i)[:, None]
    f = f * f * (3 - 2 * f)
    return W[i] + f * (W[i + 1] - W[i])


def _brute(rc, Q):
    """Every pair's exact distance at every configuration, and their minima per column."""
    D = np.array([rc.distances(q) for q in Q]).reshape(len(Q), rc.num_pairs)
    col = np.where(rc.pair_obstacle() < 0, len(rc.obstacles), rc.pair_obstacle())
    mins = np.full((len(Q), len(rc.obstacles) + 1), np.inf)
    for j in range(len(rc.obstacles) + 1):
        if np.any(col == j):
            mins[:, j] = D[:, col == j].min(axis=1)
    return D, mins


@pytest.fixture(scope="module")
def cluttered(panda):
    model, cmodel = panda
    world = _cluttered_world(np.random.default_rng(7))
    return RobotCollision(model, cmodel, world, self_pairs=_panda_pairs(), influence=0.1)


@pytest.fixture(scope="module")
def cluttered_data(cluttered):
    rng = np.random.default_rng(8)
    model = cluttered.model
    Q = np.vstack([rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(150, model.nq)),
                   _trajectory(model, rng, 250)])
    return Q, _brute(cluttered, Q)


def test_batched_kinematics_every_joint_kind():
    """The numpy forward kinematics of every joint kind it handles against Pinocchio's;
    an unhandled joint falls back to Pinocchio point by point."""
    from planner.robot_collision import _Kinematics

    rng = np.random.default_rng(0)
    m = pin.Model()
    parent = 0
    for name, joint in [
        ("ff", pin.JointModelFreeFlyer()), ("pl", pin.JointModelPlanar()), ("sph", pin.JointModelSpherical()),
        ("rub", pin.JointModelRUBY()), ("pu", pin.JointModelPrismaticUnaligned(np.array([1.0, 1.0, 0.0]) / np.sqrt(2))),
        ("tr", pin.JointModelTranslation()), ("ru", pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8]))),
        ("px", pin.JointModelPX()), ("rx", pin.JointModelRX()), ("rz", pin.JointModelRZ()),
    ]:
        M = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3)), rng.uniform(-0.3, 0.3, 3))
        parent = m.addJoint(parent, joint, M, name)
    kin = _Kinematics(m)
    assert kin.vectorised
    Q = np.array([pin.integrate(m, pin.neutral(m), rng.normal(size=m.nv)) for _ in range(40)])
    R, t = kin.placements(Q)
    R0, t0 = kin._pinocchio(Q)
    assert np.abs(R - R0).max() < 1e-12 and np.abs(t - t0).max() < 1e-12
    m2 = pin.Model()
    m2.addJoint(0, pin.JointModelSphericalZYX(), pin.SE3.Identity(), "zyx")
    kin2 = _Kinematics(m2)
    assert not kin2.vectorised
    Q2 = rng.normal(size=(5, 3))
    data = m2.createData()
    for q, Rq in zip(Q2, kin2.placements(Q2)[0][1]):
        pin.forwardKinematics(m2, data, q)
        assert np.allclose(Rq, data.oMi[1].rotation, atol=1e-14)


def test_panda_kinematics_is_vectorised(cluttered):
    assert cluttered._kin.vectorised


def test_broad_phase_bounds_are_bounds(cluttered, cluttered_data):
    """Every lower bound the batched queries use is ≤ the exact distance (sphere, centre
    direction supports, Lipschitz in q, rigid displacement, separation along another
    configuration's normal), penetrations included."""
    rc = cluttered
    Q, (D, mins) = cluttered_data
    P = len(Q)
    R, t, c = rc._frames(Q)
    p, k = np.indices((P, rc.num_pairs)).reshape(2, -1)
    d = D[p, k]
    lw, ls = rc._sphere_bounds(c)
    # coal's GJK/EPA distances carry ~1e-6 m of solver tolerance (and depend on its warm
    # starts, i.e. on what queried the same geometry before): bounds hold to that
    tol = 1e-6
    assert np.all(rc._pair_table(lw, ls)[p, k] <= d + tol)
    assert np.all(rc._tight_lb(R, t, c, p, k, np.full(len(p), np.inf)) <= d + tol)
    assert np.all(rc._tight_lb(R, t, c, p, k, np.full(len(p), -1.0)) <= d + tol)  # coarse
    assert np.all(rc._lower_bounds() <= rc.distances(Q[-1]) + tol)  # the per-point one
    # bounds carried from other configurations: queries at every 10th point
    rec = []
    for pp in range(0, P, 10):
        pin.forwardKinematics(rc.model, rc._data, Q[pp])
        pin.updateGeometryPlacements(rc.model, rc._data, rc._gmodel, rc._gdata)
        for kk in range(rc.num_pairs):
            res = pin.computeDistance(rc._gmodel, rc._gdata, kk)
            rec.append((kk, pp, res.normal.copy(), res.min_distance - rc.margin))
    hints = rc._make_hints(rec, R, t)
    hb = rc._hint_lb(Q, p, k, hints, np.full(len(p), np.inf), R, t)
    assert np.all(hb <= d + tol)
    on = (p % 10) == 0
    assert np.allclose(hb[on], d[on], atol=1e-9)  # tight where the pair was queried
    lip = rc._lip[k] @ np.ones(rc.model.nq)
    assert np.all(rc._lip_ok) and np.all(lip > 0)


def test_lipschitz_constants(panda):
    model, cmodel = panda
    rc = RobotCollision(model, cmodel, _world(), self_pairs=_panda_pairs())
    rng = np.random.default_rng(3)
    for _ in range(60):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        q2 = q + rng.normal(size=model.nq) * rng.choice([0.01, 0.1, 0.5])
        d1, d2 = rc.distances(q), rc.distances(q2)
        ok = (d1 > 0) & (d2 > 0)  # coal's EPA on cylinders is not reliable in depth
        assert np.all(np.abs(d1 - d2)[ok] <= rc._lip[ok] @ np.abs(q - q2) + 1e-12)


def _per_point(rc, Q):
    out = [rc.potential(q, want=True) for q in Q]
    V = np.array([o[0] for o in out])
    nv = rc.model.nv
    dV = np.array([o[1] if o[1] is not None else np.zeros(nv) for o in out])
    H = np.array([o[2] if o[2] is not None else np.zeros((nv, nv)) for o in out])
    return V, dV, H


def _check_potentials(rc, Q, rtol):
    out = rc.potentials(Q, want=True)
    V, dV, H = _per_point(rc, Q)
    inf = ~np.isfinite(V)
    assert np.array_equal(out["colliding"], inf) and out["feasible"] == (not inf.any())
    assert np.all(np.isinf(out["V"][inf]))
    ok = ~inf
    scale = np.maximum(1.0, np.abs(V[ok]))
    assert np.all(np.abs(out["V"][ok] - V[ok]) <= rtol * scale)
    assert np.all(np.abs(out["dV"][ok] - dV[ok]) <= rtol * np.maximum(1.0, np.abs(dV[ok]).max()))
    assert np.all(np.abs(out["H"][ok] - H[ok]) <= rtol * np.maximum(1.0, np.abs(H[ok]).max()))
    assert np.all(out["dV"][inf] == 0) and np.all(out["H"][inf] == 0)
    # the terms: per obstacle and self, from the exact distances
    D, _ = _brute(rc, Q)
    tau = rc.pair_tau()
    col = np.where(rc.pair_obstacle() < 0, len(rc.obstacles), rc.pair_obstacle())
    b = tau * barrier(np.where(D > 0, D, 1.0), rc.influence)[0]
    terms = np.stack([b[:, col == j].sum(axis=1) for j in range(len(rc.obstacles) + 1)], axis=1)
    assert np.allclose(out["terms"][ok], terms[ok], rtol=rtol, atol=0)
    assert np.allclose(out["terms"][ok].sum(axis=1), out["V"][ok], rtol=1e-13, atol=0)
    # without derivatives: the same V
    out0 = rc.potentials(Q, want=False)
    assert "dV" not in out0 and np.array_equal(out0["colliding"], out["colliding"])
    assert np.allclose(out0["V"][ok], out["V"][ok], rtol=1e-14, atol=0)
    return out


def test_potentials_match_the_per_point_potential(cluttered, cluttered_data):
    """V, the terms, dV and H of the batched potentials equal the per-point potential to
    1e-12 on random configurations (many in collision) and along a trajectory (the
    anchors' Lipschitz bounds prune the pairs there)."""
    Q, _ = cluttered_data
    out = _check_potentials(cluttered, Q, 1e-12)
    assert not out["feasible"] and out["colliding"].sum() > 10 and (~out["colliding"]).sum() > 10
    assert np.any(out["V"][~out["colliding"]] > 0)


def test_potentials_self_pairs_and_cylinders(panda, rng):
    """The Panda's own self pairs and the three kinds of shape, on collision-free
    configurations: on a cylinder GJK stops at its tolerance and its witness points
    depend on coal's call history, so V agrees to ~1e-10 and dV, H to ~1e-6 there."""
    model, cmodel = panda
    rc = RobotCollision(model, cmodel, _world(), self_pairs=_panda_pairs(), influence=0.2)
    Q = np.array(_clear_configurations(rc, rng, 40, need_near=False))
    out = rc.potentials(Q)
    V, dV, H = _per_point(rc, Q)
    assert out["feasible"] and np.all(V > 0)
    assert np.allclose(out["V"], V, rtol=1e-9, atol=0)
    assert np.allclose(out["dV"], dV, rtol=0, atol=1e-5 * np.abs(dV).max())
    assert np.allclose(out["H"], H, rtol=0, atol=1e-5 * np.abs(H).max())


def test_potentials_stop_at_collision(cluttered, cluttered_data):
    rc = cluttered
    Q, (D, mins) = cluttered_data
    first = int(np.flatnonzero(D.min(axis=1) <= 0)[0])
    out = rc.potentials(Q, want=False, stop_at_collision=True)
    assert not out["feasible"] and out["colliding"][first] and not out["colliding"][:first].any()
    full = rc.potentials(Q, want=False)
    assert np.array_equal(out["V"][:first], full["V"][:first])
    assert np.isnan(out["V"][first + 1 :]).any()


def test_clearances_branch_and_bound_equals_brute_force(cluttered, cluttered_data):
    """Per configuration and obstacle (and self), the branch and bound's minimum is the
    brute-force minimum over all the pairs, to 1e-12; the same for the minima over all
    the configurations, whose index attains them."""
    rc = cluttered
    Q, (D, mins) = cluttered_data
    assert np.abs(rc.clearances(Q) - mins).max() <= 1e-12
    best, arg = rc.min_clearances(Q)
    assert np.abs(best - mins.min(axis=0)).max() <= 1e-12
    assert np.abs(mins[arg, np.arange(len(best))] - best).max() <= 1e-12
    bw, aw = rc.min_clearances(Q, "world")
    assert np.abs(bw[:-1] - best[:-1]).max() <= 1e-12 and bw[-1] == np.inf and aw[-1] == -1
    bs, _ = rc.min_clearances(Q, "self")
    assert np.all(np.isinf(bs[:-1])) and abs(bs[-1] - best[-1]) <= 1e-12
    # along the trajectory alone (the hints from neighbouring configurations)
    T = Q[150:]
    assert np.abs(rc.clearances(T) - mins[150:]).max() <= 1e-12
    assert np.abs(rc.min_clearances(T)[0] - mins[150:].min(axis=0)).max() <= 1e-12


def test_clearances_with_cylinders_and_margin(panda, rng):
    model, cmodel = panda
    for margin in (0.0, 0.02):
        rc = RobotCollision(model, cmodel, _world(), self_pairs=_panda_pairs(), margin=margin)
        Q = np.vstack([_clear_configurations(rc, rng, 30, need_near=False), _trajectory(model, rng, 100, scale=0.3)])
        D, mins = _brute(rc, Q)
        ok = D.min(axis=1) > 0  # coal's EPA on cylinders is not reliable in depth
        tol = 1e-10  # GJK on a curved surface: d to its tolerance, history dependent
        assert np.abs(rc.clearances(Q[ok]) - mins[ok]).max() <= tol
        assert np.abs(rc.min_clearances(Q[ok])[0] - mins[ok].min(axis=0)).max() <= tol


def test_colliding_and_all_clear(cluttered, cluttered_data):
    rc = cluttered
    Q, (D, mins) = cluttered_data
    for margin in (0.0, 0.03, -0.01):
        hit = mins <= margin
        assert np.array_equal(rc.colliding(Q, margin), hit)
        assert np.array_equal(rc.colliding(Q, margin, pairs="world")[:, :-1], hit[:, :-1])
        assert not rc.colliding(Q, margin, pairs="world")[:, -1].any()
        assert np.array_equal(rc.colliding(Q, margin, pairs="self")[:, -1], hit[:, -1])
        rows = np.flatnonzero(hit.any(axis=1))
        assert rc.all_clear(Q, margin) == ((False, int(rows[0])) if rows.size else (True, -1))
        rows = np.flatnonzero(hit[:, -1])
        assert rc.all_clear(Q, margin, pairs="self") == ((False, int(rows[0])) if rows.size else (True, -1))
    clear = Q[mins.min(axis=1) > 0]
    assert rc.all_clear(clear) == (True, -1)
    least = float(mins[mins.min(axis=1) > 0].min())  # (coal's last bits depend on its warm starts)
    assert rc.all_clear(clear, margin=least + 1e-12)[0] is False
    assert rc.all_clear(clear, margin=least - 1e-12) == (True, -1)


def test_batched_edge_cases(panda, rng):
    model, cmodel = panda
    q = _random_q(model, rng)
    empty = RobotCollision(model, cmodel, [])
    out = empty.potentials(q[None])
    assert out["feasible"] and out["V"].tolist() == [0.0] and out["terms"].shape == (1, 1)
    assert out["dV"].shape == (1, 7) and out["H"].shape == (1, 7, 7)
    assert empty.clearances(np.array([q, q])).tolist() == [[np.inf], [np.inf]]
    assert empty.min_clearances(q[None]) == (np.array([np.inf]), np.array([-1]))
    assert empty.all_clear(q[None]) == (True, -1) and empty.colliding(q[None]).shape == (1, 1)
    self_only = RobotCollision(model, cmodel, [], self_pairs=_panda_pairs())
    Q = np.array([_random_q(model, rng) for _ in range(37)])  # not a multiple of the anchor step
    D, mins = _brute(self_only, Q)
    assert np.abs(self_only.clearances(Q) - mins).max() <= 1e-12
    _check_potentials(self_only, Q, 1e-12)
    world_only = RobotCollision(model, cmodel, _world()[:2])
    D, mins = _brute(world_only, Q)
    got = world_only.clearances(Q)
    assert np.all(np.isinf(got[:, -1])) and np.abs(got[:, :-1] - mins[:, :-1]).max() <= 1e-12
    _check_potentials(world_only, Q, 1e-12)
    zero = world_only.potentials(np.zeros((0, 7)))
    assert zero["V"].shape == (0,) and zero["feasible"]
    assert world_only.clearances(np.zeros((0, 7))).shape == (0, 3)
    with pytest.raises(ProblemError, match=r"Q: expected shape \(P, 7\)"):
        world_only.potentials(q)
    with pytest.raises(ProblemError, match=r"Q: expected shape"):
        world_only.clearances(np.zeros((3, 6)))
    with pytest.raises(ProblemError, match=r"pairs: expected 'all', 'world' or 'self'"):
        world_only.all_clear(Q, pairs="both")
    rc2 = pickle.loads(pickle.dumps(world_only))
    assert np.array_equal(rc2.clearances(Q), world_only.clearances(Q))
