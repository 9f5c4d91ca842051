"""Multiple shooting on the necessary conditions: the integrator's order, the equations'
signs, agreement with the direct method, and exact answers (geodesics, symmetry)."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.direct import solve_direct
from paper_data import hector_inertia, paper_se3_problem
from paper_data import so3_forbidden_problem, so3_free_problem
from planner.groups import so3_exp
from planner.integrators import flow, vector_field
from planner.obstacles import potential_gradient_at
from planner.shooting import ShootingTrajectory, solve_shooting


def rn_problem():
    return planner.Problem(
        planner.Euclidean(3), [0.0, 1.0, 2.5], [[0, 0, 0], [1, 2, 0], [3, 1, 1]], [1, 0, 0], [0, 0, 1],
        sigma=0.7, obstacles=[planner.Sphere([0.8, 1.0, 0.3], 0.3, 0.05)],
    )


def se2_problem():
    return planner.Problem(
        planner.SE2(2.0, 0.7), [0.0, 1.0, 2.0], [[0, 0, 0], [1, 1, 1.0], [2, 0, -0.5]], [0.5, 0, 0], [0, 0, 0.3],
        sigma=0.2, obstacles=[planner.Sphere([0.6, 0.2], 0.2, 0.05)],
    )


EXAMPLES = {
    "paper-se3": paper_se3_problem,
    "paper-se3-hector": lambda: paper_se3_problem(hector_inertia()),
    "so3-nonsymmetric": so3_free_problem,
    "so3-forbidden": so3_forbidden_problem,
    "rn": rn_problem,
    "se2": se2_problem,
}


def _gap(p, a, b, n=300):
    t = np.linspace(p.times[0], p.times[-1], n)
    return float(np.max(np.abs(p.space.difference(a.points(t), b.points(t)))))


@pytest.mark.parametrize("name", ["paper-se3", "so3-forbidden", "se2"])
def test_rkmk4_is_fourth_order(name):
    p = EXAMPLES[name]()
    ref = solve_direct(p, dt=0.04)
    rng = np.random.default_rng(7)
    t = np.linspace(0.1, p.times[-1] - 0.3, 4)
    x0, v, _, w2 = ref.state(t)
    z0 = np.stack([v, w2, rng.normal(size=v.shape)], axis=1)
    xr, zr = flow(p, x0, z0, 0.2, 512)

    def err(steps):
        x, z = flow(p, x0, z0, 0.2, steps)
        return max(np.abs(p.space.difference(x, xr)).max(), np.abs(z - zr).max())

    e = np.array([err(s) for s in (8, 16, 32)])
    ratios = e[:-1] / e[1:]
    assert np.all((ratios > 14) & (ratios < 18)), ratios


def test_flow_stays_on_the_group():
    p = so3_forbidden_problem()
    rng = np.random.default_rng(3)
    x0 = so3_exp(0.5 * rng.normal(size=(5, 3)))
    z0 = 0.3 * rng.normal(size=(5, 3, 3))
    x, _ = flow(p, x0, z0, 1.0, 50)
    assert np.allclose(np.swapaxes(x, -1, -2) @ x, np.eye(3), atol=1e-13)


def test_vector_field_on_rn_is_the_euclidean_equation():
    """On Rⁿ the system must read x'''' = σ x'' − ½ ∇V (with ∇V by finite differences)."""
    p = rn_problem()
    rng = np.random.default_rng(0)
    x = np.array([[2.0, 0.5, -0.4], [0.1, 2.0, 0.9]])
    z = rng.normal(size=(2, 3, 3))
    f = vector_field(p, x, z)
    assert np.allclose(f[:, 0], z[:, 1]) and np.allclose(f[:, 1], z[:, 2])
    eps = 1e-6
    grad = np.stack(
        [(p.potential(x + eps * e) - p.potential(x - eps * e)) / (2 * eps) for e in np.eye(3)], axis=-1
    )
    assert np.allclose(potential_gradient_at(p.space, p.obstacles, x), grad, rtol=1e-7, atol=1e-9)
    assert np.allclose(f[:, 2], p.sigma * z[:, 1] - 0.5 * grad, rtol=1e-7, atol=1e-9)


def test_signs_from_a_fine_direct_solution():
    """A direct solution at fine dt nearly satisfies the system: integrating the state taken
    from it over a short time stays on it (a sign error in any term would not)."""
    p = so3_forbidden_problem()
    from planner.shooting import third_derivative

    d = solve_direct(p, dt=0.005)
    t = np.array([0.4, 1.4, 2.4])

    w3 = third_derivative(p, d, t, np.ones(3))
    x1, _ = flow(p, d.points(t), np.stack([d.velocity(t), d.covariant_acceleration(t), w3], 1), 0.2, 20)
    assert np.max(np.abs(p.space.difference(x1, d.points(t + 0.2)))) < 1e-5


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_direct_and_shooting_agree(name):
    """The gap shrinks like dt⁴ (observed orders 3.9-4.1 at dt = 0.04 → 0.02)."""
    p = EXAMPLES[name]()
    gaps = []
    for dt in (0.04, 0.02):
        d = solve_direct(p, dt=dt)
        s = solve_shooting(p, dt=dt, guess=d)
        assert isinstance(s, ShootingTrajectory) and isinstance(s, planner.Trajectory)
        assert s.info.method == "shooting" and s.info.converged
        assert s.info.residual < 1e-11
        assert abs(s.cost - d.cost) < 1e-5 * d.cost
        gaps.append(_gap(p, d, s))
    assert gaps[1] < 1e-6
    order = np.log2(gaps[0] / gaps[1])
    assert 3.5 < order < 4.5, (gaps, order)


def test_solve_dispatch_and_info():
    p = rn_problem()
    s = planner.solve(p, method="shooting", dt=0.05)
    assert s.info.iterations >= 1 and s.info.solve_time > 0
    assert s.info.notes["max_defect_x"] < 1e-12
    assert "defect_history" in s.info.notes and len(s.info.cost_history) == s.info.iterations
    assert np.max(s.waypoint_errors()) < 1e-13
    e0, e1 = s.end_velocity_errors()
    assert e0 < 1e-13 and e1 < 1e-12
    samples = s.sample(200.0)
    assert samples["x"].shape == (501, 3)


@pytest.mark.parametrize("space", [planner.SO3(), planner.SE3()], ids=["SO3-bi", "SE3-identity"])
@pytest.mark.parametrize("sigma", [0.0, 0.8])
def test_data_on_a_geodesic_give_the_geodesic(space, sigma):
    """x(t) = exp(tξ) is a geodesic when ∇_ξ ξ = 0, so D²x = 0 solves the equations and the
    cubic (in tension) through data on it at constant speed is that geodesic. On SO(3)
    with the bi-invariant metric every ξ; on SE(3) with 𝕀 = I, ∇_ξ ξ = (−ω×b, 0) for
    ξ = (b, ω), so screw motions with b ∥ ω (b = 0.6 ω here)."""
    w = np.array([0.2, 0.1, -0.4])
    xi = w if space.dim == 3 else np.concatenate([0.6 * w, w])
    assert np.allclose(space.metric.connection(xi, xi), 0, atol=1e-14)
    times = [0.0, 0.7, 1.5, 2.0]
    W = [space.to_user_point(space.exp(t * xi)) for t in times]
    v = space.to_user_velocity(xi)
    p = planner.Problem(space, times, W, v, v, sigma=sigma)
    s = solve_shooting(p, dt=0.05)
    t = np.linspace(0, 2, 101)
    assert np.max(np.abs(space.difference(s.points(t), space.exp(t[:, None] * xi)))) < 1e-12
    assert np.max(np.abs(s.covariant_acceleration(t))) < 1e-10


def test_left_translation_commutes_with_solving():
    p = paper_se3_problem(hector_inertia())
    free = planner.Problem(p.space, p.times, [pin.SE3(w) for w in p.waypoints], p.v0, p.vT, sigma=p.sigma)
    g = pin.SE3(so3_exp(np.array([0.4, -1.1, 0.7])), np.array([3.0, -2.0, 0.5]))
    moved = planner.Problem(
        p.space, p.times, [g * pin.SE3(w) for w in p.waypoints], p.v0, p.vT, sigma=p.sigma
    )
    a = solve_shooting(free, dt=0.04)
    b = solve_shooting(moved, dt=0.04)
    gX = g.homogeneous @ a.X
    assert np.max(np.abs(p.space.difference(gX, b.X))) < 1e-10
    assert np.max(np.abs(a.V - b.V)) < 1e-9


def test_failure_raises_solver_error():
    p = so3_forbidden_problem()
    d = solve_direct(p, dt=0.05)
    bad = planner.Trajectory(p, d.mesh, d.X, d.V, d.A + 3.0)
    with pytest.raises(planner.SolverError) as info:
        solve_shooting(p, dt=0.05, guess=bad, max_iter=1)
    assert info.value.diagnostics.method == "shooting"
    with pytest.raises(planner.ProblemError):
        solve_shooting(p, dt=0.05, guess="direct")
