"""Iterations per ladder level of the unicycle's direct method (planner.constraint.solve):
the first (coarse) level starts from the relaxed planar body's solution and makes the
predictor-corrector continuation onto the knife edge (planner.constraint.sqp), the fine
level starts from the coarse solution.

On the paper's example (models/unicycle.toml) the first level took 18 iterations (13 of
them continuation steps) before the predictor halved a rejected β within its step and
the coarse levels got their looser tolerances; now 10. The bounds below allow one more
(iteration counts may differ by one at rounding level between the compiled kernels and
their numpy twins)."""

import numpy as np
import pytest

import planner
from planner.constraint import solve as csolve
from planner.constraint import sqp as csqp
from planner.constraint.transcription import Layout, evaluate
from planner.direct import _coarse_meshes, internal_waypoints

J_PAPER = {0.05: 2335.348334415562, 0.01: 2335.348334444172}  # (before and after, identical)


@pytest.mark.parametrize("dt", [0.05, 0.01])
def test_paper_levels(dt):
    p = planner.bundled("unicycle").problem
    tr = planner.solve(p, method="direct", dt=dt)
    levels = tr.info.notes["levels"]
    assert len(levels) == 1 and levels[0]["intervals"] == 23
    assert levels[0]["iterations"] <= 11  # was 18
    assert tr.info.iterations <= 4  # the fine level (3)
    assert tr.info.converged
    assert abs(tr.cost - J_PAPER[dt]) < 1e-9 * J_PAPER[dt]
    # the waypoints exactly, though the coarse level meets them only to its defect tolerance
    assert np.max(tr.waypoint_errors()) < 1e-12


def test_predictor_affine_in_beta():
    """The predictor's step at a halved β, made from the step at β and the step at β = 0 of
    the same factorisation (:func:`planner.constraint.sqp._continuation_step`), is the KKT
    step solved afresh at that β."""
    p = planner.bundled("unicycle").problem
    mesh = _coarse_meshes(p, 0.05)[0]
    W = internal_waypoints(p, None)
    rel = next(csolve.relaxed_starts(p, mesh, W, None, None, 100, None))
    lay = Layout(p, mesh)
    z = lay.pack(*csolve.nodal_from_guess(p, mesh, rel, W))
    target = csolve._targets(lay, z)
    mu = np.zeros((lay.M, 3))
    ev = evaluate(lay, z, 1, mu)
    gap = np.where(~lay.free, target - z, 0.0)
    assert np.max(np.abs(gap)) > 0.1  # a relaxed start: off the knife edge
    kkt = csqp.KKT(lay)
    d1, dmu1 = kkt.solve(ev, mu, gap[lay.idx], 1e-10)
    d0, dmu0 = kkt._back(kkt.rhs_for(ev, mu, lay.zero_local))
    dh, dmuh = kkt.solve(ev, mu, (0.25 * gap)[lay.idx], 1e-10)
    scale = np.max(np.abs(d1))
    assert np.max(np.abs(d0 + 0.25 * (d1 - d0) - dh)) < 1e-8 * scale
    assert np.max(np.abs(dmu0 + 0.25 * (dmu1 - dmu0) - dmuh)) < 1e-8 * np.max(np.abs(dmu1))
    # and the full step from the relaxed start touches a disk (its curve is infeasible), so
    # the β taken is below 1
    z1 = z + d1 + gap
    z1[~lay.free] = target[~lay.free]
    assert not evaluate(lay, z1, 0).feasible
    out = csqp._continuation_step(lay, kkt, ev, z, target, mu, 1.0, float(np.max(np.abs(ev.defects))),
                                  1e-2 * (1 + float(np.max(np.abs(z[lay.pose])))))
    assert out is not None
    zt, _, et, beta = out
    assert 0 < beta < 1 and et.feasible
    assert np.allclose(zt[~lay.free], z[~lay.free] + beta * gap[~lay.free])
