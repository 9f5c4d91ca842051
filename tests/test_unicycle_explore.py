"""explore=True on the Unicycle goes through the unicycle's own (constrained) solvers."""

import numpy as np
import pytest

import planner
from planner.examples_unicycle import paper_unicycle_problem
from planner.unicycle import BandedUnicycleTrajectory, solve_unicycle_direct, unicycle_residual


@pytest.fixture(scope="module")
def explored():
    pr = paper_unicycle_problem()
    return pr, planner.solve(pr, dt=0.02, explore=True), planner.solve(pr, dt=0.02)


def test_explore_unicycle(explored):
    pr, best, default = explored
    assert isinstance(best, BandedUnicycleTrajectory)  # not the Riemannian solver
    assert best.cost <= default.cost * (1 + 1e-9)
    turns = {a.homotopy.turns for a in best.alternatives}
    assert (0, 0, 0) in turns and len(turns) >= 3
    d = [a for a in best.alternatives if a.homotopy.turns == (0, 0, 0)][0]
    assert d.trajectory is not None
    assert d.trajectory.cost == pytest.approx(default.cost, rel=1e-9)
    assert "·2π" in best.homotopy_description or best.homotopy.turns == (0, 0, 0)
    for tr in (best, d.trajectory):
        assert np.max(np.abs(tr.sample(1000.0)["v"][:, 1])) < 1e-12
        assert unicycle_residual(pr, tr)["constraint_violation"] < 1e-8
        assert np.max(tr.waypoint_errors()) < 1e-10
        assert np.all(tr.clearance() > 0)


def test_windings_option():
    pr = paper_unicycle_problem()
    a = solve_unicycle_direct(pr, dt=0.04)
    b = solve_unicycle_direct(pr, dt=0.04, windings=[0, 1, 0])
    th = b.points(pr.times)[:, 2]
    assert np.allclose(np.angle(np.exp(1j * (th - pr.waypoints[:, 2]))), 0, atol=1e-12)
    assert th[2] - th[1] == pytest.approx(a.points(pr.times)[2, 2] - a.points(pr.times)[1, 2] + 2 * np.pi, abs=1e-9)
    assert b.info.notes["windings"] == [0, 1, 0]
    assert b.cost > a.cost
    with pytest.raises(planner.ProblemError, match="windings"):
        solve_unicycle_direct(pr, dt=0.04, windings=[0, 1])


def test_certify_unicycle():
    from planner.certificate import UnicycleCertificate

    pr = paper_unicycle_problem()
    d = planner.solve(pr, method="direct", dt=0.04)
    s = planner.solve(pr, method="shooting", guess=d)
    cs, cd = planner.certify(pr, s), planner.certify(pr, d)
    assert isinstance(cs, UnicycleCertificate)
    assert cs.max_relative_residual < 1e-6 < cd.max_relative_residual
    assert cs.constraint_violation < 1e-8 and cd.constraint_violation < 1e-8
    text = str(cd)
    assert "segment" in text and "lambda" in text and "clearance to obstacle 1" in text and "|vy|" in text
    assert len(text.splitlines()) >= 8
    assert cd.cost == pytest.approx(d.cost, rel=1e-6)
