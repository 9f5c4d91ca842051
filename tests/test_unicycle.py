"""The unicycle (knife edge, the paper's Problem 3) on the shared core: the constraint, the
constrained transcription (compiled kernels against finite differences and their numpy twin,
the banded SQP against the dense twin), the shooting method, the certificate, guesses."""

import numpy as np
import pytest

import planner
from planner.constraint import shooting as cshoot
from planner.constraint.conditions import body_residual, residual_data
from planner.constraint.solve import relaxed_problem
from planner.constraint.transcription import evaluate
from planner.errors import ProblemError, SolverError
from paper_data import (
    build_printed_problem,
    paper_planar_body_problem,
    paper_unicycle_printed,
    paper_unicycle_problem,
    printed_problem_errors,
)
from planner.problem import Problem
from planner.unicycle import Unicycle, UnicycleTrajectory, unicycle_residual
from twins import unicycle_dense, unicycle_numpy
from twins.unicycle_problems import small_layout


@pytest.fixture(scope="module")
def paper():
    pr = paper_unicycle_problem()
    d = planner.solve(pr, method="direct", dt=0.04)
    s = planner.solve(pr, method="shooting", guess=d)
    return pr, d, s


# ---- input validation ---------------------------------------------------------------------
def test_printed_data_is_rejected_with_one_error_per_reason():
    errs = printed_problem_errors()
    msgs = [str(e) for e in errs]
    assert len(errs) == 3
    assert "v0: lateral velocity vy = 1 violates the knife-edge constraint vy = 0" in msgs[0]
    assert "vT: lateral velocity vy = 1 violates the knife-edge constraint vy = 0" in msgs[1]
    assert "waypoints[1]: inside obstacle 1" in msgs[2]
    with pytest.raises(ProblemError, match="v0: lateral velocity"):
        build_printed_problem()
    d = paper_unicycle_printed()
    assert d["v0_paper"] == (1.0, 1.0, 1.0) and d["vT"] == (1.0, 1.0, -1.0)


def test_vy_in_v0_and_vT_rejected():
    sp = Unicycle(1.0, 2.0)
    W = [np.zeros(3), np.array([1.0, 0.0, 0.0])]
    with pytest.raises(ProblemError, match=r"v0: lateral velocity vy = 0.5 violates the knife-edge"):
        Problem(sp, [0, 1], W, [1, 0.5, 0], [1, 0, 0])
    with pytest.raises(ProblemError, match=r"vT: lateral velocity vy = -2 violates the knife-edge"):
        Problem(sp, [0, 1], W, [1, 0, 0], [1, -2, 0])
    with pytest.raises(ProblemError, match="v0: expected a body velocity of shape"):
        Problem(sp, [0, 1], W, [1, 0], [1, 0, 0])
    with pytest.raises(ProblemError, match="mass"):
        Unicycle(mass=-1.0)


def test_waypoint_inside_disk_rejected():
    sp = Unicycle()
    with pytest.raises(ProblemError, match=r"waypoints\[1\]: inside obstacle 0"):
        Problem(sp, [0, 1, 2], [np.zeros(3), np.array([3.0, 0, 0]), np.array([6.0, 0, 0])], [1, 0, 0], [1, 0, 0],
                obstacles=[planner.Sphere([3.2, 0.0], 0.5, 1.0)])


def test_unknown_method_bad_guess_and_wrong_obstacle():
    pr = paper_unicycle_problem()
    with pytest.raises(ProblemError, match="valid methods: direct, shooting"):
        planner.solve(pr, method="paper")
    with pytest.raises(ProblemError, match="unknown method"):
        planner.solve(pr, method="nope")
    with pytest.raises(ProblemError, match="ForbiddenOrientation needs a space with a 3-D rotation"):
        Problem(Unicycle(), [0, 1], [np.zeros(3), np.ones(3)], [1, 0, 0], [1, 0, 0],
                obstacles=[planner.ForbiddenOrientation(np.eye(3), 1.0)])
    with pytest.raises(ProblemError, match=r"guess: expected a planner Trajectory \(SE2 or Unicycle\)"):
        planner.solve(pr, guess="x")
    with pytest.raises(ProblemError, match="guess: expected increasing times"):
        planner.solve(pr, guess=(np.arange(3.0), np.zeros((2, 3))))
    with pytest.raises(ProblemError, match="dt: 0.5 s is too coarse for segment 1"):
        planner.solve(pr, dt=0.5)
    with pytest.raises(SolverError, match="did not converge"):
        planner.solve(pr, dt=0.08, max_iter=2)


# ---- the admissible paper scenario ---------------------------------------------------------
def test_paper_direct_and_shooting(paper):
    pr, d, s = paper
    assert isinstance(d, planner.Trajectory) and isinstance(d, UnicycleTrajectory)
    assert isinstance(s, planner.Trajectory)
    for tr in (d, s):
        smp = tr.sample(1000.0)
        assert smp["t"].size == 2281
        assert np.max(np.abs(smp["v"][:, 1])) == 0.0  # the knife edge holds identically
        assert np.max(tr.waypoint_errors()) < 1e-10
        e0, e1 = tr.end_velocity_errors()
        assert e0 < 1e-12 and e1 < 1e-12
        assert np.all(tr.clearance(16) > 0)
        cert = unicycle_residual(pr, tr)
        assert cert["constraint_violation"] < 1e-8  # vy from differences of the positions
    assert np.max(np.abs(d.defects)) < 1e-12
    t = np.linspace(pr.times[0], pr.times[-1], 2001)
    assert np.max(np.abs(d.points(t) - s.points(t))) < 1e-6
    assert abs(d.cost - s.cost) < 1e-9 * s.cost
    assert d.cost == pytest.approx(2335.348334, rel=1e-9)
    assert np.max(np.abs(d.velocity(t) - s.velocity(t))) < 1e-5
    assert s.info.residual < 1e-11 * (1 + np.max(np.abs(s.multiplier(t))))
    cs = unicycle_residual(pr, s)
    assert cs["max_relative"] < 1e-6
    assert cs["lambda_gap"] < 1e-9 * (1 + np.max(np.abs(s.multiplier(t))))
    # λ of the direct solution (fitted from its derivatives) follows the shooting λ
    lam_s, lam_d = s.multiplier(t), d.multiplier(t)
    assert np.nanmax(np.abs(lam_s - lam_d)) < 1e-4 * np.ptp(lam_s)


def test_trajectory_interface(paper, tmp_path):
    pr, d, s = paper
    for tr in (d, s):
        x, v, a, w2 = tr.state(np.array([0.3, 1.0]))
        assert x.shape == (2, 3) and v.shape == (2, 3)
        u, r = v[:, 0], v[:, 2]
        assert np.allclose(w2, np.stack([a[:, 0], r * u, a[:, 2]], -1), atol=1e-12)
        assert tr(0.5).shape == (3,)
        assert np.isfinite(tr.multiplier(0.7))
        assert "J =" in tr.summary()
        assert set(tr.cost_terms) == {"acceleration", "velocity", "obstacle 0", "obstacle 1"}
        for Ti in pr.times[1:-1]:  # C²: D²x continuous across the interior waypoints
            assert np.max(np.abs(tr.covariant_acceleration(Ti - 1e-7) - tr.covariant_acceleration(Ti + 1e-7))) < 1e-3
        assert tr.save_npz(tmp_path / "t.npz").stat().st_size > 0
        assert tr.save_csv(tmp_path / "t.csv").stat().st_size > 0
    with pytest.raises(ProblemError, match="outside the trajectory's time range"):
        d(5.0)
    # clearance is that of the curve traj(t) returns
    tt = np.linspace(d.t0, d.tf, 20001)
    brute = [np.min(np.linalg.norm(d.positions(tt) - ob.center, axis=1) - ob.radius) for ob in pr.obstacles]
    assert np.allclose(d.clearance(64), brute, atol=1e-6)


def test_planar_body_side_by_side():
    pb = paper_planar_body_problem()
    assert type(pb.space) is planner.SE2
    tr = planner.solve(pb, method="direct", dt=0.02)
    assert np.all(tr.clearance() > 0)
    assert np.max(tr.waypoint_errors()) < 1e-9


# ---- guesses ---------------------------------------------------------------------------------
def test_guess_accepts_se2_unicycle_trajectories_and_arrays(paper):
    pr, d, _ = paper
    se2 = planner.solve(relaxed_problem(pr), dt=0.04)
    t = np.linspace(pr.times[0], pr.times[-1], 60)
    for g in (d, se2, (t, d.points(t))):
        tr = planner.solve(pr, dt=0.04, guess=g)
        assert tr.cost == pytest.approx(d.cost, rel=1e-9)
    with pytest.raises(ProblemError, match="guess: trajectory is on SE3"):
        other = planner.solve(planner.Problem(planner.SE3(), [0, 1], [np.eye(4), np.eye(4)], np.zeros(6),
                                              np.zeros(6)), dt=0.1)
        planner.solve(pr, dt=0.04, guess=other)


# ---- the constrained transcription ---------------------------------------------------------
@pytest.fixture(scope="module")
def small():
    return small_layout([planner.Sphere([1.0, -0.2], 0.3, 0.4), planner.Sphere([0.3, 0.6], 0.2, 0.2)])


def test_kernel_derivatives_fd(small):
    """Gradient, defect Jacobian and the Lagrangian's Hessian of the compiled kernel against
    central differences (vy ≠ 0: the relaxed curves of the continuation)."""
    pr, lay, z, mu = small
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
        Gfd, Hfd = np.zeros((3, 24)), np.zeros((24, 24))
        for a in range(24):
            ev = []
            for sgn in (1, -1):
                z2 = z.copy()
                z2[lay.idx[k]] = L[k]
                z2[lay.idx[k, a]] += sgn * h
                ev.append(evaluate(lay, z2, 1))
            Gfd[:, a] = (ev[0].defects[k] - ev[1].defects[k]) / (2 * h)
            Hfd[:, a] = ((ev[0].gradient[k] + ev[0].jacobian[k].T @ mu[k])
                         - (ev[1].gradient[k] + ev[1].jacobian[k].T @ mu[k])) / (2 * h)
        assert np.max(np.abs(Gfd - e1.jacobian[k])) < 1e-8
        assert np.max(np.abs(Hfd - e2.hessian[k])) < 1e-6 * (1 + np.max(np.abs(e2.hessian[k])))
        assert np.min(np.linalg.eigvalsh(e1.hessian[k])) > -1e-9 * np.max(np.abs(e1.hessian[k]))  # GN: PSD


def test_kernel_matches_numpy_twin(small):
    """The compiled kernel against the former numpy banded formulation (vy = 0)."""
    pr, lay, z, mu = small
    z = z.copy()
    z[lay.constrained] = 0.0
    tw = unicycle_numpy.BandedLayout(pr, lay.mesh)
    zt = np.zeros(tw.nz)
    X, V, A, Sl, Sr = lay.unpack(z)
    sl = tw.slots
    zt[sl["p"].reshape(-1)] = X.reshape(-1)
    for name, i in (("u", 0), ("r", 2)):
        zt[sl[name]], zt[sl[name + "1"]], zt[sl[name + "2"]] = V[:, i], A[:, i], Sl[:, i]
        zt[sl[name + "2r"]] = np.where(sl[name + "2r"] != sl[name + "2"], Sr[:, i], zt[sl[name + "2r"]])
    mut = mu[:, [2, 0, 1]]  # the twin's defects are (θ, x, y)
    et = unicycle_numpy._banded_evaluate(tw, zt, True, mut.reshape(-1))
    e1, e2 = evaluate(lay, z, 1, mu), evaluate(lay, z, 2, mu)
    assert e1.cost == pytest.approx(et.cost, rel=1e-13)
    assert np.allclose(e1.defects[:, [2, 0, 1]].reshape(-1), et.cons, atol=1e-14)
    # the twin's local order in ours: p_k, θ_k, u data, ω data, p_{k+1}, θ_{k+1}
    loc = [0, 1, 2, 3, 6, 9, 15, 18, 21, 5, 8, 11, 17, 20, 23, 12, 13, 14]
    fmap = -np.ones(tw.nz, int)
    fmap[tw.free] = np.arange(tw.nf)
    g = np.zeros(lay.nz)
    np.add.at(g, lay.idx.reshape(-1), e1.gradient.reshape(-1))
    zmap = lay.idx[:, loc]  # (M, 18) our z index of each twin local entry
    tmap = tw.idx
    gt = np.zeros(tw.nz)
    gt[tw.free] = et.grad
    sel = tw.free[tmap]
    assert np.allclose(g[zmap[sel]], gt[tmap[sel]], atol=1e-12 * (1 + np.max(np.abs(g))))
    Hgn, Hex = e1.hessian[:, loc][:, :, loc], e2.hessian[:, loc][:, :, loc]
    HT = et.hess_gn.toarray()
    HX = et.hess_exact.toarray()
    ours_gn = np.zeros((tw.nf, tw.nf))
    ours_ex = np.zeros((tw.nf, tw.nf))
    li = fmap[tmap]
    for k in range(lay.M):
        ok = li[k] >= 0
        ours_gn[np.ix_(li[k][ok], li[k][ok])] += Hgn[k][np.ix_(ok, ok)]
        ours_ex[np.ix_(li[k][ok], li[k][ok])] += Hex[k][np.ix_(ok, ok)]
    assert np.allclose(ours_gn, HT, atol=1e-10 * np.max(np.abs(HT)))
    assert np.allclose(ours_ex, HX, atol=1e-10 * np.max(np.abs(HX)))


def test_banded_sqp_equals_dense_twin(paper):
    """The same discrete problem by the dense formulation (velocities only, waypoints as
    constraints), started from a perturbed copy of the banded solution."""
    pr, d, _ = paper
    disc = unicycle_dense.UnicycleDiscretisation(pr, d.mesh)
    z0 = unicycle_dense.z_from_nodal(disc, d.V, d.A, d.S_left, d.S_right)
    z0 = z0 + 1e-3 * np.random.default_rng(1).normal(size=z0.size) * disc.free
    z, cost, poses, info, _ = unicycle_dense.solve_dense(pr, 0.04, z0, targets=d.points(pr.times))
    assert info.converged
    assert cost == pytest.approx(d.cost, rel=1e-9)
    assert np.max(np.abs(poses - d.X)) < 1e-7


def test_fine_mesh_ladder(paper):
    pr, d, _ = paper
    f = planner.solve(pr, dt=0.005)
    assert f.info.iterations <= 6 and len(f.info.notes["levels"]) >= 1
    assert f.cost == pytest.approx(d.cost, rel=1e-8)
    assert np.max(np.abs(f.sample(1000.0)["v"][:, 1])) == 0.0
    assert unicycle_residual(pr, f)["constraint_violation"] < 1e-8


# ---- the necessary conditions --------------------------------------------------------------
def test_constraint_geometry():
    sp = Unicycle(1.7, 0.6)
    rng = np.random.default_rng(1)
    u, z = rng.normal(size=3), rng.normal(size=3)
    Y = sp.constraint_field()
    assert np.isclose(sp.metric.inner(Y, z), z[1])  # ⟨Y, v⟩ = vy
    assert np.isclose(sp.metric.inner(sp.constraint_tensor(u), z), -sp.metric.bracket(u, z)[1])
    assert np.isclose(sp.metric.inner(sp.constraint_tensor(u), z), -sp.metric.inner(sp.constraint_tensor(z), u))
    v = np.array([0.8, 0.0, -1.1])
    assert np.allclose(sp.constraint_tensor(v), [1.1 / 1.7, 0.0, 0.8 / 0.6])  # (−ω/m, 0, u/J)
    assert sp.velocity_constraint.indices == (1,)
    assert type(sp.relaxed()) is planner.SE2


def test_multiplier_term_is_first_variation_of_constraint():
    """δ∫ λ vy dt along x → x·Exp(εη) equals ∫⟨−λ'Y − λS(v), η⟩ (finite differences in ε),
    on a curve that violates the constraint (variations leave the distribution)."""
    sp = Unicycle(1.4, 0.8)
    rng = np.random.default_rng(11)
    a, b = rng.normal(size=3), rng.normal(size=3)
    xg, wg = np.polynomial.legendre.leggauss(60)
    t = 0.5 * (xg + 1)
    w = 0.5 * wg

    def curve(t):
        return np.stack([np.cos(1.3 * t) + t, 0.5 * np.sin(2 * t) + 0.2 * t**2, 0.3 + 0.8 * t + 0.5 * t**2], -1)

    def eta(t):
        return np.sin(np.pi * t)[..., None] * (a + np.multiply.outer(t, b))

    lam = lambda t: 0.7 + 1.5 * t - t**3  # noqa: E731
    dlam = lambda t: 1.5 - 3 * t**2  # noqa: E731

    def vy(eps):
        hh = 1e-4

        def x(tt):
            return sp.compose(curve(tt), sp.exp(eps * eta(tt)))

        P = [x(t + j * hh) for j in (-2, -1, 1, 2)]
        pd = (P[0] - 8 * P[1] + 8 * P[2] - P[3]) / (12 * hh)
        th = x(t)[:, 2]
        return -np.sin(th) * pd[:, 0] + np.cos(th) * pd[:, 1]

    e = 1e-4
    dI = (np.sum(w * lam(t) * vy(e)) - np.sum(w * lam(t) * vy(-e))) / (2 * e)
    x0 = curve(t)
    hh = 1e-5
    pd = (curve(t + hh) - curve(t - hh)) / (2 * hh)
    c, s = np.cos(x0[:, 2]), np.sin(x0[:, 2])
    v = np.stack([c * pd[:, 0] + s * pd[:, 1], -s * pd[:, 0] + c * pd[:, 1], pd[:, 2]], -1)
    integrand = sp.metric.inner(-dlam(t)[:, None] * sp.constraint_field() - lam(t)[:, None] * sp.constraint_tensor(v),
                                eta(t))
    assert abs(dI - np.sum(w * integrand)) < 1e-6 * (1 + abs(dI))


def test_general_residual_matches_world_frame_twin(small):
    pr = small[0]
    rng = np.random.default_rng(2)
    n = 7
    p = rng.normal(size=(n, 2)) + np.array([3.0, 3.0])
    th = rng.normal(size=n)
    vs = [np.stack([rng.normal(size=n), np.zeros(n), rng.normal(size=n)], -1) for _ in range(4)]
    Eb = body_residual(pr, np.concatenate([p, th[:, None]], axis=1), *vs)
    Ew = unicycle_numpy.world_residual(pr, p, th, *vs)
    assert np.allclose(Eb, Ew, rtol=1e-12, atol=1e-12)


def test_shooting_rhs_satisfies_constrained_condition(small):
    """With (u''', ω''', λ') from the compiled ODE, E (world frame) = λ'Y + λS(v) exactly."""
    pr = small[0]
    sp = pr.space
    rng = np.random.default_rng(4)
    y = rng.normal(size=(5, 10))
    y[:, :2] += 3.0
    cen, r2, taus = cshoot._obstacle_arrays(pr)
    d = np.empty_like(y)
    for i in range(5):
        cshoot._rhs(y[i], sp.mass, sp.inertia_scalar, pr.sigma, cen, r2, taus, d[i])
    z = np.zeros(5)
    v = np.stack([y[:, 3], z, y[:, 6]], -1)
    v1 = np.stack([y[:, 4], z, y[:, 7]], -1)
    v2 = np.stack([y[:, 5], z, y[:, 8]], -1)
    v3 = np.stack([d[:, 5], z, d[:, 8]], -1)
    E = unicycle_numpy.world_residual(pr, y[:, :2], y[:, 2], v, v1, v2, v3)
    lam, dlam = y[:, 9], d[:, 9]
    target = dlam[:, None] * sp.constraint_field() + lam[:, None] * sp.constraint_tensor(v)
    assert np.allclose(E, target, rtol=1e-12, atol=1e-11)
    m, J = sp.mass, sp.inertia_scalar
    assert np.allclose(target, np.stack([-lam * y[:, 6] / m, dlam / m, lam * y[:, 3] / J], -1))


# ---- degenerate multiplier problems --------------------------------------------------------
def test_abnormal_extremal_at_rest_is_reported():
    sp = Unicycle(1.0, 2.0)
    pr = Problem(sp, [0, 1.0], [np.zeros(3), np.zeros(3)], [0, 0, 0], [0, 0, 0], sigma=0.5)
    d = planner.solve(pr, dt=0.1)
    assert d.cost == 0.0 and np.all(np.isnan(d.multiplier(np.linspace(0, 1, 5))))
    with pytest.raises(SolverError, match="abnormal extremal on segment 0"):
        planner.solve(pr, method="shooting", guess=d)
    assert residual_data(pr, d)["segments"][0]["degenerate"]


def test_turning_on_the_spot_has_zero_multiplier():
    """u ≡ 0 but ω ≠ 0: the x-equation still fixes λ (= 0), so shooting is well posed."""
    sp = Unicycle(1.0, 2.0)
    pr = Problem(sp, [0, 1.0], [np.zeros(3), np.array([0, 0, 1.0])], [0, 0, 0], [0, 0, 0], sigma=0.5)
    d = planner.solve(pr, dt=0.1)
    s = planner.solve(pr, method="shooting", guess=d)
    t = np.linspace(0, 1, 101)
    assert np.max(np.abs(s.velocity(t)[:, 0])) < 1e-12
    assert np.max(np.abs(s.multiplier(t))) < 1e-10
    assert abs(d.cost - s.cost) < 1e-9


def test_compiled_curve_matches_reference(paper):
    from planner.constraint.transcription import curve

    curve_reference = unicycle_numpy.curve_reference
    pr, d, _ = paper
    t = np.linspace(pr.times[0], pr.times[-1], 3001)
    a = curve(d.mesh, d.X, d.V, d.A, d.S_left, d.S_right, t, 3)
    b = curve_reference(d.mesh, d.X, d.V, d.A, d.S_left, d.S_right, t, 3)
    for x, y in zip(a, b):
        assert np.max(np.abs(x - y)) < 1e-12 * (1 + np.max(np.abs(y))) / np.min(d.mesh.h) ** 3
