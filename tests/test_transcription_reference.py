"""The numpy reference of the constrained-transcription kernels
(:mod:`planner.constraint.transcription_reference`) against the compiled kernels: every
output, on the bundled unicycle problem and variants of it (σ, disks, a moving disk,
perturbed unknowns, an infeasible curve), levels 0, 1, 2."""

import ast

import numpy as np
import pytest

import planner
from planner.constraint import transcription as tr
from planner.constraint import transcription_reference as ref
from planner.constraint.solve import _with_obstacles
from planner.constraint.transcription import GTAU, GW, NL, Layout

# Not bitwise: the twin sums over Gauss nodes and data in another order (matrix products)
# than the compiled loops, so the outputs agree to rounding, relative to each array's size.
RTOL = 1e-12
SENTINEL = 7.25  # rows a kernel leaves unwritten keep it (the same in both)


@pytest.fixture(scope="module")
def solved():
    """The bundled unicycle problem and its solution's unknowns on the dt 0.05 mesh."""
    pr = planner.bundled("unicycle").problem
    traj = planner.solve(pr, dt=0.05)
    return pr, traj.layout.mesh, np.asarray(traj.z, float)


def _problem(pr, sigma, obstacles):
    out = _with_obstacles(pr, obstacles)
    out.sigma = sigma
    return out


DISKS = ("none", "one", "bundled", "moving")


def _disks(pr, name):
    """No disk, one of the scenario's, its two, its two and a moving one."""
    return {"none": [], "one": [pr.obstacles[0]], "bundled": list(pr.obstacles),
            "moving": list(pr.obstacles) + [planner.Sphere([4.6, 0.5], 0.4, 0.8, velocity=[-0.3, 0.5])]}[name]


def _run(kernel, lay, z, level, mu):
    """The kernel called as :func:`transcription.evaluate` calls it, outputs pre-filled."""
    M, nob = lay.M, lay.taus.size
    n = M if level > 0 else 1
    out = [np.full(s, SENTINEL) for s in ((M, 2 + nob), (M, 3), (n, NL), (n, NL, NL), (n, 3, NL))]
    ok = kernel(lay.local(z), lay.h, lay.B0, lay.B1, lay.IB, lay.IB1, lay.Aint, GW, lay.mass, lay.inertia,
                lay.sigma, lay.node_centers, lay.r2, lay.taus, int(level), np.ascontiguousarray(mu), *out)
    return ok, out


def _rel(a, b, scale=None):
    """max |a − b| / max |a| over the finite entries; the inf entries must coincide."""
    assert np.array_equal(np.isinf(a), np.isinf(b)) and not np.isnan(a).any() and not np.isnan(b).any()
    fin = np.isfinite(a)
    if not fin.any():
        return 0.0
    s = np.max(np.abs(a[fin])) if scale is None else scale
    return float(np.max(np.abs(a[fin] - b[fin])) / s)


def _compare(lay, z, level, mu):
    ok_c, out_c = _run(tr.evaluate_kernel, lay, z, level, mu)
    ok_r, out_r = _run(ref.evaluate_kernel, lay, z, level, mu)
    assert isinstance(ok_r, bool) and ok_r == bool(ok_c)
    # the defects cancel pose differences: their rounding is relative to the poses
    X = lay.unpack(z)[0]
    scales = [None, max(np.max(np.abs(out_c[1])), np.max(np.abs(X))), None, None, None]
    rel = {}
    for name, a, b, sc in zip(("terms", "cons", "grad", "H", "Gj"), out_c, out_r, scales):
        rel[name] = _rel(a, b, sc)
        assert rel[name] < RTOL, (name, rel[name])
    for name, a, b in zip(("grad", "H", "Gj"), out_c[2:], out_r[2:]):  # and interval by interval
        ax = tuple(range(1, a.ndim))
        row = np.max(np.abs(a - b), axis=ax) / np.maximum(np.max(np.abs(a), axis=ax), 1e-300)
        assert np.max(row) < RTOL, (name, np.max(row))
    return bool(ok_c), out_c, rel


@pytest.mark.parametrize("disks", DISKS)
@pytest.mark.parametrize("sigma", [0.0, 0.5])
@pytest.mark.parametrize("perturb", [0.0, 1e-3])
def test_evaluate_kernel_matches_the_compiled_one(solved, disks, sigma, perturb):
    pr, mesh, z0 = solved
    p = _problem(pr, sigma, _disks(pr, disks))
    lay = Layout(p, mesh)
    rng = np.random.default_rng([DISKS.index(disks), int(10 * sigma), int(1e4 * perturb)])
    z = z0 + perturb * rng.normal(size=z0.shape)  # (the solution grazes the disks: small)
    if disks == "moving":  # the centres differ per Gauss node
        nc = lay.node_centers[:, :, -1]
        assert np.ptp(nc[:, :, 0]) > 0.5 and np.all(np.ptp(nc, axis=1) > 0)
    for level in (0, 1, 2):
        mu = rng.normal(size=(lay.M, 3)) * (10.0 if level == 2 else 1.0)
        ok, out, rel = _compare(lay, z, level, mu)
        assert ok  # the feasible cases: every row of every output written and compared
        terms, cons, grad, H, Gj = out
        assert np.all(np.isfinite(terms)) and terms.shape == (lay.M, 2 + len(p.obstacles))
        assert (terms[:, 1].max() > 0) == (sigma > 0)
        if p.obstacles:
            assert np.all(terms[:, 2:] > 0)
        if level > 0:
            assert np.all(np.isfinite(H)) and np.abs(H).max() > 0 and np.abs(grad).max() > 0
            assert np.allclose(H, H.transpose(0, 2, 1), rtol=0, atol=1e-12 * np.abs(H).max())
    if perturb:
        assert np.abs(cons).max() > 1e-4  # off the solution: non-trivial defects compared


def test_the_exact_hessian_differs_from_gauss_newton(solved):
    """Level 2 adds the multipliers' and the residuals' curvature: both kernels agree on it."""
    pr, mesh, z = solved
    lay = Layout(_problem(pr, 0.5, _disks(pr, "moving")), mesh)
    mu = np.random.default_rng(3).normal(size=(lay.M, 3))
    _, (_, _, _, H1, _), _ = _compare(lay, z, 1, mu)
    _, (_, _, _, H2, _), _ = _compare(lay, z, 2, mu)
    assert np.abs(H2 - H1).max() > 1e-4 * np.abs(H1).max()


@pytest.fixture(scope="module")
def infeasible(solved):
    """A small disk, the middle one of three, on the pose of a knot in the middle: the Gauss
    nodes next to it are inside it."""
    pr, mesh, z = solved
    lay0 = Layout(pr, mesh)
    X = lay0.unpack(z)[0]
    k = lay0.M // 2 + 1
    obs = [pr.obstacles[0], planner.Sphere(X[k, :2], 0.05, 0.3), pr.obstacles[1]]
    return Layout(_problem(pr, 0.5, obs), mesh), z


def test_infeasible_level_0_all_intervals(infeasible):
    lay, z = infeasible
    ok, (terms, cons, *_), _ = _compare(lay, z, 0, lay.zero_mu)
    assert not ok
    bad = np.isinf(terms).any(axis=1)
    assert 1 <= bad.sum() <= 3  # the intervals with a node inside the small disk
    # the disk before it finite, from it on inf (the compiled kernel's flag stays down)
    assert np.all(np.isfinite(terms[bad, 2])) and np.all(np.isinf(terms[bad, 3:]))
    assert np.all(np.isfinite(terms[:, :2])) and np.all(np.isfinite(cons))  # every cost term written


def test_infeasible_level_1_stops_at_the_first_infeasible_interval(infeasible):
    lay, z = infeasible
    mu = np.random.default_rng(5).normal(size=(lay.M, 3))
    for level in (1, 2):
        ok, (terms, cons, grad, H, Gj), _ = _compare(lay, z, level, mu)
        assert not ok
        k0 = int(np.argmax(np.isinf(terms).any(axis=1)))
        assert 0 < k0 < lay.M - 1
        assert np.all(terms[k0 + 1:] == SENTINEL) and np.all(cons[k0 + 1:] == SENTINEL)
        assert np.all(np.isfinite(terms[:k0]))
        for a in (grad, H, Gj):  # derivatives up to k0 excluded
            assert np.all(a[k0:] == SENTINEL) and not np.any(a[:k0] == SENTINEL)
    ev = tr.evaluate(lay, z, 1, mu)
    assert not ev.feasible and ev.gradient is None  # what callers see: no derivatives


@pytest.mark.parametrize("nder", [0, 1, 2, 3])
def test_curve_kernel_matches_the_compiled_one(solved, nder):
    pr, mesh, z = solved
    lay = Layout(pr, mesh)
    X, V, A, Sl, Sr = lay.unpack(z)
    rng = np.random.default_rng(nder)
    Sr = Sr + 0.3 * rng.normal(size=Sr.shape)  # left and right limits of v'' differ everywhere
    # inside the mesh, exactly the knots, the end again; and just outside (both clamp)
    t = np.concatenate([rng.uniform(mesh.knots[0], mesh.knots[-1], 300), mesh.knots, [mesh.knots[-1]],
                        mesh.knots[[0, -1]] + [-0.01, 0.01]])
    Cd, CI = tr._curve_coeffs()
    outs = []
    for kernel in (tr.curve_kernel, ref.curve_kernel):
        xo, do = np.full((t.size, 3), SENTINEL), np.full((t.size, nder + 1, 3), SENTINEL)
        kernel(mesh.knots, mesh.h, X, V, A, Sl, Sr, t, Cd, CI, GTAU, GW, nder, xo, do)
        outs.append((xo, do))
    (xc, dc), (xr, dr) = outs
    assert _rel(xc, xr) < RTOL
    for d in range(nder + 1):
        assert np.abs(dc[:, d]).max() > 0
        assert _rel(dc[:, d], dr[:, d]) < RTOL, d
    # at the knots the nodal data: v (the end's from the left), the pose at τ = 0
    K = mesh.knots.size
    assert np.allclose(dr[300:300 + K, 0], V, rtol=0, atol=1e-12 * np.abs(V).max())
    assert np.allclose(dr[-3, 0], V[-1], rtol=0, atol=1e-12 * np.abs(V).max())
    assert np.array_equal(xr[-2], xr[300]) and np.array_equal(xr[-1], xr[-3])  # clamped to the mesh
    assert np.allclose(xr[300:300 + K - 1], X[:-1], rtol=0, atol=1e-14)


def test_the_reference_imports_only_numpy():
    tree = ast.parse(open(ref.__file__, encoding="utf-8").read())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert names <= {"numpy", "__future__"}
    assert ref.NL == NL  # its own copy of the local unknowns' count
