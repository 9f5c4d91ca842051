"""The optimality certificate: tiny on shooting solutions, small and shrinking with dt on
direct ones, large on perturbed trajectories."""

import numpy as np
import pytest

import planner
from planner.certificate import Certificate, certify
from planner.direct import solve_direct
from paper_data import paper_se3_problem
from paper_data import so3_forbidden_problem
from planner.shooting import ShootingTrajectory, solve_shooting


@pytest.fixture(scope="module")
def paper():
    p = paper_se3_problem()
    d = {dt: solve_direct(p, dt=dt) for dt in (0.04, 0.02)}
    s = solve_shooting(p, dt=0.02, guess=d[0.02])
    return p, d, s


def test_tiny_on_shooting(paper):
    p, _, s = paper
    c = certify(p, s)
    assert isinstance(c, Certificate)
    assert c.max_relative_residual < 1e-4  # observed 1.2e-5 (dt = 0.02)
    assert c.max_jump < 1e-10
    assert np.max(c.waypoint_errors) < 1e-12
    assert max(c.end_velocity_errors) < 1e-12
    assert np.all(c.clearance > 0)
    assert abs(c.cost - s.cost) < 1e-6 * s.cost
    for k, v in s.cost_terms.items():
        assert abs(c.cost_terms[k] - v) < 1e-5 * (1 + abs(v))


def test_small_and_shrinking_on_direct(paper):
    p, d, _ = paper
    r = [certify(p, d[dt]).max_relative_residual for dt in (0.04, 0.02)]
    assert r[1] < 0.1  # observed 0.16, 0.044, 0.011 at dt = 0.04, 0.02, 0.01 (order 2)
    assert r[0] / r[1] > 3
    c = certify(p, d[0.02])
    assert c.max_jump < 1e-8  # the direct curve is C² by construction
    assert np.allclose(c.clearance, d[0.02].clearance(16), atol=1e-9)


def test_shrinking_on_so3_forbidden():
    p = so3_forbidden_problem()
    r = [certify(p, solve_direct(p, dt=dt)).max_relative_residual for dt in (0.04, 0.02)]
    s = certify(p, solve_shooting(p, dt=0.02))
    assert r[0] / r[1] > 3 and s.max_relative_residual < 1e-2 * r[1]


def test_large_on_a_perturbed_trajectory(paper):
    p, _, s = paper
    rng = np.random.default_rng(1)
    n = p.space.dim
    M = s.mesh.num_intervals
    bump = np.sin(np.pi * s.mesh.knots / p.times[-1])[:, None] * 0.01 * rng.normal(size=(1, n))
    X = p.space.compose(s.X, p.space.exp(bump))
    X[s.mesh.waypoint_knots] = s.X[s.mesh.waypoint_knots]
    bad = planner.Trajectory(p, s.mesh, X, s.V, s.A)
    assert certify(p, bad).max_relative_residual > 1e-2
    # a jump of D²x at an interior waypoint is seen
    Z = s.Z.copy()
    k = s.mesh.waypoint_knots[1]
    Z[k, 1] += 0.5
    jumpy = ShootingTrajectory(p, s.mesh, s.X, Z, s.substeps)
    c = certify(p, jumpy)
    assert abs(c.jumps[0] - np.sqrt(p.space.metric.inner(Z[k, 1] - s.Z[k, 1], Z[k, 1] - s.Z[k, 1]))) < 1e-6
    assert M > 0


def test_readable_table(paper):
    p, _, s = paper
    text = str(certify(p, s))
    assert "segment" in text and "jump" in text and "clearance to obstacle 1" in text
    assert len(text.splitlines()) > 8


def test_rn_spline_residual():
    """σ = 0, no obstacle on Rⁿ: the clamped cubic spline (x'''' = 0) from either solver."""
    p = planner.Problem(planner.Euclidean(2), [0, 1, 2], [[0, 0], [1, 1], [2, 0]], [0, 0], [0, 0])
    d = solve_direct(p, dt=0.05)
    c = certify(p, d)
    assert c.max_residual < 1e-6 and c.max_jump < 1e-9
