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
