"""The numpy reference twin of the unicycle shooting kernels
(:mod:`planner.constraint.shooting_reference`) against the compiled kernels of
:mod:`planner.constraint.shooting`: the vector field, RK4 with and without a grid, the flows
and their central-difference Jacobians, the dense output, and a whole shooting solve run on
the twins.

Tolerances. The twin performs the compiled kernels' operations in the same order, so they
can differ only by the last bits of cos/sin (numpy's against libm's) and their propagation
through ≤ a few hundred RK4 steps of a smooth flow: for states and flows we allow
1e-12·(1 + |·|max) per interval (in practice they agree bitwise). A central difference
(Φ(y + e) − Φ(y − e)) / (2e) amplifies an error δ of each flow by 1/(2e): if both flows
are within δ of the compiled ones, the quotient is within 2δ/(2e) = δ/e, plus the rounding
of the subtraction and the division (≤ 2 ulp of the quotient). We check dPhi against this
bound twice: with the a-priori δ = 1e-12·(1 + |Φ_j|max), i.e. δ/e = 1e-6·(1 + |Φ_j|max) /
(1 + |y_i|) for eps = 1e-6, and with δ the measured twin-vs-compiled difference of the
perturbed flows themselves (much tighter: it pins the same perturbation e = eps·(1 + |y_i|)).
"""

import ast
import pathlib

import numpy as np
import pytest

import planner
from planner.constraint import shooting as cs
from planner.constraint import shooting_reference as ref
from planner.constraint.transcription import knot_before

N = cs.NSTATE
EPS = 1e-6
ULP = np.finfo(float).eps


def make_problem(rng, n_disks, moving, sig):
    """(m, Jz, σ, centres, velocities, ρ², τ) with disks near the origin."""
    cen = np.ascontiguousarray(rng.uniform(-0.5, 0.5, (n_disks, 2)))
    vel = np.ascontiguousarray(rng.uniform(-0.3, 0.3, (n_disks, 2)) if moving else np.zeros((n_disks, 2)))
    r2 = rng.uniform(0.2, 0.5, n_disks) ** 2
    taus = rng.uniform(0.1, 2.0, n_disks)
    return (float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.3, 2.0)), sig, cen, vel, r2, taus)


def make_states(rng, n):
    """n random states with positions 2.5–3.5 m from the origin (clear of every disk over
    the intervals' few tenths of a second)."""
    Y = rng.normal(size=(n, N))
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = rng.uniform(2.5, 3.5, n)
    Y[:, 0], Y[:, 1] = rad * np.cos(ang), rad * np.sin(ang)
    Y[:, 9] *= 3.0
    return Y


def make_intervals(rng, J):
    """Starts [s since T_0] and durations of J intervals (not all alike, not contiguous)."""
    return np.ascontiguousarray(rng.uniform(0.0, 2.0, J)), np.ascontiguousarray(rng.uniform(0.03, 0.3, J))


CASES = [  # (disks, moving, σ, intervals, steps)
    (0, False, 0.0, 1, 5),
    (2, False, 0.0, 1, 40),
    (2, False, 0.5, 5, 17),
    (3, True, 0.5, 4, 30),
    (1, True, 0.0, 6, 8),
    (4, True, 1.2, 1, 60),
    (2, True, 0.3, 9, 2),
]
IDS = [f"{d}disks{'-moving' if mv else ''}-sig{s}-J{J}-steps{st}" for d, mv, s, J, st in CASES]


def _scale(A):
    """1 + the largest |entry| of each leading row (interval), broadcastable to A."""
    return 1.0 + np.max(np.abs(A.reshape(A.shape[0], -1)), axis=1).reshape((-1,) + (1,) * (A.ndim - 1))


def _close(a, b, rel=1e-12):
    assert a.shape == b.shape and np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    assert np.all(np.abs(a - b) <= rel * _scale(b)), float(np.max(np.abs(a - b) / _scale(b)))


def test_the_module_does_not_import_numba():
    tree = ast.parse(pathlib.Path(ref.__file__).read_text())
    names = [a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names]
    names += [node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    assert names and not any("numba" in n for n in names)
    # nothing of the planner either: the shooting module imports it
    assert not any(n.startswith("planner") for n in names)
    assert all(node.level == 0 for node in ast.walk(tree) if isinstance(node, ast.ImportFrom))
    assert ref.NSTATE == cs.NSTATE


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_vector_field(case):
    n_disks, moving, sig, _, _ = case
    rng = np.random.default_rng(100 + CASES.index(case))
    pb = make_problem(rng, n_disks, moving, sig)
    Y = make_states(rng, 12)
    t = rng.uniform(0.0, 3.0, 12)  # one time per row
    want = np.empty_like(Y)
    want0 = np.empty_like(Y)
    for i in range(12):
        cs._rhs_t(Y[i], t[i], *pb, want[i])
        cs._rhs(Y[i], *pb[:4], *pb[5:], want0[i])
    _close(ref.rhs(Y, t, *pb), want)
    _close(ref.rhs(Y.reshape(3, 4, N), t.reshape(3, 4), *pb), want.reshape(3, 4, N))  # any leading shape
    _close(ref.rhs(Y[3], t[3], *pb), want[3])  # one state
    still = pb[:4] + (np.zeros_like(pb[4]),) + pb[5:]
    _close(ref.rhs(Y, np.zeros(12), *still), want0)  # static disks: the compiled _rhs
    if moving and n_disks:
        assert not np.allclose(want, want0)  # the disks' motion enters the field


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_rk4_and_the_stored_grid(case):
    """The vectorised ``grids`` against the compiled ``_rk4`` with a grid (as
    ShootingTrajectory fills it one interval at a time)."""
    n_disks, moving, sig, J, steps = case
    rng = np.random.default_rng(200 + CASES.index(case))
    pb = make_problem(rng, n_disks, moving, sig)
    Y = make_states(rng, J + 1)
    starts, dur = make_intervals(rng, J)
    h = dur / steps
    want = np.empty((J, steps + 1, N))
    yw = Y.copy()
    for j in range(J):
        cs._rk4(yw[j], starts[j], h[j], steps, *pb, want[j])
    assert np.array_equal(want[:, -1], yw[:J]) and np.array_equal(want[:, 0], Y[:J])
    Yc = Y.copy()
    allg = np.empty_like(want)
    ref.grids(Yc, starts, h, steps, *pb, allg)
    assert np.array_equal(Yc, Y)  # grids leaves its input alone
    _close(allg, want)
    # the vectorised rk4 stepping all rows together, each with its own start and step
    Z = Y[:J].copy()
    ref.rk4(Z, starts, h, steps, *pb)
    _close(Z, want[:, -1])


@pytest.mark.parametrize("jac", [True, False], ids=["jac", "nojac"])
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_flows(case, jac):
    n_disks, moving, sig, J, steps = case
    rng = np.random.default_rng(300 + CASES.index(case))
    pb = make_problem(rng, n_disks, moving, sig)
    Y0 = make_states(rng, J)
    starts, dur = make_intervals(rng, J)
    Pc, Dc = np.empty((J, N)), np.full((J, N, N), np.nan)
    Pr, Dr = np.empty((J, N)), np.full((J, N, N), np.nan)
    cs.flows(Y0, starts, dur, steps, *pb, jac, EPS, Pc, Dc)
    ref.flows(Y0, starts, dur, steps, *pb, jac, EPS, Pr, Dr)
    _close(Pr, Pc)
    assert not np.allclose(Pr, Y0)  # it moved
    if not jac:
        assert np.all(np.isnan(Dr))  # dPhi untouched, as compiled
        return
    assert np.all(np.isfinite(Dc)) and np.all(np.isfinite(Dr))
    e = EPS * (1.0 + np.abs(Y0))  # (J, 10): column i's perturbation
    err = np.abs(Dr - Dc)
    # a priori: each perturbed flow within δ = 1e-12·(1 + |Φ_j|) ⇒ dPhi within δ/e + 2 ulp
    bound = 1e-12 * _scale(Pc)[:, :, None] / e[:, None, :] + 2 * ULP * np.abs(Dc)
    assert np.all(err <= bound)
    # measured: δ = the twin's error on the perturbed flows themselves (rows y ± e_i)
    idx = np.arange(N)
    Yp = np.repeat(Y0[:, None], N, axis=1)
    Ym = Yp.copy()
    Yp[:, idx, idx] = Y0 + e
    Ym[:, idx, idx] = Y0 - e
    Yq = np.concatenate([Yp, Ym], axis=1).reshape(-1, N)  # (J·20, 10)
    sq, dq = np.repeat(starts, 2 * N), np.repeat(dur, 2 * N)
    Qc, Qr = np.empty_like(Yq), np.empty_like(Yq)
    cs.flows(Yq, sq, dq, steps, *pb, False, EPS, Qc, np.empty((0, N, N)))
    ref.flows(Yq, sq, dq, steps, *pb, False, EPS, Qr, np.empty((0, N, N)))
    delta = np.max(np.abs(Qr - Qc).reshape(J, 2 * N * N), axis=1)  # (J,)
    assert np.all(err <= delta[:, None, None] / e[:, None, :] + 2 * ULP * np.abs(Dc))
    # and the same quotient from those flows: the same perturbation e = eps·(1 + |y_i|)
    Q = Qr.reshape(J, 2, N, N)
    manual = np.swapaxes(Q[:, 0] - Q[:, 1], 1, 2) / (2.0 * e[:, None, :])
    assert np.all(np.abs(Dr - manual) <= 2 * ULP * np.abs(manual))
    # dPhi is the flow's Jacobian: a directional derivative with another step
    v = rng.normal(size=(J, N))
    d = 1e-4
    Fp, Fm = np.empty((J, N)), np.empty((J, N))
    ref.flows(Y0 + d * v, starts, dur, steps, *pb, False, EPS, Fp, None)
    ref.flows(Y0 - d * v, starts, dur, steps, *pb, False, EPS, Fm, None)
    dir_ = (Fp - Fm) / (2 * d)
    assert np.allclose(np.einsum("jai,ji->ja", Dr, v), dir_, rtol=1e-5, atol=1e-5 * np.max(np.abs(dir_)))


def _grid(rng, pb, J, steps):
    """A stored grid as ShootingTrajectory makes it: contiguous intervals from knots."""
    t_ref = float(rng.uniform(-1.0, 1.0))
    knots = t_ref + np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.3, J))])
    h = np.diff(knots) / steps
    Y = make_states(rng, J + 1)
    grid = np.empty((J, steps + 1, N))
    for j in range(J):
        cs._rk4(Y[j].copy(), knots[j] - t_ref, h[j], steps, *pb, grid[j])
    return grid, knots, h, t_ref


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_dense(case):
    n_disks, moving, sig, J, steps = case
    rng = np.random.default_rng(400 + CASES.index(case))
    pb = make_problem(rng, n_disks, moving, sig)
    grid, knots, h, t_ref = _grid(rng, pb, J, steps)
    gridpts = (knots[:-1, None] + np.arange(steps + 1) * h[:, None]).reshape(-1)
    t = np.concatenate([
        rng.uniform(knots[0], knots[-1], 40),  # random times
        knots,  # the knots, both ends included
        gridpts[:: max(1, gridpts.size // 15)],  # some grid points
        [knots[0] - 0.01, knots[-1] + 0.01],  # a little outside: extrapolated, as compiled
    ])
    t = np.ascontiguousarray(rng.permutation(t))
    oc, dc = np.empty((t.size, N)), np.empty((t.size, N))
    orf, drf = np.empty((t.size, N)), np.empty((t.size, N))
    cs.dense(grid, knots, h, t, t_ref, *pb, oc, dc)
    ref.dense(grid, knots, h, t, t_ref, *pb, orf, drf)
    _close(orf, oc)
    _close(drf, dc)
    # at each knot but the last the state is the grid's first point (a step of length 0)
    at = [int(np.nonzero(t == k)[0][0]) for k in knots[:-1]]
    assert np.array_equal(orf[at], grid[:, 0])
    # the last knot: one step from the last interval's last-but-one point, ≈ its last point
    last = int(np.nonzero(t == knots[-1])[0][0])
    assert np.allclose(orf[last], grid[-1, -1], rtol=0, atol=1e-12 * (1 + np.max(np.abs(grid[-1, -1]))))
    # dout is the vector field at (out, t)
    _close(drf, ref.rhs(orf, t - t_ref, *pb))


def test_knot_before():
    rng = np.random.default_rng(5)
    knots = np.cumsum(rng.uniform(0.1, 1.0, 8))
    x = np.concatenate([rng.uniform(knots[0] - 1, knots[-1] + 1, 50), knots, [np.nan, -np.inf, np.inf]])
    want = np.array([knot_before(knots, xi) for xi in x])
    got = ref.knot_before(knots, x)
    assert np.array_equal(got, want)
    assert np.array_equal(got[:-3], np.searchsorted(knots, x[:-3], "right") - 1)


@pytest.fixture(scope="module")
def bundled():
    scene = planner.bundled("unicycle")
    return scene.problem, scene.solve()


def test_a_shooting_solve_on_the_twins_matches_the_compiled_one(bundled, monkeypatch):
    """The bundled unicycle's shooting solve on the twins (PLANNER_KERNELS=numpy: no
    compiled shooting kernel may be called) gives the compiled solve's extremal."""
    problem, direct = bundled
    compiled = planner.solve(problem, method="shooting", guess=direct)

    def forbidden(*a):
        raise AssertionError("a compiled shooting kernel was called")

    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    for name in ("flows", "_rk4", "dense"):
        monkeypatch.setattr(cs, name, forbidden)
    twin = planner.solve(problem, method="shooting", guess=direct)
    # the Newton iteration stops at a defect of the flows' rounding level: on paths that
    # differ by rounding it may take one iteration more or fewer
    assert twin.info.converged and abs(twin.info.iterations - compiled.info.iterations) <= 1
    assert twin.info.notes["shooting_intervals"] == compiled.info.notes["shooting_intervals"]
    scale = 1.0 + np.max(np.abs(compiled.Y))
    assert np.max(np.abs(twin.Y - compiled.Y)) <= 1e-10 * scale
    assert np.max(np.abs(twin.grid - compiled.grid)) <= 1e-10 * scale
    assert twin.cost == pytest.approx(compiled.cost, rel=1e-12)
    t = np.linspace(twin.t0, twin.tf, 301)
    assert np.max(np.abs(twin.points(t) - compiled.points(t))) <= 1e-10 * scale
