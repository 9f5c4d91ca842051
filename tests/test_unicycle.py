"""The unicycle (knife edge, the paper's Problem 3): constraint, solvers, certificate."""

import numpy as np
import pytest

import planner
from planner.errors import ProblemError, SolverError
from planner.examples_unicycle import (
    build_printed_problem,
    paper_planar_body_problem,
    paper_unicycle_printed,
    paper_unicycle_problem,
    printed_problem_errors,
)
from planner.problem import Problem
from planner.unicycle import (
    DirectUnicycleTrajectory,
    Unicycle,
    UnicycleDiscretisation,
    body_residual,
    solve_unicycle_direct,
    unicycle_residual,
    unicycle_targets,
    world_residual,
)
from planner.unicycle.direct_dense import _evaluate
from planner.unicycle.guess import _planar_guess
from planner.unicycle.shooting import flow, rhs, solve_unicycle_shooting
from planner.discretisation import Mesh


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


def test_unknown_method_and_wrong_obstacle():
    pr = paper_unicycle_problem()
    with pytest.raises(ProblemError, match="valid methods: direct, shooting"):
        planner.solve(pr, method="paper")
    with pytest.raises(ProblemError, match="unknown method"):
        planner.solve(pr, method="nope")
    with pytest.raises(ProblemError, match="ForbiddenOrientation needs a space with a 3-D rotation"):
        Problem(Unicycle(), [0, 1], [np.zeros(3), np.ones(3)], [1, 0, 0], [1, 0, 0],
                obstacles=[planner.ForbiddenOrientation(np.eye(3), 1.0)])
    with pytest.raises(ProblemError, match="guess: expected a UnicycleTrajectory"):
        solve_unicycle_direct(pr, guess="x")


# ---- the admissible paper scenario ---------------------------------------------------------
def test_paper_direct_and_shooting(paper):
    pr, d, s = paper
    assert isinstance(d, DirectUnicycleTrajectory)
    for tr in (d, s):
        smp = tr.sample(1000.0)
        assert smp["t"].size == 2281
        assert np.max(np.abs(smp["v"][:, 1])) < 1e-12  # knife edge at 1 kHz (identically 0)
        assert np.max(tr.waypoint_errors()) < 1e-10
        e0, e1 = tr.end_velocity_errors()
        assert e0 < 1e-12 and e1 < 1e-12
        assert np.all(tr.clearance() > 0)
        cert = unicycle_residual(pr, tr)
        # vy from finite differences of the positions (independent of the returned v)
        assert cert["constraint_violation"] < 1e-8
    # direct vs shooting
    t = np.linspace(pr.times[0], pr.times[-1], 2001)
    assert np.max(np.abs(d(t) - s(t))) < 1e-6
    assert abs(d.cost - s.cost) < 1e-9 * s.cost
    assert np.max(np.abs(d.velocity(t) - s.velocity(t))) < 1e-5
    # shooting: machine-level defects and a small certificate residual
    assert s.info.residual < 1e-12 * (1 + np.max(np.abs(s.multiplier(t))))
    cs = unicycle_residual(pr, s)
    assert cs["max_relative"] < 1e-6
    assert cs["lambda_gap"] < 1e-9 * (1 + np.max(np.abs(s.multiplier(t))))
    # λ of the direct solution (fit from its derivatives) follows the shooting λ
    lam_s, lam_d = s.multiplier(t), d.multiplier(t)
    assert np.nanmax(np.abs(lam_s - lam_d)) < 1e-4 * np.ptp(lam_s)


def test_trajectory_interface(paper):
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
        # C²: D²x continuous across the interior waypoints
        for Ti in pr.times[1:-1]:
            wl = tr.covariant_acceleration(Ti - 1e-7)
            wr = tr.covariant_acceleration(Ti + 1e-7)
            assert np.max(np.abs(wl - wr)) < 1e-3
    with pytest.raises(ProblemError, match="outside the trajectory's time range"):
        d(5.0)


def test_planar_body_side_by_side():
    pb = paper_planar_body_problem()
    assert type(pb.space) is planner.SE2
    tr = planner.solve(pb, method="direct", dt=0.02)
    assert np.all(tr.clearance() > 0)
    assert np.max(tr.waypoint_errors()) < 1e-9


# ---- finite-difference checks --------------------------------------------------------------
@pytest.fixture(scope="module")
def small():
    sp = Unicycle(1.3, 0.7)
    pr = Problem(sp, [0.0, 0.6, 1.2], [np.array([0.0, 0.0, 0.2]), np.array([1.0, 0.3, 0.5]), np.array([2.0, 1.0, 0.9])],
                 [1.5, 0, 0.3], [1.2, 0, -0.4], sigma=0.7, obstacles=[planner.Sphere([1.0, -0.8], 0.5, 0.4)])
    mesh = Mesh.build(pr.times, 0.2)
    disc = UnicycleDiscretisation(pr, mesh)
    targets = unicycle_targets(pr)
    z = _planar_guess(pr, disc, targets) + 0.01 * np.random.default_rng(3).normal(size=disc.nz) * disc.free
    return pr, disc, targets, z


def test_direct_gradient_and_constraint_jacobian_fd(small):
    pr, disc, targets, z = small
    ev = _evaluate(disc, z, targets, derivatives=True)
    fr = np.nonzero(disc.free)[0]
    h = 1e-6
    gfd = np.zeros(fr.size)
    jfd = np.zeros(ev.jac.shape)
    for i, k in enumerate(fr):
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        ep, em = _evaluate(disc, zp, targets), _evaluate(disc, zm, targets)
        gfd[i] = (ep.cost - em.cost) / (2 * h)
        jfd[:, i] = (ep.cons - em.cons) / (2 * h)
    assert np.max(np.abs(gfd - ev.grad)) < 1e-6 * (1 + np.max(np.abs(ev.grad)))
    assert np.max(np.abs(jfd - ev.jac)) < 1e-7 * (1 + np.max(np.abs(ev.jac)))


def test_direct_lagrangian_hessian_fd(small):
    pr, disc, targets, z = small
    mu = np.random.default_rng(5).normal(size=3 * 2)
    ev = _evaluate(disc, z, targets, derivatives=True, mu=mu)
    fr = np.nonzero(disc.free)[0]
    h = 1e-5
    Hfd = np.zeros_like(ev.hess_exact)
    for i, k in enumerate(fr):
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        ep = _evaluate(disc, zp, targets, derivatives=True)
        em = _evaluate(disc, zm, targets, derivatives=True)
        Hfd[:, i] = (ep.grad + ep.jac.T @ mu - em.grad - em.jac.T @ mu) / (2 * h)
    assert np.max(np.abs(Hfd - ev.hess_exact)) < 1e-5 * (1 + np.max(np.abs(ev.hess_exact)))
    Hgn = ev.gn()
    assert np.allclose(np.diag(Hgn), ev.hess_diag)
    assert np.min(np.linalg.eigvalsh(Hgn)) > -1e-9 * np.max(np.abs(Hgn))  # Gauss–Newton: PSD


def test_shooting_flow_jacobian_complex_step_vs_fd(small):
    pr = small[0]
    rng = np.random.default_rng(7)
    y0 = np.array([0.2, 0.1, 0.3, 1.2, 0.4, -0.3, 0.5, 0.2, -0.1, 0.8]) + 0.05 * rng.normal(size=10)
    dur = np.array([0.1])
    eps = 1e-30
    yc = y0[None, None, :] + 1j * eps * np.eye(10)[None]
    Jcs = flow(pr, yc, dur, 20)[0].imag.T / eps
    Jfd = np.zeros((10, 10))
    for k in range(10):
        e = np.zeros(10)
        e[k] = 1e-6
        Jfd[:, k] = (flow(pr, (y0 + e)[None], dur, 20)[0] - flow(pr, (y0 - e)[None], dur, 20)[0]) / 2e-6
    assert np.max(np.abs(Jcs - Jfd)) < 1e-7 * (1 + np.max(np.abs(Jcs)))


# ---- the multiplier equations --------------------------------------------------------------
def test_constraint_geometry():
    sp = Unicycle(1.7, 0.6)
    rng = np.random.default_rng(1)
    u, z = rng.normal(size=3), rng.normal(size=3)
    Y = sp.constraint_field()
    assert np.isclose(sp.metric.inner(Y, z), z[1])  # ⟨Y, v⟩ = vy
    # ⟨S(u), z⟩ = dω(u, z) = −e^y([u, z]), antisymmetric
    assert np.isclose(sp.metric.inner(sp.constraint_tensor(u), z), -sp.metric.bracket(u, z)[1])
    assert np.isclose(sp.metric.inner(sp.constraint_tensor(u), z), -sp.metric.inner(sp.constraint_tensor(z), u))
    v = np.array([0.8, 0.0, -1.1])
    assert np.allclose(sp.constraint_tensor(v), [1.1 / 1.7, 0.0, 0.8 / 0.6])  # (−ω/m, 0, u/J)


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
    integrand = sp.metric.inner(-dlam(t)[:, None] * sp.constraint_field() - lam(t)[:, None] * sp.constraint_tensor(v), eta(t))
    assert abs(dI - np.sum(w * integrand)) < 1e-6 * (1 + abs(dI))


def test_general_residual_matches_world_frame_formulas(small):
    pr = small[0]
    rng = np.random.default_rng(2)
    n = 7
    p = rng.normal(size=(n, 2)) + np.array([3.0, 3.0])
    th = rng.normal(size=n)
    vs = [np.stack([rng.normal(size=n), np.zeros(n), rng.normal(size=n)], -1) for _ in range(4)]
    Eb = body_residual(pr, p, th, *vs)
    Ew = world_residual(pr, p, th, *vs)
    assert np.allclose(Eb, Ew, rtol=1e-12, atol=1e-12)


def test_shooting_rhs_satisfies_constrained_condition(small):
    """With (u''', ω''', λ') from the ODE, E (world frame) = λ'Y + λS(v) exactly."""
    pr = small[0]
    sp = pr.space
    rng = np.random.default_rng(4)
    y = rng.normal(size=(5, 10))
    y[:, :2] += 3.0
    d = rhs(pr, y)
    z = np.zeros(5)
    v = np.stack([y[:, 3], z, y[:, 6]], -1)
    v1 = np.stack([y[:, 4], z, y[:, 7]], -1)
    v2 = np.stack([y[:, 5], z, y[:, 8]], -1)
    v3 = np.stack([d[:, 5], z, d[:, 8]], -1)
    E = world_residual(pr, y[:, :2], y[:, 2], v, v1, v2, v3)
    lam, dlam = y[:, 9], d[:, 9]
    target = dlam[:, None] * sp.constraint_field() + lam[:, None] * sp.constraint_tensor(v)
    assert np.allclose(E, target, rtol=1e-12, atol=1e-11)
    # explicit components: E = (−λω/m, λ'/m, λu/J)
    m, J = sp.mass, sp.inertia_scalar
    assert np.allclose(target, np.stack([-lam * y[:, 6] / m, dlam / m, lam * y[:, 3] / J], -1))


# ---- degenerate multiplier problems --------------------------------------------------------
def test_abnormal_extremal_at_rest_is_reported():
    sp = Unicycle(1.0, 2.0)
    pr = Problem(sp, [0, 1.0], [np.zeros(3), np.zeros(3)], [0, 0, 0], [0, 0, 0], sigma=0.5)
    d = solve_unicycle_direct(pr, dt=0.1)
    assert d.cost == 0.0 and np.all(np.isnan(d.multiplier(np.linspace(0, 1, 5))))
    with pytest.raises(SolverError, match="abnormal extremal on segment 0"):
        solve_unicycle_shooting(pr, guess=d)
    assert unicycle_residual(pr, d)["segments"][0]["degenerate"]


def test_turning_on_the_spot_has_zero_multiplier():
    """u ≡ 0 but ω ≠ 0: the x-equation still fixes λ (= 0), so shooting is well posed."""
    sp = Unicycle(1.0, 2.0)
    pr = Problem(sp, [0, 1.0], [np.zeros(3), np.array([0, 0, 1.0])], [0, 0, 0], [0, 0, 0], sigma=0.5)
    d = solve_unicycle_direct(pr, dt=0.1)
    s = solve_unicycle_shooting(pr, guess=d)
    t = np.linspace(0, 1, 101)
    assert np.max(np.abs(s.velocity(t)[:, 0])) < 1e-12
    assert np.max(np.abs(s.multiplier(t))) < 1e-10
    assert abs(d.cost - s.cost) < 1e-9


def test_other_inadmissible_inputs_and_solver_failures():
    pr = paper_unicycle_problem()
    with pytest.raises(ProblemError, match="dt: 0.5 s is too coarse for segment 1"):
        solve_unicycle_direct(pr, dt=0.5)
    with pytest.raises(ProblemError, match="problem.space: expected a planner.Unicycle"):
        solve_unicycle_direct(paper_planar_body_problem())
    with pytest.raises(ProblemError, match="problem.space: expected a planner.Unicycle"):
        solve_unicycle_shooting(paper_planar_body_problem())
    with pytest.raises(SolverError, match="did not converge"):
        solve_unicycle_direct(pr, dt=0.08, max_iter=2)


# ---- the banded formulation ------------------------------------------------------------------
def test_banded_derivatives_fd(small):
    from planner.unicycle import BandedLayout
    from planner.unicycle.banded import _banded_evaluate
    from planner.unicycle.guess import _knot_guess

    pr = small[0]
    lay = BandedLayout(pr, Mesh.build(pr.times, 0.2))
    z = _knot_guess(pr, lay, unicycle_targets(pr)) + 0.01 * np.random.default_rng(3).normal(size=lay.nz) * lay.free
    mu = np.random.default_rng(5).normal(size=3 * lay.M)
    ev = _banded_evaluate(lay, z, True, mu)
    fr = np.nonzero(lay.free)[0]
    h = 1e-6
    g, jac, H = np.zeros(fr.size), np.zeros((3 * lay.M, fr.size)), np.zeros((fr.size, fr.size))
    for i, k in enumerate(fr):
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        ep, em = _banded_evaluate(lay, zp, True), _banded_evaluate(lay, zm, True)
        g[i] = (ep.cost - em.cost) / (2 * h)
        jac[:, i] = (ep.cons - em.cons) / (2 * h)
        H[:, i] = (ep.grad + ep.jac.T @ mu - em.grad - em.jac.T @ mu) / (2 * h)
    assert np.max(np.abs(g - ev.grad)) < 1e-6 * (1 + np.max(np.abs(ev.grad)))
    assert np.max(np.abs(jac - ev.jac.toarray())) < 1e-7
    assert np.max(np.abs(H - ev.hess_exact.toarray())) < 1e-6 * (1 + np.max(np.abs(H)))


def test_banded_equals_dense_and_scales(paper):
    from planner.unicycle import solve_unicycle_direct_dense

    pr, d, _ = paper
    ref = solve_unicycle_direct_dense(pr, dt=0.04)
    t = np.linspace(pr.times[0], pr.times[-1], 1001)
    assert abs(d.cost - ref.cost) < 1e-9 * ref.cost  # the same discrete problem
    assert np.max(np.abs(d(t) - ref(t))) < 1e-7
    assert np.max(np.abs(d.defects)) < 1e-12
    f = solve_unicycle_direct(pr, dt=0.005)
    assert f.info.iterations <= 6 and f.info.notes["coarse_level"]["dt"] == 0.04
    assert np.max(np.abs(f.sample(1000.0)["v"][:, 1])) < 1e-12
    assert unicycle_residual(pr, f)["constraint_violation"] < 1e-8
