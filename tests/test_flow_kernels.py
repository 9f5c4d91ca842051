"""The compiled RKMK4 flow (planner/flow_kernels.py) against the numpy reference of
planner/integrators.py, the compiled finite-difference Jacobians and the sparse assembly
of the shooting method against theirs, and whole shooting solves with and without the
kernels."""

import numpy as np
import pytest

import planner
import test_kernels
from planner import compiled, flow_kernels, kernels
from planner.discretisation import Mesh
from planner.integrators import flow, flow_reference
from planner.shooting import _Shooting, initial_states


# the same spaces and problems as the direct method's kernel tests
SPACES, _problem = test_kernels.SPACES, test_kernels._problem


def _states(problem, B, seed=0):
    rng = np.random.default_rng(seed)
    space = problem.space
    x = space.exp(0.7 * rng.normal(size=(B, space.dim)))
    z = rng.normal(size=(B, 3, space.dim))
    return x, z


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_the_problems_use_the_kernels():
    for name in SPACES:
        p = _problem(name)
        assert compiled.supports(p)
        assert p.obstacles
    kinds = {type(ob).__name__ for ob in _problem("se3").obstacles}
    assert kinds == {"Sphere", "ForbiddenOrientation"}


@pytest.mark.parametrize("obstacles", [True, False])
@pytest.mark.parametrize("name", sorted(SPACES))
def test_flow_matches_reference(name, obstacles, monkeypatch):
    """Batched flow over per-state durations, and over a scalar duration."""
    problem = _problem(name, obstacles)
    x, z = _states(problem, 40)
    dur = np.random.default_rng(1).uniform(0.005, 0.08, size=40)
    for d, steps in ((dur, 4), (0.05, 3)):
        xa, za = flow(problem, x, z, d, steps)
        xr, zr = flow_reference(problem, x, z, d, steps)
        assert xa.shape == xr.shape and za.shape == zr.shape
        assert _rel(xa, xr) < 1e-12 and _rel(za, zr) < 1e-12
        monkeypatch.setenv("PLANNER_KERNELS", "numpy")
        xn, zn = flow(problem, x, z, d, steps)  # the dispatch falls back to the reference
        monkeypatch.delenv("PLANNER_KERNELS")
        np.testing.assert_array_equal(xn, xr)
        np.testing.assert_array_equal(zn, zr)


@pytest.mark.parametrize("name", ["se3", "so3"])
def test_flow_broadcasts_like_the_reference(name):
    """A single state with many durations (as ShootingTrajectory.state may ask), and
    an unbatched state."""
    problem = _problem(name)
    x, z = _states(problem, 1)
    d = np.linspace(0.0, 0.1, 7)
    xa, za = flow(problem, x[0], z[0], d, 4)
    xr, zr = flow_reference(problem, x[0], z[0], d, 4)
    assert xa.shape == xr.shape and za.shape == zr.shape
    assert _rel(xa, xr) < 1e-12 and _rel(za, zr) < 1e-12
    xa, za = flow(problem, x[0], z[0], 0.03, 2)
    xr, zr = flow_reference(problem, x[0], z[0], 0.03, 2)
    assert xa.shape == problem.space.point_shape and za.shape == (3, problem.space.dim)
    assert _rel(xa, xr) < 1e-12 and _rel(za, zr) < 1e-12


@pytest.mark.parametrize("name", sorted(SPACES))
def test_shooting_jacobian_and_assembly_match_reference(name):
    """The compiled central differences agree with the numpy ones to the rounding of a
    difference quotient (flow rounding / fd step), and the sparse assembly from the
    structure built once is the reference's matrix exactly."""
    problem = _problem(name)
    mesh = Mesh.build(problem.times, 0.1)
    guess = planner.solve(problem, method="direct", dt=0.1)
    X, Z = initial_states(problem, mesh, guess)
    sh = _Shooting(problem, mesh, 4, 1e-6)
    n, M = sh.n, sh.M
    b = 4 * n
    scale = np.concatenate([np.zeros((M, 1, n)), np.abs(Z[:-1])], axis=1).reshape(M, b)
    eps = sh.fd_step * (1.0 + scale)
    A = flow_kernels.shooting_jacobian_blocks(problem, X, Z, mesh.h, sh.substeps, eps)
    Aref = sh._flow_jacobian_reference(X, Z, eps)
    assert _rel(A, Aref) < 1e-8
    D = sh.defects(X, Z)
    J = sh._assemble(A, D)
    Jref = sh._assemble_reference(A, D).tocsc()
    assert J.shape == Jref.shape
    np.testing.assert_array_equal(J.indptr, Jref.indptr)
    np.testing.assert_array_equal(J.indices, Jref.indices)
    np.testing.assert_array_equal(J.data, Jref.data)
    # with exact zeros in A (dropped by both)
    A0 = A.copy()
    A0[:, 1::3, ::2] = 0.0
    J = sh._assemble(A0, D)
    Jref = sh._assemble_reference(A0, D).tocsc()
    np.testing.assert_array_equal(J.indptr, Jref.indptr)
    np.testing.assert_array_equal(J.indices, Jref.indices)
    np.testing.assert_array_equal(J.data, Jref.data)


@pytest.mark.parametrize("name", sorted(SPACES))
def test_shooting_solve_matches_the_reference_path(name, monkeypatch):
    """The whole shooting solve (its direct guess included) with the kernels and with
    PLANNER_KERNELS=numpy: the same trajectory."""
    problem = _problem(name)
    t = np.linspace(problem.times[0], problem.times[-1], 200)
    a = planner.solve(problem, method="shooting", dt=0.02)
    pa = a.points(t)  # the compiled flow from the nodes
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    b = planner.solve(problem, method="shooting", dt=0.02)
    pb = b.points(t)  # the numpy flow
    monkeypatch.delenv("PLANNER_KERNELS")
    assert a.info.converged and b.info.converged
    assert np.max(np.abs(pa - pb)) < 1e-10 * max(1.0, float(np.max(np.abs(pb))))
    assert np.max(np.abs(problem.space.difference(pa, pb))) < 1e-10
    assert abs(a.cost - b.cost) < 1e-10 * abs(b.cost)


@pytest.mark.parametrize("name", ["se3", "se2"])
def test_flow_kernels_do_not_depend_on_the_threads(name):
    """The chunks depend on the size only: one thread and two give the same bits."""
    problem = _problem(name)
    x, z = _states(problem, 400)
    dur = np.random.default_rng(2).uniform(0.005, 0.08, size=400)
    mesh = Mesh.build(problem.times, 0.02)
    X, Z = x[: mesh.num_intervals + 1], z[: mesh.num_intervals + 1]
    eps = 1e-6 * (1.0 + np.abs(np.random.default_rng(3).normal(size=(mesh.num_intervals, 4 * problem.space.dim))))
    out = []
    for n in (1, 2):
        with kernels.use_threads(n):
            out.append(flow(problem, x, z, dur, 4)
                       + (flow_kernels.shooting_jacobian_blocks(problem, X, Z, mesh.h, 3, eps),))
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


# ---- moving spheres: centre c + ċ t at every RKMK4 stage ---------------------------------
def _moving(name):
    """_problem(name) with its spheres moving (one fast, one slow), orientations kept."""
    p = _problem(name)
    rng = np.random.default_rng(11)
    obs = [planner.Sphere(ob.center, ob.radius, ob.tau, velocity=s * rng.normal(size=ob.center.size))
           if isinstance(ob, planner.Sphere) else ob for ob, s in zip(p.obstacles, (1.5, 0.4, 0.7, 0.9))]
    return planner.Problem(p.space, p.times, [p.space.to_user_point(w) for w in p.waypoints], p.v0, p.vT,
                           sigma=p.sigma, obstacles=obs)


class _Swinging(planner.Sphere):
    """A sphere whose centre does not move linearly in t: not for the kernels."""

    def center_at(self, t=None):
        if t is None:
            return self.center
        return self.center + np.sin(np.asarray(t, dtype=float))[..., None] * self.velocity


@pytest.mark.parametrize("name", ["rn", "se2", "se3"])
def test_moving_sphere_flow_matches_reference(name):
    """The compiled flow from per-state start times (and one scalar start, and none)
    agrees with the numpy RKMK4 of planner.integrators to rounding."""
    problem = _moving(name)
    assert any(ob.moving for ob in problem.obstacles)
    assert flow_kernels.supports(problem) and not compiled.supports(problem)
    x, z = _states(problem, 40)
    rng = np.random.default_rng(1)
    dur = rng.uniform(0.005, 0.08, size=40)
    start = rng.uniform(0.0, 1.5, size=40)
    for d, steps, s in ((dur, 4, start), (0.05, 3, start), (dur, 2, 0.9), (dur, 3, None)):
        xa, za = flow(problem, x, z, d, steps, s)
        xr, zr = flow_reference(problem, x, z, d, steps, s)
        assert xa.shape == xr.shape and za.shape == zr.shape
        assert _rel(xa, xr) < 1e-12 and _rel(za, zr) < 1e-12
    # the start times matter: the spheres moved (the flow differs from the one at T_0)
    xs, zs = flow(problem, x, z, dur, 4, None)
    assert _rel(zs, flow(problem, x, z, dur, 4, start)[1]) > 1e-6


def test_moving_sphere_flow_from_one_state_over_many_durations():
    """ShootingTrajectory.state's call: a node state repeated, one duration per sample,
    the node's start time once."""
    problem = _moving("se3")
    x, z = _states(problem, 1)
    x, z = np.repeat(x, 7, axis=0), np.repeat(z, 7, axis=0)
    d = np.linspace(0.0, 0.1, 7)
    xa, za = flow(problem, x, z, d, 4, 0.3)
    xr, zr = flow_reference(problem, x, z, d, 4, 0.3)
    assert xa.shape == xr.shape and za.shape == zr.shape
    assert _rel(xa, xr) < 1e-12 and _rel(za, zr) < 1e-12


def test_a_sphere_moving_otherwise_keeps_the_numpy_flow():
    p = _moving("se3")
    obs = [_Swinging(ob.center, ob.radius, ob.tau, velocity=ob.velocity) if isinstance(ob, planner.Sphere) else ob
           for ob in p.obstacles]
    problem = planner.Problem(p.space, p.times, [p.space.to_user_point(w) for w in p.waypoints], p.v0, p.vT,
                              sigma=p.sigma, obstacles=obs)
    assert not flow_kernels.supports(problem)
    x, z = _states(problem, 5)
    start = np.linspace(0.0, 1.0, 5)
    xa, za = flow(problem, x, z, 0.05, 3, start)
    xr, zr = flow_reference(problem, x, z, 0.05, 3, start)
    np.testing.assert_array_equal(xa, xr)
    np.testing.assert_array_equal(za, zr)


@pytest.mark.parametrize("name", ["rn", "se3"])
def test_moving_sphere_shooting_jacobian_matches_reference(name):
    """The compiled central differences from each interval's start time against the
    numpy ones (the flow of the stacked perturbations from the same times)."""
    problem = _moving(name)
    mesh = Mesh.build(problem.times, 0.1)
    guess = planner.solve(problem, method="direct", dt=0.1)
    X, Z = initial_states(problem, mesh, guess)
    sh = _Shooting(problem, mesh, 4, 1e-6)
    M = sh.M
    scale = np.concatenate([np.zeros((M, 1, sh.n)), np.abs(Z[:-1])], axis=1).reshape(M, 4 * sh.n)
    eps = sh.fd_step * (1.0 + scale)
    A = flow_kernels.shooting_jacobian_blocks(problem, X, Z, mesh.h, sh.substeps, eps, sh._starts)
    assert _rel(A, sh._flow_jacobian_reference(X, Z, eps)) < 1e-8
    A0 = flow_kernels.shooting_jacobian_blocks(problem, X, Z, mesh.h, sh.substeps, eps)  # spheres at c
    assert _rel(A0, A) > 1e-6


def test_moving_sphere_shooting_solve_matches_the_reference_path(monkeypatch):
    """A shooting solve with a moving sphere on SE(3), compiled and with
    PLANNER_KERNELS=numpy (the numpy flow and Jacobians): the same trajectory."""
    problem = _moving("se3")
    t = np.linspace(problem.times[0], problem.times[-1], 200)
    guess = planner.solve(problem, method="direct", dt=0.02)
    a = planner.solve(problem, method="shooting", dt=0.02, guess=guess)
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    b = planner.solve(problem, method="shooting", dt=0.02, guess=guess)
    pb = b.points(t)
    monkeypatch.delenv("PLANNER_KERNELS")
    pa = a.points(t)
    assert a.info.converged and b.info.converged
    assert np.max(np.abs(problem.space.difference(pa, pb))) < 1e-10
    assert abs(a.cost - b.cost) < 1e-10 * abs(b.cost)
