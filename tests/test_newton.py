"""The Newton matrix (the second variation of the discrete energy) against finite
differences of the Galerkin gradient, on every group, with obstacles:

- at one quadrature point, exactly: the directional derivative of the gradient's density
  when the curve moves as x → x·Exp(εu), v → v + ε(u' + [v, u]), v' → v' + ε(u'' + [v', u] + [v, u'])
  (the solver's retraction at the point);
- for the whole discrete system in the solver's retraction (nodal data moved by
  :func:`planner.direct._retract_reference`): the variation field of the retracted curve
  is the Hermite field of the nodal step up to the interpolation error, so the agreement
  improves with the mesh (smooth steps);
- the matrix the solver factors is the symmetric part; at a converged solution it
  predicts the gradient's change as well as the whole second variation does.
"""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner import direct
from planner.discretisation import (Mesh, _evaluate_reference, _orientation_hessian, _sphere_terms,
                                    newton_point_matrices)


def _space(kind):
    if kind == "rn":
        return planner.Euclidean(3)
    if kind == "so3":
        return planner.SO3(np.array([[1.0, 0.1, 0.0], [0.1, 2.0, 0.2], [0.0, 0.2, 3.0]]))
    if kind == "se2":
        return planner.SE2(mass=1.3, inertia=0.7)
    return planner.SE3(pin.Inertia(1.3, np.array([0.02, -0.03, 0.01]), np.diag([0.2, 0.3, 0.4]) + 0.02))


def _problem(kind, sigma=0.7):
    space = _space(kind)
    if kind == "rn":
        W = [np.zeros(3), np.array([1.0, 1, 0]), np.array([2.0, 0, 1])]
    elif kind == "so3":
        W = [np.eye(3), pin.exp3(np.array([0.5, 0.2, 0.1])), pin.exp3(np.array([1.0, -0.3, 0.4]))]
    elif kind == "se2":
        W = [np.zeros(3), np.array([1.0, 1, 1.0]), np.array([2.0, 0, -0.5])]
    else:
        W = [np.eye(4), pin.SE3(pin.exp3(np.array([0.5, 0.2, 0.1])), np.array([1.0, 1, 0])).homogeneous,
             pin.SE3(pin.exp3(np.array([1.0, -0.3, 0.4])), np.array([2.0, 0, 1])).homogeneous]
    obs = []
    if space.position_dim:
        obs.append(planner.Sphere(np.r_[0.5, 1.5, 0.3][: space.position_dim], 0.3, 0.05))
        obs.append(planner.Sphere([1.6, 0.9, 0.2] if space.position_dim == 3 else [1.1, 0.2], 0.2, 0.03))
    if kind in ("so3", "se3"):
        obs.append(planner.ForbiddenOrientation(pin.exp3(np.array([0.2, 0.9, -0.5])), 0.02, 0.2))
    v0 = np.r_[1.0, 0, 0.3, 0.1, 0.2, 0.3][: space.dim]
    return planner.Problem(space, [0, 1, 2], W, v0, np.zeros(space.dim), sigma=sigma, obstacles=obs)


KINDS = ["rn", "so3", "se2", "se3"]


def _density(problem, x, v, a, phi):
    """r(φ) = ⟨𝕀w₂, φ'' + 2Γ_v φ' + A0 φ⟩ + σ⟨𝕀v, φ' + Γ_v φ⟩ + ½ dV·φ at one point (ω = 1)."""
    m = problem.space.metric
    n = v.size
    Gv = m.connection_matrix(v)
    A0 = m.connection_matrix(a) + Gv @ Gv + m.curvature_matrix_first(v)
    w2 = a + Gv @ v
    p0, p1, p2 = phi[:n], phi[n:2 * n], phi[2 * n:]
    r = (m.inertia @ w2) @ (p2 + 2 * Gv @ p1 + A0 @ p0) + problem.sigma * (m.inertia @ v) @ (p1 + Gv @ p0)
    dV, _ = _potential(problem, x, full=False)
    return r + 0.5 * dV @ p0 if dV is not None else r


def _potential(problem, x, full):
    """(dV, Hess V) of the problem's potentials at one point (whole Hessian along Exp if full)."""
    space = problem.space
    xs = x[None, None]
    sph = [ob for ob in problem.obstacles if isinstance(ob, planner.Sphere)]
    dV = HV = None
    if sph:
        _, _, dV, HV = _sphere_terms(space, xs, sph, np.ones((1, 1)), True, None, full=full)
    for ob in problem.obstacles:
        if isinstance(ob, planner.ForbiddenOrientation):
            d = ob.differential(space, xs)
            H = _orientation_hessian(space, ob, xs, ob.level(space, xs)) if full else ob.gauss_newton_hessian(space, xs)
            dV = d if dV is None else dV + d
            HV = H if HV is None else HV + H
    return (None, None) if dV is None else (dV[0, 0], HV[0, 0])


@pytest.mark.parametrize("kind", KINDS)
def test_second_variation_at_a_point(kind):
    problem = _problem(kind)
    space, m = problem.space, problem.space.metric
    n = space.dim
    rng = np.random.default_rng(5)
    # a point near the waypoints' geodesic, clear of the obstacles
    x = space.integrate(problem.waypoints[1], 0.05 * rng.normal(size=n))
    v, a = rng.normal(size=(2, n))
    u, phi = rng.normal(size=(2, 3 * n))
    Gv = m.connection_matrix(v)
    A0 = m.connection_matrix(a) + Gv @ Gv + m.curvature_matrix_first(v)
    dV, HV = _potential(problem, x, full=True)
    K = newton_point_matrices(m, problem.sigma, v, a, a + Gv @ v, Gv, A0, np.array(1.0), dV, HV, symmetric=False)
    u0, u1, u2 = u[:n], u[n:2 * n], u[2 * n:]
    e = 1e-6

    def moved(s):
        return (space.integrate(x, s * u0), v + s * (u1 + m.bracket(v, u0)),
                a + s * (u2 + m.bracket(a, u0) + m.bracket(v, u1)))

    fd = (_density(problem, *moved(e), phi) - _density(problem, *moved(-e), phi)) / (2 * e)
    assert phi @ K @ u == pytest.approx(fd, rel=1e-7, abs=1e-7)
    # (the solver factors its symmetric part; on Rⁿ K itself is symmetric)
    if kind == "rn":
        np.testing.assert_allclose(K, K.T, atol=1e-12 * np.max(np.abs(K)))


def _assembled(problem, mesh, local):
    """Global vector / matrix (no pinned unknowns) from per-interval blocks."""
    lay = direct._Layout(problem, mesh)
    b = lay.b
    if local.ndim == 2:
        out = np.zeros(lay.N)
        for k in range(local.shape[0]):
            out[k * b:k * b + 2 * b] += local[k]
    else:
        out = np.zeros((lay.N, lay.N))
        for k in range(local.shape[0]):
            out[k * b:k * b + 2 * b, k * b:k * b + 2 * b] += local[k]
    return out


def _gradient(problem, mesh, X, V, A):
    ev = _evaluate_reference(problem, mesh, X, V, A, True, False)
    assert ev.feasible
    return _assembled(problem, mesh, ev.gradient)


def _fd_error(problem, dt, X=None, V=None, A=None, symmetric=False, seed=0, smooth=True, free=False):
    """max |FD of the gradient in the retraction − H c| / max |FD| for a smooth step c
    (nodal values of a sinusoid and its derivatives), or a random one; ``free``: on the
    solver's unknowns only (the step and the rows of the pinned waypoint points and end
    velocities dropped, as the solver does)."""
    mesh = Mesh.build(problem.times, dt)
    if X is None:
        X, V, A = direct.geodesic_guess(problem, mesh, direct.internal_waypoints(problem))
    n = problem.space.dim
    rng = np.random.default_rng(seed)
    ev = _evaluate_reference(problem, mesh, X, V, A, True, False)
    H = _assembled(problem, mesh, ev.matrix_builder(symmetric=symmetric))
    t = mesh.knots[:, None]
    f, p = rng.normal(size=(2, n))
    c = np.stack([np.sin(f * t + p), f * np.cos(f * t + p), -f * f * np.sin(f * t + p)], axis=1).reshape(-1)
    if not smooth:
        c = rng.normal(size=c.size)
    mask = direct._Layout(problem, mesh).free if free else np.ones(c.size, dtype=bool)
    c = np.where(mask, c, 0.0)
    e = 1e-6 if not smooth else 1e-4  # (a smooth step changes the gradient little: less rounding)
    gp = _gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, c, e))
    gm = _gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, c, -e))
    fd = ((gp - gm) / (2 * e))[mask]
    return float(np.max(np.abs(fd - (H @ c)[mask])) / np.max(np.abs(fd)))


@pytest.mark.parametrize("kind", KINDS)
def test_second_variation_of_the_discrete_system(kind, monkeypatch):
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    problem = _problem(kind)
    if kind == "rn":  # the curve is linear in the nodal data: exact for any step
        errs = [_fd_error(problem, dt, smooth=False) for dt in (0.1, 0.05)]
        assert max(errs) < 1e-8, errs
    else:
        # the retracted curve's variation field is the Hermite field of the step up to
        # O(h²) (its derivatives to O(h)): the agreement improves with the mesh
        errs = [_fd_error(problem, dt) for dt in (0.1, 0.05, 0.025)]
        # measured: 2.0e-4, 5.3e-5, 1.4e-5 (SO(3)); 3.1e-4, 7.8e-5, 2.0e-5 (SE(2)); ×0.26 a halving
        assert errs[-1] < 3e-5 and all(b < 0.35 * a for a, b in zip(errs, errs[1:])), errs


@pytest.mark.parametrize("kind", KINDS)
def test_symmetric_part_at_the_solution(kind, monkeypatch):
    """At a converged solution, on the solver's unknowns, the symmetric matrix predicts the
    gradient's change in the retraction as well as the whole second variation does (the
    antisymmetric part ½ dJ[[u, φ]] vanishes with the residual there; on the pinned rows
    the residual is the waypoints' reaction and it does not)."""
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    problem = _problem(kind)
    traj = planner.solve(problem, method="direct", dt=0.05)
    assert traj.mesh.num_intervals == Mesh.build(problem.times, 0.05).num_intervals  # not refined
    X, V, A = traj.X, traj.V, traj.A
    sym = _fd_error(problem, 0.05, X, V, A, symmetric=True, free=True)
    full = _fd_error(problem, 0.05, X, V, A, symmetric=False, free=True)
    # (the rest: the retraction's field is the step's Hermite field to O(h²), the step being
    # zero at the pinned knots is not smooth there)
    assert full < 2e-3 and sym <= 1.01 * full + 1e-9, (sym, full)


@pytest.mark.parametrize("kind", KINDS)
def test_kept_gauss_newton_matrix_is_newton_less_its_correction(kind, monkeypatch):
    """A Newton evaluation keeps the Gauss–Newton matrix of its point (the solver's
    fallback, no second evaluation): the same as a Gauss–Newton evaluation's, and the
    Newton correction (the Newton matrix less it) is what makes the finite differences of
    the gradient agree (the Gauss–Newton matrix alone misses them off Rⁿ)."""
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    problem = _problem(kind)
    mesh = Mesh.build(problem.times, 0.025)
    X, V, A = direct.geodesic_guess(problem, mesh, direct.internal_waypoints(problem))
    ev = _evaluate_reference(problem, mesh, X, V, A, True, "newton")
    gn = _evaluate_reference(problem, mesh, X, V, A, True, "gauss-newton")
    kept = ev.gauss_newton()
    np.testing.assert_allclose(kept, gn.hessian, rtol=0, atol=1e-13 * np.max(np.abs(gn.hessian)))
    n = problem.space.dim
    rng = np.random.default_rng(0)
    t = mesh.knots[:, None]
    f, p = rng.normal(size=(2, n))
    c = np.stack([np.sin(f * t + p), f * np.cos(f * t + p), -f * f * np.sin(f * t + p)], axis=1).reshape(-1)
    e = 1e-4
    fd = (_gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, c, e))
          - _gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, c, -e))) / (2 * e)

    def err(H):
        return float(np.max(np.abs(fd - _assembled(problem, mesh, H) @ c)) / np.max(np.abs(fd)))

    # the whole second variation (what the finite differences measure) is the kept matrix
    # plus the correction and the antisymmetric part
    whole = ev.matrix_builder(symmetric=False)
    newton, gauss = err(whole), err(kept)
    assert newton < 3e-5 and gauss > 30 * newton, (gauss, newton)
    corr = ev.hessian - kept  # the Newton correction: symmetric, and not small
    np.testing.assert_allclose(corr, np.swapaxes(corr, -1, -2), rtol=0, atol=1e-12 * np.max(np.abs(ev.hessian)))
    # (on Rⁿ only the spheres' terms beyond their PSD part)
    assert np.max(np.abs(corr)) > (1e-9 if kind == "rn" else 1e-3) * np.max(np.abs(ev.hessian))


@pytest.mark.parametrize("kind", KINDS)
def test_corrected_step_solves_the_retracted_newton_system(kind, monkeypatch):
    """The defect correction (:func:`planner.direct._corrected_step`) makes the step solve
    the linearised system of the retraction, g + J c = 0 (J c: central differences of the
    gradient along c), far better than the plain step: the plain step −H⁻¹g is off by the
    matrix's O(h²) interpolation error (off Rⁿ), the corrected one by about the square of
    that relative error plus the forward difference's rounding (measured ratios ~3e-3 to
    6e-3; the test asks for < 0.05)."""
    from scipy.linalg.lapack import dpbtrf, dpbtrs

    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    problem = _problem(kind)
    mesh = Mesh.build(problem.times, 0.1)
    X, V, A = direct.geodesic_guess(problem, mesh, direct.internal_waypoints(problem))
    X, V, A, _ = direct.gauss_newton(problem, mesh, X, V, A, max_iter=2)
    lay = direct._Layout(problem, mesh)
    ev = _evaluate_reference(problem, mesh, X, V, A, True, "newton")
    g, ab, sc = direct._assemble(ev, lay, 0.0)
    cb, info = dpbtrf(ab, lower=1)
    assert info == 0
    c = sc * dpbtrs(cb, -sc * g, lower=1)[0]
    cc, q = direct._corrected_step(problem, mesh, lay, X, V, A, g, c, cb, sc)

    def defect(s):
        e = 1e-5 / np.max(np.abs(s))
        gp = _gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, s, e))
        gm = _gradient(problem, mesh, *direct._retract_reference(problem.space, X, V, A, s, -e))
        return float(np.max(np.abs((g + (gp - gm) / (2 * e))[lay.free])) / np.max(np.abs(g[lay.free])))

    plain, corrected = defect(c), defect(cc)
    if kind == "rn":  # the curve is linear in the nodal data: H is the Jacobian
        # (the correction is the forward difference's error: harmless)
        assert plain < 1e-6 and corrected < 1e-4 and q < 1e-6, (plain, corrected, q)
    else:
        # measured (h = 0.1): plain 1.2e-4 (SO(3)), 9.8e-4 (SE(2)), 2.0e-4 (SE(3)); corrected
        # 3.7e-7, 6.2e-6, 4.0e-6 (the forward difference's rounding is most of it on SE(3))
        assert plain > 5e-5 and corrected < 0.05 * plain, (plain, corrected)
        assert q == pytest.approx(np.max(np.abs(cc - c)) / np.max(np.abs(c)))


def _levels(problem, dt):
    """(label, iterations, |g| history) of each level of a direct solve."""
    rows = []
    orig = direct._gauss_newton

    def rec(*a, **k):
        out = orig(*a, **k)
        rows.append((out[3].method, out[3].iterations, out[3].notes["gnorms"]))
        return out

    direct._gauss_newton = rec
    try:
        planner.solve(problem, method="direct", dt=dt)
    finally:
        direct._gauss_newton = orig
    return rows


@pytest.mark.parametrize("name", ["se3_two_spheres", "planar_body", "so3_forbidden"])
def test_paper_examples_levels_iterations(name):
    """Issue 17's target, default settings, dt = 0.01: ≤ 5 iterations on every level of the
    paper SE(3) example and the planar body; on the SO(3) example on its free and fine
    levels (its coarse level takes 10, not met). The obstacle-free levels stop at the
    coarse levels' tolerance (before: 8 iterations on the SO(3) and planar free levels)."""
    rows = _levels(planner.bundled(name).problem, 0.01)
    for label, its, _ in rows:
        if not (name == "so3_forbidden" and label == "direct/coarse"):
            assert its <= 5, rows
    assert any(label == "direct/free" for label, _, _ in rows) == (name != "se3_two_spheres")


@pytest.mark.parametrize("name", ["se3_two_spheres", "se3_hector", "planar_body"])
def test_corrected_newton_levels_converge_in_five_iterations(name, monkeypatch):
    """With the defect correction (``PLANNER_NEWTON=corrected``): ≤ 5
    iterations on every level at dt = 0.01, hector's coarse level included, and on the SE(3)
    coarse levels, which end with Newton steps, a last |g| contraction below 1e-2 (without
    it the Newton tails contract linearly, ×0.05–0.07 per step: hector's coarse level
    0.22 → 1.2e-2 → 8.6e-4 in 6 iterations; corrected 12 → 0.22 → 1.1e-4 in 5)."""
    monkeypatch.setenv("PLANNER_NEWTON", "corrected")
    rows = _levels(planner.bundled(name).problem, 0.01)
    assert all(its <= 5 for _, its, _ in rows), rows
    for label, its, gn in rows:
        if label.endswith("coarse") and name.startswith("se3"):
            # (uncorrected: paper 0.90 → 1.6e-2, hector 1.2e-2 → 8.6e-4; corrected 1.8e-3 →
            # 4.5e-6, 0.22 → 1.1e-4)
            assert gn[-1] < 1e-2 * gn[-2] and gn[-1] < 1e-3, (label, gn)


def _first_matrices(problem, dt):
    """{intervals: kind of the first matrix evaluated on that mesh} of a direct solve."""
    first = {}
    orig = direct._evaluate

    def counted(pb, mesh, X, V, A, gradient, hessian, *a, **k):
        if hessian:
            first.setdefault(mesh.num_intervals, hessian if isinstance(hessian, str) else "newton")
        return orig(pb, mesh, X, V, A, gradient, hessian, *a, **k)

    direct._evaluate = counted
    try:
        traj = planner.solve(problem, method="direct", dt=dt)
    finally:
        direct._evaluate = orig
    return first, traj


def test_finer_levels_start_with_newton_where_gauss_newton_proved_slow():
    """SO(3)'s coarse level sees Gauss–Newton's full steps contract slowly near its
    solution (the forbidden orientation's second-order terms, which Gauss–Newton omits): the
    fine level (dt = 0.01, 300 intervals) starts with Newton's matrix and takes 2 iterations
    (before: Gauss–Newton first, 5 iterations, 1 Gauss–Newton + 2 Newton matrices + 3
    gradients; at dt = 0.001 the same on both finer levels, benchmarks/results/newton.md).
    Same J. (≤ 3: iteration counts may differ by one between the kernels and their twins.)"""
    pb = planner.bundled("so3_forbidden").problem
    first, traj = _first_matrices(pb, 0.01)
    rows = _levels(pb, 0.01)
    assert first[max(first)] == "newton", first
    assert first[min(first)] == "gauss-newton", first  # the coarse level itself: by its size
    assert rows[-1][0] == "direct" and rows[-1][1] <= 3, rows
    assert traj.info.notes["gnorms"][-1] < 1e-6
    assert traj.cost == pytest.approx(23.339578292, rel=1e-9)


def test_fast_gauss_newton_keeps_the_fine_level_on_gauss_newton():
    """The paper SE(3) example: Gauss–Newton contracts fast near the coarse solution (its
    slow steps are the global phase), so the fine level keeps the cheaper Gauss–Newton
    matrix and its 2 iterations."""
    first, traj = _first_matrices(planner.bundled("se3_two_spheres").problem, 0.01)
    assert first[max(first)] == "gauss-newton", first
    assert traj.info.iterations == 2
