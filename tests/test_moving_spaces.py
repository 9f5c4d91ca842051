"""Moving spheres on the Unicycle and on a robot's joint space, and the necessary-condition
methods (certificate, shooting, the paper's method) with time-dependent potentials.

- Unicycle: the constrained transcription's disk centres at each Gauss node's time (cost
  against an independent quadrature of the curve, derivatives against central
  differences), a crossing disk avoided at 1 kHz where the frozen-disk solution collides,
  a waypoint inside the moving disk named with the obstacle, the constrained certificate;
- JointSpace (UR5): RobotCollision's timed queries (a moving sphere at each
  configuration's time) against a RobotCollision with the sphere placed at c(t)
  configuration by configuration, the
  Galerkin gradient against central differences, a sphere crossing the tool's path avoided
  at 1 kHz where the frozen-sphere solution collides (the guess repaired against the moving
  sphere), the waypoint check at the waypoints' times;
- Rⁿ and SE(3): the certificate's residual with ∇V(x, t) small for converged solutions
  (and large if the sphere is taken as frozen), shooting agreeing with direct, the paper's
  method converging to the same curve to first order.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.constraint.transcription import GTAU, GW, curve, evaluate
from planner.direct import _clear, _retract
from planner.discretisation import Mesh, evaluate_curve
from planner.integrators import vector_field
from planner.joint_space import JointSpace
from planner.robot_collision import RobotCollision
from planner import kernels
from twins.unicycle_problems import small_layout

T1K = np.linspace(0.0, 2.0, 2001)


# ---- Unicycle -----------------------------------------------------------------------------
def _unicycle_crossing(velocity=(0.0, 2.0)):
    space = planner.Unicycle(mass=1.0, inertia=0.5)
    W = [np.zeros(3), np.array([4.0, 0.0, 0.0])]
    v0 = np.array([2.0, 0.0, 0.0])
    sph = planner.Sphere([2.0, -2.0], 0.5, tau=0.1, velocity=list(velocity))
    return space, W, v0, sph


@pytest.fixture(scope="module")
def uni_small():
    return small_layout([planner.Sphere([1.0, -0.6], 0.3, 0.4, velocity=[0.2, 0.5]),
                         planner.Sphere([0.3, 0.6], 0.2, 0.2)])


def test_unicycle_moving_disk_cost_is_the_quadrature_at_the_moving_centre(uni_small):
    """The kernel's obstacle terms equal ½ Σ h w τ / f(x(t), t) at the Gauss nodes of the
    transcription's own curve (:func:`curve`), each disk's centre c + ċ (t − T_0)."""
    pr, lay, z, _ = uni_small
    ev = evaluate(lay, z, 0)
    assert ev.feasible
    mesh = lay.mesh
    t = mesh.knots[:-1, None] + mesh.h[:, None] * GTAU[None, :]
    X, V, A, Sl, Sr = lay.unpack(z)
    x = curve(mesh, X, V, A, Sl, Sr, t, 0)[0]
    w = mesh.h[:, None] * GW[None, :]
    for j, ob in enumerate(pr.obstacles):
        ref = 0.5 * float(np.sum(w * ob.value(pr.space, x, t - pr.times[0])))
        assert ev.cost_terms[f"obstacle {j}"] == pytest.approx(ref, rel=1e-11)
    # the moving disk's term differs from the frozen one's
    still = planner.Sphere(pr.obstacles[0].center, 0.3, 0.4)
    frozen = 0.5 * float(np.sum(w * still.value(pr.space, x)))
    assert abs(ev.cost_terms["obstacle 0"] - frozen) > 1e-3 * frozen


def test_unicycle_moving_disk_kernel_derivatives_fd(uni_small):
    """Gradient and the Lagrangian's Hessian of the kernel with a moving disk against central
    differences (the centres do not depend on the unknowns: the same formulas)."""
    pr, lay, z, mu = uni_small
    e1, e2 = evaluate(lay, z, 1, mu), evaluate(lay, z, 2, mu)
    assert e1.feasible
    h = 1e-6
    g = np.zeros(lay.nz)
    np.add.at(g, lay.idx.reshape(-1), e1.gradient.reshape(-1))
    gfd = np.zeros(lay.nz)
    for i in range(lay.nz):
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        gfd[i] = (evaluate(lay, zp, 0).cost - evaluate(lay, zm, 0).cost) / (2 * h)
    assert np.max(np.abs(g - gfd)) < 1e-6 * (1 + np.max(np.abs(g)))
    L = lay.local(z)
    for k in (0, lay.M // 2, lay.M - 1):
        Hfd = np.zeros((24, 24))
        for a in range(24):
            ev = []
            for sgn in (1, -1):
                z2 = z.copy()
                z2[lay.idx[k]] = L[k]
                z2[lay.idx[k, a]] += sgn * h
                ev.append(evaluate(lay, z2, 1))
            Hfd[:, a] = ((ev[0].gradient[k] + ev[0].jacobian[k].T @ mu[k])
                         - (ev[1].gradient[k] + ev[1].jacobian[k].T @ mu[k])) / (2 * h)
        assert np.max(np.abs(Hfd - e2.hessian[k])) < 1e-6 * (1 + np.max(np.abs(e2.hessian[k])))


@pytest.fixture(scope="module")
def uni_moving():
    space, W, v0, sph = _unicycle_crossing()
    pb = planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph])
    return pb, planner.solve(pb, dt=0.01)


def test_unicycle_moving_disk_is_avoided_where_the_frozen_solution_collides(uni_moving):
    pb, traj = uni_moving
    space, sph = pb.space, pb.obstacles[0]
    assert np.min(traj.clearance_profile(T1K)) > 0
    assert np.min(traj.clearance()) > 0
    still = planner.Sphere(sph.center, sph.radius, sph.tau)  # the disk frozen at t = T_0
    frozen_pb = planner.Problem(space, pb.times, pb.waypoints, pb.v0, pb.vT, obstacles=[still])
    frozen = planner.solve(frozen_pb, dt=0.01)
    assert np.min(space.obstacle_clearances([sph], frozen.points(T1K), T1K)) < -0.4
    # the constrained certificate with V(x, t): second order in dt (the curve passes 12 mm
    # from the disk, where ∇V is steep), and far from stationary if the disk is frozen
    c = planner.certify(pb, traj)
    assert c.max_relative_residual < 0.1 and c.constraint_violation < 1e-9
    finer = planner.certify(pb, planner.solve(pb, dt=0.005))
    assert finer.max_relative_residual < 0.3 * c.max_relative_residual
    assert planner.certify(frozen_pb, traj).max_relative_residual > 0.5


def test_unicycle_waypoint_inside_the_moving_disk_is_named():
    space, W, v0, _ = _unicycle_crossing()
    sph = planner.Sphere([4.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 1.0])  # at (4, 0) at t = 2
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\]: inside obstacle 0 at t = 2"):
        planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph])
    planner.Problem(space, [0.0, 1.0], W, v0, v0, obstacles=[sph])  # there only at t = 2


def test_unicycle_shooting_with_a_moving_disk_agrees_with_direct(uni_moving):
    """The normal extremals with ∇V(p, t) (the disk's centre at each RK stage's time)."""
    pb, direct = uni_moving
    shoot = planner.solve(pb, method="shooting", guess=direct)
    assert shoot.cost == pytest.approx(direct.cost, rel=1e-9)
    assert np.max(np.abs(shoot.points(T1K) - direct.points(T1K))) < 1e-8
    assert np.min(shoot.clearance()) > 0 and np.min(shoot.clearance_profile(T1K)) > 0
    c = planner.certify(pb, shoot)
    assert c.max_relative_residual < 1e-6 and c.constraint_violation < 1e-9


# ---- JointSpace ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ur5():
    return planner.Robot.from_example("ur5")


Q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])  # elbow up, tool down
Q1 = Q0 + np.array([1.6, 0, 0, 0, 0, 0])  # the base turned: the tool sweeps an arc at z = 0.29 m


def _falling_sphere(**kw):
    """A ball falling through the tool's path, where the tool is at t = 1 s."""
    return planner.Sphere([0.36, 0.52, 0.59], 0.08, 1e-3, velocity=[0.0, 0.0, -0.3], **kw)


def test_timed_collision_is_the_static_one_at_each_time(ur5):
    """Every query of RobotCollision with a moving sphere and the configurations' times t
    equals RobotCollision's with the sphere placed at c(t) configuration by configuration
    (a box and self pairs alongside)."""
    box = planner.Box(pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.1])), [2.0, 2.0, 0.05], tau=1e-4)
    sph = _falling_sphere()
    pairs = ur5.self_collision_pairs
    tc = RobotCollision(ur5.model, ur5.collision_model, [box, sph], self_pairs=pairs)
    rng = np.random.default_rng(0)
    Q = Q0 + 0.8 * rng.uniform(-1, 1, (20, 6))
    T = rng.uniform(0.0, 2.0, 20)
    refs = [RobotCollision(ur5.model, ur5.collision_model, [box, planner.Sphere(sph.center_at(t), 0.08, 1e-3)],
                           self_pairs=pairs) for t in T]
    clr = np.array([rc.clearances(q[None])[0] for rc, q in zip(refs, Q)])
    assert np.allclose(tc.clearances(Q, t=T), clr, atol=1e-12)
    best, arg = tc.min_clearances(Q, t=T)
    assert np.allclose(best, clr.min(axis=0), atol=1e-12) and np.all(arg == clr.argmin(axis=0))
    pot = tc.potentials(Q, want=True, t=T)
    ref = [rc.potentials(q[None], want=True) for rc, q in zip(refs, Q)]
    ok = ~np.array([r["colliding"][0] for r in ref])
    assert np.all(pot["colliding"] == ~ok) and ok.sum() >= 5 and np.sum(pot["terms"][ok, 1] > 0) >= 3
    assert np.allclose(pot["terms"][ok], np.array([r["terms"][0] for r in ref])[ok], rtol=1e-10, atol=1e-14)
    dV = np.array([r["dV"][0] for r in ref])[ok]
    H = np.array([r["H"][0] for r in ref])[ok]
    assert np.allclose(pot["dV"][ok], dV, rtol=1e-7, atol=1e-9 * np.max(np.abs(dV)))
    assert np.allclose(pot["H"][ok], H, rtol=1e-6, atol=1e-8 * np.max(np.abs(H)))
    col = np.array([rc.colliding(q[None], 0.01)[0] for rc, q in zip(refs, Q)])
    assert np.all(tc.colliding(Q, 0.01, t=T) == col)
    first = int(np.flatnonzero(col.any(axis=1))[0])
    assert tc.all_clear(Q, 0.01, t=T) == (False, first)
    d = tc.distances(Q[3], T[3])
    assert np.isclose(np.min(d), min(clr[3])) and tc.num_pairs == d.size == len(tc.pair_names())
    # the same pairs as the static one's, in the same order; the moving sphere's named so
    assert [(a, b.replace("moving ", "")) for a, b in tc.pair_names()] == refs[0].pair_names()
    assert sum("moving sphere" in b for _, b in tc.pair_names()) == tc.num_world_pairs // 2
    for i in range(len(Q)):
        assert np.allclose(tc.distances(Q[i], T[i]), refs[i].distances(Q[i]), atol=1e-12)
        d1, J1 = tc.distances_and_jacobians(Q[i], within=0.2, t=T[i])
        d0, J0 = refs[i].distances_and_jacobians(Q[i], within=0.2)
        fin = np.isfinite(d0)
        assert np.array_equal(np.isfinite(d1), fin) and np.allclose(d1[fin], d0[fin], atol=1e-12)
        assert np.allclose(J1, J0, atol=1e-9)
        V1, V0 = tc.potential(Q[i], True, t=T[i]), refs[i].potential(Q[i], True)
        assert V1[0] == pytest.approx(V0[0], rel=1e-10, abs=1e-14)
        if np.isfinite(V0[0]):
            assert np.allclose(V1[1], V0[1], rtol=1e-7, atol=1e-9 * (1 + np.max(np.abs(V0[1]))))
    # without t the sphere is where it is given (t = 0)
    rc0 = RobotCollision(ur5.model, ur5.collision_model, [box, planner.Sphere(sph.center, 0.08, 1e-3)],
                         self_pairs=pairs)
    assert np.allclose(tc.clearances(Q), rc0.clearances(Q), atol=1e-12)


def test_timed_lower_bounds_are_bounds(ur5):
    """The broad phase's bounds of the moving sphere's pairs, at each configuration's time,
    are ≤ the exact distances there; none is carried from another configuration."""
    sph = _falling_sphere()
    box = planner.Box(pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.1])), [2.0, 2.0, 0.05], tau=1e-4)
    rc = RobotCollision(ur5.model, ur5.collision_model, [sph, box])
    rng = np.random.default_rng(2)
    Q = Q0 + 0.8 * rng.uniform(-1, 1, (30, 6))
    T = rng.uniform(0.0, 2.0, 30)
    D = np.array([rc.distances(q, t) for q, t in zip(Q, T)])
    R, tr, c = rc._frames(Q)
    p, k = np.indices(D.shape).reshape(2, -1)
    d = D[p, k]
    lw, ls = rc._sphere_bounds(c, T=T)
    assert np.all(rc._pair_table(lw, ls)[p, k] <= d + 1e-9)
    for cut in (np.inf, -1.0):
        assert np.all(rc._tight_lb(R, tr, c, p, k, np.full(len(p), cut), T) <= d + 1e-9)
    rec = [(kk, pp, np.array([0.0, 0.0, 1.0]), D[pp, kk]) for pp in range(0, 30, 5) for kk in range(rc.num_pairs)]
    hb = rc._hint_lb(Q, p, k, rc._make_hints(rec, R, tr), np.full(len(p), np.inf), R, tr)
    assert np.all(hb[rc._pair_moving[k]] == -np.inf)


def test_timed_distance_jacobian_fd(ur5):
    """∂d/∂q with the moving sphere at time t against central differences at that t."""
    sph = _falling_sphere()
    rc = RobotCollision(ur5.model, ur5.collision_model, [sph])
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(20):
        q = Q0 + 0.3 * rng.uniform(-1, 1, 6)
        t = float(rng.uniform(0.0, 2.0))
        d, J = rc.distances_and_jacobians(q, t=t)
        for k in np.argsort(d)[:3]:  # the nearest pairs
            eta = rng.normal(size=6)
            eps = 1e-6
            dp = rc.distances(pin.integrate(ur5.model, q, eps * eta), t)[k]
            dm = rc.distances(pin.integrate(ur5.model, q, -eps * eta), t)[k]
            assert (dp - dm) / (2 * eps) == pytest.approx(J[k] @ eta, rel=1e-5, abs=1e-8)
            checked += 1
    assert checked >= 5


def test_static_collision_ignores_t(ur5):
    """Without a moving sphere the times change nothing, to the bit (two instances with the
    same call history: coal's warm starts depend on it)."""
    box = planner.Box(pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.1])), [2.0, 2.0, 0.05], tau=1e-4)
    rc, rc2 = (RobotCollision(ur5.model, ur5.collision_model,
                              [box, planner.Sphere([0.36, 0.52, 0.3], 0.08, 1e-3)],
                              self_pairs=ur5.self_collision_pairs) for _ in range(2))
    rng = np.random.default_rng(1)
    Q = Q0 + 0.8 * rng.uniform(-1, 1, (40, 6))
    T = rng.uniform(0.0, 2.0, 40)
    assert np.array_equal(rc.clearances(Q, t=T), rc2.clearances(Q))
    a, b = rc.potentials(Q, t=T), rc2.potentials(Q)
    assert all(np.array_equal(a[key], b[key]) for key in ("V", "terms", "dV", "H", "colliding"))


def test_joint_space_gradient_with_a_moving_sphere_fd(ur5):
    space = JointSpace(ur5, self_collision=False, influence=0.3)
    sph = planner.Sphere([0.44, 0.64, 0.45], 0.08, 1e-3, velocity=[0.0, 0.0, -0.15])  # beside the tool at t = 1
    times = np.array([0.0, 2.0])
    W = np.array([Q0, Q1])
    pb = planner.Problem(space, times, W, np.zeros(6), np.zeros(6), sigma=0.3, obstacles=[sph])
    mesh = Mesh.build(times, 0.1)
    rng = np.random.default_rng(3)
    X = np.array([Q0 + s * (Q1 - Q0) for s in (mesh.knots / 2.0)]) + 0.02 * rng.normal(size=(mesh.knots.size, 6))
    X[mesh.waypoint_knots] = W
    V, A = 0.05 * rng.normal(size=X.shape), 0.05 * rng.normal(size=X.shape)
    free = pb.without_obstacles()

    def grad(problem):
        ev = evaluate_curve(problem, mesh, X, V, A, derivatives=True)
        g = np.empty(X.shape[0] * 3 * 6)
        kernels.assemble_gradient(ev.gradient, np.ones(g.size, dtype=bool), g)
        return ev, g

    ev, g = grad(pb)
    assert ev.feasible and ev.cost_terms["obstacle 0"] > 0  # the sphere acts
    g_obs = g - grad(free)[1]  # the moving sphere's part of the gradient

    def J_obs(data):
        return evaluate_curve(pb, mesh, *data).cost - evaluate_curve(free, mesh, *data).cost

    for _ in range(3):
        c = rng.normal(size=g.size)
        eps = 1e-6
        fd = (J_obs(_retract(space, X, V, A, c, eps)) - J_obs(_retract(space, X, V, A, c, -eps))) / (2 * eps)
        assert fd == pytest.approx(g_obs @ c, rel=1e-5)


@pytest.fixture(scope="module")
def ur5_moving(ur5):
    space = JointSpace(ur5, self_collision=False)
    z = np.zeros(6)
    pb = planner.Problem(space, [0.0, 2.0], [Q0, Q1], z, z, obstacles=[_falling_sphere()])
    return pb, planner.solve(pb, dt=0.1)


def test_joint_space_moving_sphere_is_avoided_where_the_frozen_solution_collides(ur5_moving):
    pb, traj = ur5_moving
    space, sph = pb.space, pb.obstacles[0]
    assert np.min(traj.clearance_profile(T1K)) > 0
    assert np.min(traj.clearance()) > 0
    still = planner.Sphere(sph.center, sph.radius, sph.tau)  # frozen at t = T_0
    frozen = planner.solve(planner.Problem(space, pb.times, pb.waypoints, pb.v0, pb.vT, obstacles=[still]), dt=0.1)
    assert np.min(space.obstacle_clearances([sph], frozen.points(T1K), T1K)) < -0.02


def test_joint_space_guess_repair_against_the_moving_sphere(ur5_moving):
    """The obstacle-free solution meets the falling sphere; the repair's timed seed is clear
    of it at the quadrature points and on the fine grid, each at its time."""
    pb, _ = ur5_moving
    mesh = Mesh.build(pb.times, 0.1)
    free = planner.solve(pb.without_obstacles(), dt=0.1)
    assert not _clear(pb, mesh, free.X, free.V, free.A)
    X, V, A = pb.space.guess_repair(pb, mesh, free.X, free.V, free.A)
    assert _clear(pb, mesh, X, V, A)
    assert np.all(X[mesh.waypoint_knots] == pb.waypoints)


def test_joint_space_waypoint_inside_the_moving_sphere_is_named(ur5):
    space = JointSpace(ur5, self_collision=False)
    z = np.zeros(6)
    at_end = planner.Sphere([-0.127, 0.622, 0.89], 0.08, 1e-3, velocity=[0.0, 0.0, -0.3])  # at the tool at t = 2
    with pytest.raises(planner.ProblemError,
                       match=r"waypoints\[1\]: in collision at t = 2 s: \w+ and obstacle 0 \(moving sphere\)"):
        planner.Problem(space, [0.0, 2.0], [Q0, Q1], z, z, obstacles=[at_end])
    planner.Problem(space, [0.0, 4.0], [Q0, Q1], z, z, obstacles=[at_end])  # gone by t = 4
    with pytest.raises(planner.ProblemError, match="is not available on"):
        planner.solve(planner.Problem(space, [0.0, 4.0], [Q0, Q1], z, z, obstacles=[at_end]), method="shooting")


# ---- certificate, shooting and the paper's method with V(x, t) ---------------------------
def _crossing(name):
    if name == "R2":
        space = planner.Euclidean(2)
        W = [np.zeros(2), np.array([4.0, 0.0])]
        sph = planner.Sphere([2.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 2.0])
        v0 = np.zeros(2)
    else:
        space = planner.SE3(pin.Inertia(1.2, np.zeros(3), np.diag([0.3, 0.4, 0.5])))
        W = [pin.SE3.Identity(), pin.SE3(np.eye(3), np.array([4.0, 0.0, 0.0]))]
        sph = planner.Sphere([2.0, -2.0, 0.3], 0.5, tau=0.1, velocity=[0.0, 2.0, 0.0])
        v0 = np.zeros(6)
    return planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph])


def test_vector_field_at_t_is_the_static_one_at_the_moving_centre():
    pb = _crossing("SE3")
    sph = pb.obstacles[0]
    rng = np.random.default_rng(1)
    x = pb.space.exp(rng.normal(size=(4, 6)))
    z = rng.normal(size=(4, 3, 6))
    t = rng.uniform(0, 2, 4)
    f = vector_field(pb, x, z, t)
    for i in range(4):
        still = pb.with_times(pb.times)
        still.obstacles = (planner.Sphere(sph.center_at(t[i]), sph.radius, sph.tau),)
        assert np.allclose(f[i], vector_field(still, x[i], z[i]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["R2", "SE3"])
def test_certificate_and_shooting_with_a_moving_sphere(name):
    pb = _crossing(name)
    direct = planner.solve(pb, dt=0.01, tol=1e-10)
    cd = planner.certify(pb, direct)
    assert np.min(cd.clearance) > 0
    assert np.max(cd.residual / cd.residual_scale) < 5e-3
    shoot = planner.solve(pb, method="shooting", dt=0.01, guess=direct)
    assert shoot.info.converged
    cs = planner.certify(pb, shoot)
    assert np.max(cs.residual / cs.residual_scale) < 1e-4
    assert shoot.cost == pytest.approx(direct.cost, rel=1e-8)
    gap = np.max(np.abs(pb.space.configuration(shoot.points(T1K)) - pb.space.configuration(direct.points(T1K))))
    assert gap < 1e-6
    assert np.min(shoot.clearance_profile(T1K)) > 0
    # taken as frozen at t = T_0 the same curve is far from stationary: the time matters
    frozen = planner.Problem(pb.space, pb.times, pb.waypoints, pb.v0, pb.vT,
                             obstacles=[planner.Sphere(pb.obstacles[0].center, 0.5, 0.1)])
    cf = planner.certify(frozen, shoot)
    assert np.max(cf.residual / cf.residual_scale) > 0.1


def test_paper_method_with_a_moving_sphere():
    pb = _crossing("R2")
    direct = planner.solve(pb, dt=0.01)
    paper = planner.solve(pb, method="paper", dt=0.01)
    assert paper.info.converged
    gap = np.max(np.abs(paper.points(T1K) - direct.points(T1K)))
    assert gap < 0.03  # first order (symplectic Euler): 0.015 at dt = 0.01
    assert np.min(paper.clearance_profile(T1K)) > 0


def test_robot_animation_moves_the_sphere(ur5_moving):
    from planner.viz.robot import animate_robot

    _, traj = ur5_moving
    scene = animate_robot(traj, fps=20)
    ts, Ts, _ = scene._clips["/meshcat/obstacles/0"]
    robot_clip = next(k for k in scene._clips if k.startswith("/meshcat/robot"))
    np.testing.assert_array_equal(ts, scene._clips[robot_clip][0])  # one timeline
    np.testing.assert_allclose(Ts[:, :3, 3], traj.problem.obstacles[0].center_at(ts), atol=1e-12)
    assert any(c.get("path") == "/meshcat/obstacles/0_track" for c in scene.commands())


def test_unicycle_optimized_times_with_a_moving_disk():
    """optimize_times on the Unicycle (its inner solves start from retimed plain
    Trajectories of the constrained space, resampled through the transcription's curve)."""
    space, _, v0, sph = _unicycle_crossing()
    W = [np.zeros(3), np.array([2.0, 0.6, 0.0]), np.array([4.0, 0.0, 0.0])]
    pb = planner.Problem(space, [0.0, 1.0, 2.0], W, v0, v0, obstacles=[sph])
    fixed = planner.solve(pb, dt=0.02)
    timed = planner.solve(pb, dt=0.02, optimize_times=True)
    assert timed.cost < 0.8 * fixed.cost  # 31.3 -> 20.3
    assert 0.5 < timed.waypoint_times[1] < 0.99
    assert np.min(timed.clearance_profile(T1K)) > 0
    assert np.max(timed.waypoint_errors()) < 1e-9


def test_joint_space_explore_with_a_moving_sphere(ur5):
    """explore=True on a robot: the OMPL seeds are planned against the sphere at T_0, each
    seed's solve repairs its start against the moving sphere; at least one OMPL seed is
    solved (not only the default start), every solved alternative is clear of the moving
    centre at 1 kHz, and the kept one is the lowest."""
    space = JointSpace(ur5, self_collision=False)
    z = np.zeros(6)
    pb = planner.Problem(space, [0.0, 2.0], [Q0, Q1], z, z, obstacles=[_falling_sphere()])
    best = planner.solve(pb, dt=0.1, explore=True, seed=1)
    assert best.info.notes["explored_seeds"] >= 1
    solved = [a for a in best.alternatives if a.trajectory is not None]
    assert any(a.description.startswith("OMPL seed") for a in solved)
    for a in solved:
        assert np.min(a.trajectory.clearance_profile(T1K)) > 0, a.description
    assert best.cost == min(a.cost for a in solved)


def test_frame_pose_waypoint_is_solved_where_the_sphere_is_at_its_time(ur5):
    """A FramePose waypoint at t = 2 s whose pose the falling sphere occupies at T_0 (the
    tool would be inside it) but has left by then: the inverse kinematics checks the
    sphere where it is at the waypoint's time, so the waypoint is accepted; the same
    sphere held still is refused by name."""
    space = JointSpace(ur5, self_collision=False)
    frame = "tool0"
    model, data = ur5.model, ur5.model.createData()
    pin.framesForwardKinematics(model, data, Q1)
    pose = data.oMf[model.getFrameId(frame)].copy()
    c0 = pose.translation.copy()
    z = np.zeros(6)
    moving = planner.Sphere(c0, 0.08, 1e-3, velocity=[0.0, 0.0, -0.3])  # 0.6 m lower at t = 2
    pb = planner.Problem(space, [0.0, 2.0], [Q0, planner.FramePose(frame, pose)], z, z, obstacles=[moving])
    pin.framesForwardKinematics(model, data, pb.waypoints[-1])
    assert np.linalg.norm(data.oMf[model.getFrameId(frame)].translation - c0) < 1e-6
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\]"):
        planner.Problem(space, [0.0, 2.0], [Q0, planner.FramePose(frame, pose)], z, z,
                        obstacles=[planner.Sphere(c0, 0.08, 1e-3)])
