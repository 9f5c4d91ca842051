"""The numpy reference of the SQP's kernels (planner.constraint.sqp_reference) against the
compiled kernels, on the local blocks of real constrained evaluations."""

import numpy as np
import pytest

import planner
from planner.constraint import sqp, sqp_reference
from planner.constraint.transcription import evaluate
from twins.unicycle_problems import small_layout


def _case(seed: int, level: int, dt: float = 0.1):
    _, lay, z, mu = small_layout([planner.Sphere([1.0, -0.2], 0.3, 0.4), planner.Sphere([0.3, 0.6], 0.2, 0.2)],
                                 dt, seed)
    rng = np.random.default_rng(seed + 1000)
    ev = evaluate(lay, z, level, mu)
    assert ev.feasible
    return lay, ev, mu, rng


def _close(a, b, rel=1e-13):
    """Equal to rounding: the twin sums a few short products in another order (einsum)."""
    scale = max(1.0, float(np.max(np.abs(a))))
    assert np.max(np.abs(np.asarray(a) - np.asarray(b))) <= rel * scale


@pytest.mark.parametrize("seed,level,damping,pinned_step", [(0, 1, 0.0, False), (1, 2, 0.0, True),
                                                            (2, 2, 1e-3, True), (3, 1, 1e-10, False)])
def test_kkt_assembly_matches_kernel(seed, level, damping, pinned_step):
    lay, ev, mu, rng = _case(seed, level)
    kkt = sqp.KKT(lay)
    delta = rng.normal(size=(lay.M, 24)) if pinned_step else lay.zero_local
    out = {}
    for name, mod in (("kernel", sqp), ("twin", sqp_reference)):
        s, r = np.ones(lay.N), np.ones(lay.N)
        ab = np.full((2 * lay.kl + lay.ku + 1, lay.N), 7.0, order="F")  # stale contents are overwritten
        rhs = np.full(lay.N, 7.0)
        mod.kkt_scaling(lay.cidx, lay.midx, kkt.kkt_pose, ev.hessian, ev.jacobian, s, r)
        mod.assemble_kkt(lay.cidx, lay.midx, kkt.mult_row, ev.hessian, ev.jacobian, ev.gradient, ev.defects, mu,
                         np.ascontiguousarray(delta), s, r, damping, 1e-14, lay.kl, lay.ku, ab, rhs)
        out[name] = (s, r, ab, rhs)
    (s, r, ab, rhs), (s2, r2, ab2, rhs2) = out["kernel"], out["twin"]
    assert np.array_equal(s, s2)  # the same sums in the same order
    _close(r, r2)
    _close(ab, ab2)
    _close(rhs, rhs2)
    assert np.any(ab != 0.0) and np.all(s > 0)
    # the band holds the whole matrix: the dense KKT matrix from it is symmetric
    N, d0 = lay.N, lay.kl + lay.ku
    D = np.zeros((N, N))
    for j in range(N):
        for i in range(max(0, j - lay.ku), min(N, j + lay.kl + 1)):
            D[i, j] = ab2[d0 + i - j, j]
    assert np.allclose(D, D.T, rtol=0, atol=1e-12 * np.max(np.abs(D)))


@pytest.mark.parametrize("seed", [4, 5])
def test_lagrangian_gradient_and_forms_match_kernel(seed):
    lay, ev, mu, rng = _case(seed, 2)
    dl = np.ascontiguousarray(rng.normal(size=(lay.M, 24)))
    a, b = np.empty(lay.nz), np.full(lay.nz, 3.0)
    sqp.lagrangian_gradient(lay.idx, ev.hessian, ev.jacobian, ev.gradient, mu, dl, a)
    sqp_reference.lagrangian_gradient(lay.idx, ev.hessian, ev.jacobian, ev.gradient, mu, dl, b)
    _close(a, b)
    lin, quad = sqp.local_forms(ev.gradient, ev.hessian, dl)
    lin2, quad2 = sqp_reference.local_forms(ev.gradient, ev.hessian, dl)
    assert lin2 == pytest.approx(lin, rel=1e-12, abs=1e-12)
    assert quad2 == pytest.approx(quad, rel=1e-12, abs=1e-12)


def test_the_twin_counts_the_kernels_unknowns():
    from planner.constraint import transcription

    assert sqp_reference.NL == transcription.NL
