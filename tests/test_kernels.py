"""The compiled kernels (planner/kernels.py) against the numpy reference implementation:
group operations, the discrete energy with its gradient and Gauss–Newton matrix, the
update on the group, the clearance grid, the banded assembly and its Cholesky factor."""

import os
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner import compiled, kernels
from planner.direct import _Layout, _retract_reference, geodesic_guess, internal_waypoints
from planner.discretisation import GAUSS_TAU, GAUSS_WEIGHTS, Mesh, _evaluate_reference, fine_clearance
from paper_data import hector_inertia, paper_se3_problem


def _spaces():
    rng = np.random.default_rng(3)
    L = rng.normal(size=(3, 3))
    return {
        "rn": planner.Euclidean(3),
        "so3": planner.SO3(L @ L.T + 2 * np.eye(3)),
        "se2": planner.SE2(2.0, 0.7),
        "se3": planner.SE3(hector_inertia()),
    }


SPACES = _spaces()


def _problem(name, obstacles=True):
    space = SPACES[name]
    rng = np.random.default_rng(7)
    W = space.random(rng, (3,), scale=0.8)
    obs = []
    if obstacles and name != "so3":
        pd = space.position_dim
        p = space.position(W)
        obs = [planner.Sphere(0.5 * (p[0] + p[1]) + 0.3 * np.ones(pd), 0.05, 0.02),
               planner.Sphere(p[2] + 0.4 * np.ones(pd), 0.1, 0.03)]
    if obstacles and name in ("so3", "se3"):  # forbidden orientations (one with a radius)
        R = space.rotation(W)
        obs.insert(1, planner.ForbiddenOrientation(R[1] @ pin.exp3(np.array([0.5, -0.3, 0.2])), 0.05))
        obs.append(planner.ForbiddenOrientation(R[0] @ pin.exp3(np.array([-0.2, 0.6, 0.4])), 0.02, radius=0.1))
    return planner.Problem(space, [0.0, 0.7, 1.5], W, 0.3 * rng.normal(size=space.dim),
                           0.2 * rng.normal(size=space.dim), sigma=0.3, obstacles=obs)


def _nodal(problem, mesh, seed=0):
    rng = np.random.default_rng(seed)
    X, V, A = geodesic_guess(problem, mesh, internal_waypoints(problem))
    n = problem.space.dim
    X = problem.space.compose(X, problem.space.exp(0.02 * rng.normal(size=(X.shape[0], n))))
    return X, V + 0.3 * rng.normal(size=V.shape), A + rng.normal(size=A.shape)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("name", sorted(SPACES))
def test_group_kernels_match_numpy(name):
    space = SPACES[name]
    mk = compiled.space_constants(space).marks  # the group markers
    rng = np.random.default_rng(1)
    xis = list(rng.normal(size=(20, space.dim)))
    xis += [1e-6 * rng.normal(size=space.dim), np.zeros(space.dim)]
    if name in ("so3", "se3"):  # rotation angles near π (the log's special branch)
        for ang in (np.pi - 1e-4, np.pi - 1e-9):
            xi = rng.normal(size=space.dim)
            w = slice(0, 3) if name == "so3" else slice(3, 6)
            xi[w] *= ang / np.linalg.norm(xi[w])
            xis.append(xi)
    P = int(np.prod(space.point_shape))
    work = np.empty(16)
    for xi in xis:
        g = np.empty(P)
        kernels._exp(*mk, xi, g)
        ref = space.exp(xi)
        np.testing.assert_allclose(g.reshape(space.point_shape), ref, atol=1e-13)
        a = space.exp(rng.normal(size=space.dim)).reshape(-1).copy()
        ab = np.empty(P)
        kernels._compose(*mk, a, g, ab)
        np.testing.assert_allclose(ab, space.compose(a.reshape(space.point_shape), ref).reshape(-1), atol=1e-13)
        d = np.empty(space.dim)
        kernels._log_rel(*mk, a, ab, d, work)
        np.testing.assert_allclose(d, space.difference(a.reshape(space.point_shape), ab.reshape(space.point_shape)),
                                   atol=1e-9 if name in ("so3", "se3") else 1e-12)
        u, w, br = rng.normal(size=space.dim), rng.normal(size=space.dim), np.empty(space.dim)
        kernels._lie_bracket(*mk, u, w, br)
        np.testing.assert_allclose(br, space.metric.bracket(u, w), atol=1e-14)
        # the SE(3) bracket is Pinocchio's Motion.cross
        if name == "se3":
            np.testing.assert_allclose(br, pin.Motion(u).cross(pin.Motion(w)).vector, atol=1e-14)
    # the stacked difference (the geodesic guess's waypoint logs)
    X0 = space.random(rng, (7,), scale=0.9)
    X1 = space.random(rng, (7,), scale=0.9)
    np.testing.assert_allclose(compiled.difference(space, X0, X1), space.difference(X0, X1), atol=1e-12)


@pytest.mark.parametrize("name", sorted(SPACES))
@pytest.mark.parametrize("dt", [0.1, 0.02])
@pytest.mark.parametrize("kind", ["newton", "gauss-newton"])
def test_energy_gradient_and_matrix_match_reference(name, dt, kind):
    problem = _problem(name)
    mesh = Mesh.build(problem.times, dt)
    X, V, A = _nodal(problem, mesh)
    ref = _evaluate_reference(problem, mesh, X, V, A, True, kind)
    got = compiled.evaluate(problem, mesh, X, V, A, True, kind, GAUSS_TAU, GAUSS_WEIGHTS)
    assert got.matrix_kind == ref.matrix_kind == kind
    assert ref.feasible and got.feasible
    assert abs(got.cost - ref.cost) < 1e-12 * ref.cost
    for key, val in ref.cost_terms.items():
        assert abs(got.cost_terms[key] - val) <= 1e-11 * abs(val) + 1e-300, key
    for a, b in zip(got.chart, ref.chart):
        assert _rel(a, b) < 1e-11
    assert _rel(got.v, ref.v) < 1e-11 and _rel(got.w2, ref.w2) < 1e-11
    assert _rel(got.gradient, ref.gradient) < 1e-11
    assert _rel(got.hessian, ref.hessian) < 1e-11
    # the lazily built matrix (chord iterations) is the same
    if kind == "newton":  # the default matrix
        lazy = compiled.evaluate(problem, mesh, X, V, A, True, False, GAUSS_TAU, GAUSS_WEIGHTS)
        assert lazy.hessian is None and _rel(lazy.matrix_builder(), ref.hessian) < 1e-11


@pytest.mark.parametrize("name", sorted(SPACES))
def test_newton_evaluation_keeps_the_gauss_newton_matrix(name):
    """A Newton evaluation keeps the Gauss–Newton matrix at the same point (the solver's
    fallback): bit for bit what a Gauss–Newton evaluation writes, and the reference's
    within rounding; the Newton matrix less it is the reference's Newton correction."""
    problem = _problem(name)
    mesh = Mesh.build(problem.times, 0.1)
    X, V, A = _nodal(problem, mesh)
    new = compiled.evaluate(problem, mesh, X, V, A, True, "newton", GAUSS_TAU, GAUSS_WEIGHTS)
    H_newton = new.hessian.copy()
    kept = new.gauss_newton().copy()
    gn = compiled.evaluate(problem, mesh, X, V, A, True, "gauss-newton", GAUSS_TAU, GAUSS_WEIGHTS)
    assert gn.gauss_newton is None  # (only a Newton evaluation has one)
    np.testing.assert_array_equal(kept, gn.hessian)
    ref_new = _evaluate_reference(problem, mesh, X, V, A, True, "newton")
    ref_gn = _evaluate_reference(problem, mesh, X, V, A, True, "gauss-newton")
    assert _rel(ref_new.gauss_newton(), ref_gn.hessian) < 1e-13
    assert _rel(kept, ref_gn.hessian) < 1e-11
    scale = np.max(np.abs(ref_new.hessian))
    corr = ref_new.hessian - ref_gn.hessian
    assert np.max(np.abs(corr)) > 1e-6 * scale  # (a correction there is)
    assert np.max(np.abs((H_newton - kept) - corr)) < 1e-11 * scale


@pytest.mark.parametrize("name, dt", [("se3_hector", 0.1), ("so3_forbidden", 0.25)])
def test_gauss_newton_fallback_needs_no_second_evaluation(name, dt, monkeypatch):
    """Where the solver falls back from a Newton matrix to Gauss–Newton's at the same
    point (the Cholesky factorisation failed, or the last Newton step was shortened), it
    takes the matrix the Newton evaluation kept: no evaluation asks for a Gauss–Newton
    matrix at a point a Newton one was evaluated at (before the buffer split: one such on
    each of these solves)."""
    seen = {}
    repeats = []
    orig = compiled.evaluate

    def counted(problem, mesh, X, V, A, gradient, hessian, *args):
        key = np.asarray(X).tobytes() + np.asarray(V).tobytes() + np.asarray(A).tobytes()
        if hessian == "gauss-newton" and seen.get(key) == "newton":
            repeats.append(mesh.num_intervals)
        if hessian:
            seen[key] = hessian
        return orig(problem, mesh, X, V, A, gradient, hessian, *args)

    monkeypatch.setattr(compiled, "evaluate", counted)
    traj = planner.solve(planner.bundled(name).problem, dt=dt)
    assert traj.info.converged and repeats == []


def test_the_kernels_cover_the_obstacle_types():
    assert all(compiled.supports(_problem(name)) for name in SPACES)
    assert any(type(ob).__name__ == "ForbiddenOrientation" for ob in _problem("se3").obstacles)


def test_infeasible_point_is_reported_like_the_reference():
    problem = _problem("se3")
    mesh = Mesh.build(problem.times, 0.05)
    X, V, A = _nodal(problem, mesh)
    ob = problem.obstacles[0]
    # a small sphere on knot 3 contains the quadrature points next to it
    bad = planner.Problem(problem.space, problem.times, problem.waypoints, problem.v0, problem.vT,
                          sigma=problem.sigma, obstacles=[planner.Sphere(problem.space.position(X[3]) + 1e-3, 0.01, 0.1), ob])
    ref = _evaluate_reference(bad, mesh, X, V, A, True, False)
    got = compiled.evaluate(bad, mesh, X, V, A, True, False, GAUSS_TAU, GAUSS_WEIGHTS)
    assert not ref.feasible and not got.feasible
    assert got.cost == np.inf and got.cost_terms["obstacle 0"] == np.inf
    assert got.gradient is None
    assert abs(got.cost_terms["obstacle 1"] - ref.cost_terms["obstacle 1"]) < 1e-12


@pytest.mark.parametrize("name", sorted(SPACES))
def test_retract_and_clearance_match_reference(name):
    problem = _problem(name)
    mesh = Mesh.build(problem.times, 0.05)
    X, V, A = _nodal(problem, mesh)
    c = np.random.default_rng(5).normal(size=X.shape[0] * 3 * problem.space.dim)
    got = compiled.retract(problem.space, X, V, A, c, 0.3)
    ref = _retract_reference(problem.space, X, V, A, c, 0.3)
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, atol=1e-13)
    assert problem.obstacles
    if problem.obstacles:
        chart = _evaluate_reference(problem, mesh, X, V, A, False, False).chart
        got = compiled.clearance(problem, mesh, X, V, A, 8, chart)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("PLANNER_KERNELS", "numpy")
            ref = fine_clearance(problem, mesh, X, V, A, 8, chart)
        np.testing.assert_allclose(got, ref, atol=1e-12)


def test_banded_assembly_matches_dense_matrix():
    """The banded storage holds the dense sum of the interval blocks (pinned unknowns
    replaced by the identity), damped and Jacobi-scaled."""
    problem = _problem("se2")
    mesh = Mesh.build(problem.times, 0.25)
    X, V, A = _nodal(problem, mesh)
    ev = compiled.evaluate(problem, mesh, X, V, A, True, True, GAUSS_TAU, GAUSS_WEIGHTS)
    lay = _Layout(problem, mesh)
    b, M, N = lay.b, lay.M, lay.N
    H = np.zeros((N, N))
    for m in range(M):
        H[m * b:m * b + 2 * b, m * b:m * b + 2 * b] += ev.hessian[m]
    g = np.zeros(N)
    for m in range(M):
        g[m * b:m * b + 2 * b] += ev.gradient[m]
    free = lay.free
    H[~free, :] = 0.0
    H[:, ~free] = 0.0
    d = np.where(free, np.diag(H) * (1 + 1e-3), 1.0)
    H[np.diag_indices(N)] = d
    s = 1 / np.sqrt(d)
    Hs = s[:, None] * H * s[None, :]
    ab = np.empty((lay.bw, N), order="F")  # as LAPACK takes it (another order is copied)
    sc = np.empty(N)
    kernels.assemble_banded(ev.hessian, free, 1e-3, ab, sc)
    np.testing.assert_allclose(sc, s, rtol=1e-14)
    abc, scc = np.empty((lay.bw, N)), np.empty(N)  # C order: through a copy, the same matrix
    kernels.assemble_banded(ev.hessian, free, 1e-3, abc, scc)
    np.testing.assert_array_equal(abc, ab)
    np.testing.assert_array_equal(scc, sc)
    for k in range(lay.bw):
        np.testing.assert_allclose(ab[k, :N - k], np.diagonal(Hs, -k), atol=1e-12 * np.max(np.abs(Hs)))
    gg = np.empty(N)
    kernels.assemble_gradient(ev.gradient, free, gg)
    np.testing.assert_allclose(gg, np.where(free, g, 0.0), atol=1e-12 * np.max(np.abs(g)))


def _block_tridiagonal(rng, n, M, pinned=0.2):
    """Random per-interval blocks (M, 2b, 2b), b = 3n, each R Rᵀ + I (SPD), and a free mask
    with about ``pinned`` of the unknowns pinned; their scaled lower band (2b, N)."""
    b = 3 * n
    R = rng.normal(size=(M, 2 * b, 2 * b))
    hess = R @ R.transpose(0, 2, 1) + np.eye(2 * b)
    free = rng.random((M + 1) * b) > pinned
    ab = np.empty((2 * b, (M + 1) * b), order="F")
    kernels.assemble_banded(hess, free, 0.0, ab, np.empty((M + 1) * b))
    return b, hess, free, ab


@pytest.mark.parametrize("n, M", [(1, 1), (2, 5), (3, 12), (6, 40)])
def test_band_cholesky_matches_lapack(n, M):
    """The block-tridiagonal Cholesky kernel and its solve against LAPACK's dpbtrf and
    dpbtrs and a dense solve, with pinned (identity) unknowns; each factor serves the
    other's solve (the same layout, LAPACK's factor exactly zero outside the blocks)."""
    from scipy.linalg.lapack import dpbtrf, dpbtrs

    rng = np.random.default_rng(10 * n + M)
    b, hess, free, ab = _block_tridiagonal(rng, n, M)
    N = ab.shape[1]
    dense = np.zeros((N, N))
    for d in range(2 * b):
        dense[np.arange(d, N), np.arange(N - d)] = ab[d, :N - d]
    dense = dense + np.tril(dense, -1).T
    L_ref, info_ref = dpbtrf(ab.copy(order="F"), lower=1)
    L = ab.copy(order="F")
    assert info_ref == 0 and kernels.band_cholesky(L, b) == 0
    np.testing.assert_allclose(L, L_ref, rtol=0, atol=1e-12 * np.abs(L_ref).max())
    for j in range(N):  # LAPACK's factor: exact zeros below the next block's end
        assert not np.any(L_ref[2 * b - j % b:, j])
    rhs = rng.normal(size=N)
    x = rhs.copy()
    kernels.band_solve(L, b, x)
    exact = np.linalg.solve(dense, rhs)
    cond = np.linalg.cond(dense)
    np.testing.assert_allclose(x, exact, atol=1e-14 * cond * np.abs(exact).max())
    np.testing.assert_allclose(dpbtrs(L, rhs, lower=1)[0], x, atol=1e-14 * cond * np.abs(x).max())
    x_ref = rhs.copy()
    kernels.band_solve(np.asfortranarray(L_ref), b, x_ref)
    np.testing.assert_allclose(x_ref, x, atol=1e-14 * cond * np.abs(x).max())
    factor, info = compiled.band_cholesky(ab.copy(order="F"), b)  # the dispatch the solver calls
    assert info == 0
    np.testing.assert_allclose(compiled.band_solve(factor, b, rhs), x, atol=1e-14 * cond * np.abs(x).max())


def test_band_cholesky_reports_the_first_minor_that_is_not_positive_definite():
    """An indefinite matrix: the kernel returns LAPACK's info (the order of the first
    leading minor that is not positive definite), as the solver's fallbacks expect."""
    from scipy.linalg.lapack import dpbtrf

    rng = np.random.default_rng(5)
    b, hess, free, _ = _block_tridiagonal(rng, 2, 8, pinned=0.0)
    hess[4] -= 40.0 * np.eye(2 * b)  # interval 4's unknowns: a negative curvature
    ab = np.empty((2 * b, 9 * b), order="F")
    sc = np.empty(9 * b)
    kernels.assemble_banded(hess, free, 0.0, ab, sc)
    _, info_ref = dpbtrf(ab.copy(order="F"), lower=1)
    assert info_ref > 0
    assert kernels.band_cholesky(ab.copy(order="F"), b) == info_ref
    with pytest.raises(ValueError, match="band"):
        compiled.band_cholesky(np.zeros((2 * b + 1, 9 * b), order="F"), b)


@pytest.mark.parametrize("name", ["se3", "se2", "rn"])
def test_solve_matches_the_reference_path(name, monkeypatch):
    """The whole direct solve with the kernels and with PLANNER_KERNELS=numpy agree."""
    problem = _problem(name, obstacles=False)
    a = planner.solve(problem, dt=0.05)
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    b = planner.solve(problem, dt=0.05)
    assert abs(a.cost - b.cost) < 1e-9 * b.cost
    t = np.linspace(0, 1.5, 101)
    assert np.max(np.abs(problem.space.difference(a.points(t), b.points(t)))) < 1e-8


# ---------------------------------------------------------------------------------------
# capabilities, signatures, threads, first use
# ---------------------------------------------------------------------------------------
def test_kernels_are_a_declared_capability():
    """Spaces declare ``kernel_id`` (inherited by subclasses: the Unicycle is an SE(2)),
    obstacles ``kernel_kind``; class names play no part."""

    class MySE3(planner.SE3):
        pass

    class Ball(planner.Sphere):
        pass

    class Cone(planner.Sphere):
        kernel_kind = None  # a subclass with another potential opts out

    assert compiled.supports_space(MySE3()) and compiled.kernel_id(MySE3()) == kernels.SE3
    assert compiled.kernel_id(planner.Unicycle(1.0, 0.5)) == kernels.SE2
    assert compiled.kernel_id(object()) is None
    p = paper_se3_problem()
    sub = planner.Problem(MySE3(), p.times, p.waypoints, p.v0, p.vT, sigma=p.sigma,
                          obstacles=[Ball(ob.center, ob.radius, ob.tau) for ob in p.obstacles])
    assert compiled.supports(sub)
    a, b = planner.solve(p, dt=0.02), planner.solve(sub, dt=0.02)
    assert "_kernel_constants" in vars(sub.space)  # built by the compiled path only
    assert abs(a.cost - b.cost) < 1e-12 * a.cost
    opt_out = planner.Problem(p.space, p.times, p.waypoints, p.v0, p.vT, sigma=p.sigma,
                              obstacles=[Cone(ob.center, ob.radius, ob.tau) for ob in p.obstacles])
    assert not compiled.supports(opt_out)


def test_one_signature_per_kernel_and_group():
    """Every call passes the declared argument types: after solves on every space no
    kernel holds a specialisation other than its declared ones."""
    for name in SPACES:
        planner.solve(_problem(name), dt=0.05)
    for name in kernels.SIGNATURES:
        disp = getattr(kernels, name)
        declared = {kernels.signature(kernels.SIGNATURES, name, g) for g in range(4)}
        assert disp.signatures and set(disp.signatures) <= declared, name


@pytest.mark.parametrize("name", ["se3", "so3"])
def test_results_do_not_depend_on_the_threads(name):
    """The chunks depend on the size only: one thread and two give the same bits."""
    problem = _problem(name)
    mesh = Mesh.build(problem.times, 0.002)
    X, V, A = _nodal(problem, mesh)
    out = []
    for n in (1, 2):
        with kernels.use_threads(n):
            ev = compiled.evaluate(problem, mesh, X, V, A, True, True, GAUSS_TAU, GAUSS_WEIGHTS)
            cl = compiled.clearance(problem, mesh, X, V, A, 8, ev.chart)
            lay = _Layout(problem, mesh)
            ab, s = np.empty((lay.bw, lay.N), order="F"), np.empty(lay.N)
            kernels.assemble_banded(ev.hessian.copy(), lay.free, 1e-3, ab, s)
            st = compiled.curve_states(problem.space, mesh, X, V, A, ev.chart, np.linspace(0, 1.5, 3001))
            out.append((ev.cost, ev.gradient.copy(), ev.hessian.copy(), cl, ab, s) + st)
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


def test_concurrent_solves_from_python_threads():
    """Several Python threads solving at once (as solve_many's threads do) get the same
    trajectories as one after the other; a call that finds the helper threads busy runs
    on its own thread."""
    import concurrent.futures

    def solve(p):
        with kernels.use_threads(2):  # forced: every call tries to use the helper threads
            return planner.solve(p, dt=0.004).cost

    problems = [_problem(name) for name in ("se3", "se2", "rn", "so3")] * 2  # equal sizes too
    ref = [planner.solve(p, dt=0.004).cost for p in problems]
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        got = list(pool.map(solve, problems))
    assert got == ref


def test_thread_count_policy(monkeypatch):
    assert kernels.thread_count(0.5 * kernels.PARALLEL_MIN_US) == 1
    with kernels.use_threads(2):
        assert kernels.thread_count(1.0) == 2
        with kernels.use_threads(None):
            assert kernels.thread_count(1.0) == 1
    assert kernels.thread_count(1e9, threads=3) == 3
    monkeypatch.setattr(kernels, "idle_cores", lambda: 1)  # another process on the other core
    assert kernels.thread_count(1e9) == 1
    monkeypatch.setattr(kernels, "idle_cores", lambda: 64)
    assert kernels.thread_count(1e9) == kernels.max_threads()
    monkeypatch.setenv("PLANNER_THREADS", "1")
    assert kernels.max_threads() == 1 and kernels.thread_count(1e9) == 1
    assert kernels.chunk_count(187, 16) == 11 and kernels.chunk_count(10**6, 16) == 64
    assert kernels.chunk_count(3, 16) == 1


def test_first_use_is_announced(monkeypatch, capsys, caplog):
    """A kernel missing from the disk cache is compiled with one line on stderr (finished
    by its time, or followed by progress on the planner.kernels logger when that logs at
    INFO); one compiled already is not announced again."""
    import logging
    import sys
    import types as pytypes

    import numba

    mod = pytypes.ModuleType("planner_test_fake_kernels")
    mod.SIGNATURES = {"grad": kernels.SIGNATURES["assemble_gradient"],
                      "grad2": kernels.SIGNATURES["assemble_gradient"]}
    mod.grad = numba.njit(kernels.assemble_gradient.py_func)  # uncached: never in the disk cache
    mod.grad2 = numba.njit(kernels.assemble_gradient.py_func)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    assert kernels.prepare({f"{mod.__name__}:grad": 0.1}, kernels.SE3, "the fake kernels") is True
    err = capsys.readouterr().err
    assert err.startswith("planner: compiling the fake kernels (first use only") and err.count("\n") == 1
    assert " done in " in err
    assert kernels.prepare({f"{mod.__name__}:grad": 0.1}, kernels.SE3, "the fake kernels") is False
    assert capsys.readouterr().err == ""
    caplog.set_level(logging.INFO, logger="planner.kernels")
    assert kernels.prepare({f"{mod.__name__}:grad2": 0.1}, kernels.SE3, "the other kernels") is True
    assert capsys.readouterr().err.startswith("planner: compiling the other kernels")
    messages = [r.getMessage() for r in caplog.records]
    assert any("compiled grad2@3 (1/1)" in m for m in messages)
    assert any(m.startswith("compiled the other kernels in") for m in messages)


def test_helper_process_fills_the_disk_cache(tmp_path, monkeypatch):
    """The helper process of a first use compiles its share into numba's disk cache."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    proc = kernels._start_child(["planner.kernels:assemble_gradient@3"])
    assert proc is not None and proc.wait(timeout=300) == 0
    assert list(tmp_path.rglob("kernels.assemble_gradient-*.nbi"))


def _autogroup_nice(pid: int) -> int | None:
    """The nice value of process ``pid``'s scheduling autogroup; None where autogroup is
    off or the kernel has none."""
    try:
        with open("/proc/sys/kernel/sched_autogroup_enabled") as f:
            if f.read().strip() != "1":
                return None
        with open(f"/proc/{pid}/autogroup") as f:
            return int(f.read().split("nice")[1])
    except (OSError, IndexError, ValueError):
        return None


def _poll(procs, ready, timeout: float):
    """Poll until ready(proc) holds for every running process (or timeout [s])."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if all(p.poll() is None and ready(p) for p in procs):
            return True
        time.sleep(0.02)
    return False


def test_background_build_processes_yield_the_cpu(tmp_path, monkeypatch):
    """A background build's process (detached: a session of its own) runs at nice + 10,
    and where Linux schedules by session (autogroup) its session's group is niced too:
    else it would get as much CPU as the user's whole session (benchmarks/bench_build_yield.py:
    8 build processes made a foreground loop 4.6× slower on 2 cores)."""
    if not hasattr(os, "getpriority"):
        pytest.skip("no process priorities here")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    base = os.getpriority(os.PRIO_PROCESS, 0)
    procs = [kernels._start_child([f"planner.kernels:{k}@3"], detached=True)
             for k in ("assemble_gradient", "band_solve")]  # two at once, as start_build starts them
    assert all(p is not None for p in procs)
    try:
        assert _poll(procs, lambda p: os.getpriority(os.PRIO_PROCESS, p.pid) == min(base + 10, 19), 30)
        if _autogroup_nice(procs[0].pid) is not None:
            assert _poll(procs, lambda p: _autogroup_nice(p.pid) == 10, 30), [_autogroup_nice(p.pid) for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=60)


def _without_sys_admin():  # pragma: no cover - runs in the child before exec
    """Drop CAP_SYS_ADMIN from the capability bounding set (prctl PR_CAPBSET_DROP): a root
    process then execs without it, as an ordinary user's would run."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(24, 21, 0, 0, 0)


def test_autogroup_nice_is_retried_past_the_kernels_rate_limit():
    """Without CAP_SYS_ADMIN the kernel takes one autogroup nice write per 100 ms system
    wide (EAGAIN for the others): six build preambles started at once, as the suite's
    builds start, all end up niced (the preamble retries in a thread)."""
    if _autogroup_nice(os.getpid()) is None and _autogroup_nice(1) is None:
        pytest.skip("no autogroup scheduling here")
    code = "import os, time\n" + kernels.YIELD_CODE + "time.sleep(30)\n"
    pre = _without_sys_admin if os.geteuid() == 0 else None
    procs = [subprocess.Popen([sys.executable, "-c", code], start_new_session=True, preexec_fn=pre)
             for _ in range(6)]
    try:
        if any(_has_sys_admin(p.pid) for p in procs):  # (the limit would not apply: nothing to test)
            pytest.skip("cannot drop CAP_SYS_ADMIN here")
        assert _poll(procs, lambda p: _autogroup_nice(p.pid) == 10, 20), [_autogroup_nice(p.pid) for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=10)


def _has_sys_admin(pid: int) -> bool:
    """Whether process ``pid`` has CAP_SYS_ADMIN (bit 21 of CapEff in /proc/<pid>/status)."""
    with open(f"/proc/{pid}/status") as f:
        eff = next(line for line in f if line.startswith("CapEff:"))
    return bool(int(eff.split()[1], 16) >> 21 & 1)
