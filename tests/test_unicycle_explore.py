"""explore=True on the Unicycle: windings and the sides of the disks, through the shared
direct solver (the constrained transcription), and the certificate."""

import numpy as np
import pytest

import planner
from planner.certificate import UnicycleCertificate
from paper_data import paper_unicycle_problem
from planner.unicycle import UnicycleTrajectory, unicycle_residual


@pytest.fixture(scope="module")
def explored():
    pr = paper_unicycle_problem()
    return pr, planner.solve(pr, dt=0.04, explore=True), planner.solve(pr, dt=0.04)


def test_explore_unicycle(explored):
    pr, best, default = explored
    assert isinstance(best, UnicycleTrajectory)
    assert best.cost <= default.cost * (1 + 1e-9)
    turns = {a.homotopy.turns for a in best.alternatives}
    assert (0, 0, 0) in turns and len(turns) >= 3
    d = [a for a in best.alternatives if a.homotopy.turns == (0, 0, 0) and not a.homotopy.sides][0]
    assert d.trajectory is not None
    assert d.trajectory.cost == pytest.approx(default.cost, rel=1e-9)
    for tr in (best, d.trajectory):
        assert np.max(np.abs(tr.sample(1000.0)["v"][:, 1])) == 0.0
        assert unicycle_residual(pr, tr)["constraint_violation"] < 1e-8
        assert np.max(tr.waypoint_errors()) < 1e-10
        assert np.all(tr.clearance(16) > 0)


def test_explore_covers_the_sides_of_a_disk_in_the_way():
    """A disk on the straight path: both sides are explored and solved on the knife edge."""
    sp = planner.Unicycle(1.0, 1.0)
    pr = planner.Problem(sp, [0.0, 2.0], [np.zeros(3), np.array([3.0, 0.0, 0.0])], [1.2, 0, 0], [1.2, 0, 0],
                         sigma=0.3, obstacles=[planner.Sphere([1.5, 0.05], 0.4, 0.2)])
    best = planner.solve(pr, dt=0.05, explore=True)
    sides = {a.homotopy.sides for a in best.alternatives if np.isfinite(a.cost)}
    assert ((0, -1),) in sides and () in sides
    ys = {}
    for a in best.alternatives:
        if a.trajectory is not None:
            ys[a.homotopy.sides] = a.trajectory.positions(1.0)[1]
    assert best.homotopy_description.startswith("segments")
    # the two sides pass the disk on opposite sides
    solved = [a for a in best.alternatives if np.isfinite(a.cost)]
    mids = []
    for a in solved:
        tr = planner.solve(pr, dt=0.05, sides=dict(a.homotopy.sides) or None, windings=list(a.homotopy.turns))
        mids.append(np.sign(tr.positions(1.0)[1] - 0.05))
    assert set(mids) == {-1.0, 1.0}


def test_windings_option():
    pr = paper_unicycle_problem()
    a = planner.solve(pr, dt=0.04)
    b = planner.solve(pr, dt=0.04, windings=[0, 1, 0])
    th = b.points(pr.times)[:, 2]
    assert np.allclose(np.angle(np.exp(1j * (th - pr.waypoints[:, 2]))), 0, atol=1e-12)
    assert th[2] - th[1] == pytest.approx(a.points(pr.times)[2, 2] - a.points(pr.times)[1, 2] + 2 * np.pi, abs=1e-9)
    assert b.info.notes["windings"] == [0, 1, 0]
    assert b.cost > a.cost
    with pytest.raises(planner.ProblemError, match="windings"):
        planner.solve(pr, dt=0.04, windings=[0, 1])


def test_certify_unicycle():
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
    assert cd.cost == pytest.approx(d.cost, rel=1e-12)
