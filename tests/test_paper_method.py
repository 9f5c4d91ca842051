"""The paper's method (single shooting with symplectic Euler) as a baseline."""


import numpy as np
import pytest

import planner
from planner.certificate import certify
from paper_data import paper_se3_problem
from paper_data import so3_forbidden_problem, so3_free_problem
from planner.paper_method import solve_paper
from planner.shooting import solve_shooting


@pytest.fixture(scope="module")
def reference():
    p = paper_se3_problem()
    return p, solve_shooting(p, dt=0.02)  # within 4e-8 of the exact extremal


def _gap(p, a, b):
    t = np.linspace(p.times[0], p.times[-1], 400)
    return float(np.max(np.abs(p.space.difference(a.points(t), b.points(t)))))


def test_runs_on_the_paper_example(reference):
    """Converges (Newton on the end conditions) at the paper's h = 0.01; first-order
    accurate: gap to the shooting solution 0.068, 0.033 at dt = 0.02, 0.01."""
    p, ref = reference
    gaps = {}
    for dt in (0.02, 0.01):
        q = solve_paper(p, dt=dt)
        assert q.info.method == "paper" and q.info.converged
        assert q.info.residual < 1e-9
        assert np.max(q.waypoint_errors()) < 1e-9
        assert max(q.end_velocity_errors()) < 1e-9
        gaps[dt] = _gap(p, q, ref)
    assert 0.01 < gaps[0.01] < 0.1
    assert 1.7 < gaps[0.02] / gaps[0.01] < 2.3  # order 1
    # its certificate is far from the extremal's
    assert certify(p, q).max_relative_residual > 100 * certify(p, ref).max_relative_residual


def test_zero_initial_guess_also_converges(reference):
    p, ref = reference
    q = solve_paper(p, dt=0.02, init="zero")
    assert q.info.converged and q.info.notes["init"] == "zero"
    assert _gap(p, q, ref) < 0.1


def test_dispatch_on_so3():
    p = so3_free_problem()
    q = planner.solve(p, method="paper", dt=0.02)
    assert q.info.method == "paper" and q.info.residual < 1e-9
    assert _gap(p, q, solve_shooting(p, dt=0.02)) < 0.05
    with pytest.raises(planner.ProblemError):
        solve_paper(p, dt=0.02, init="bogus")


def test_fails_honestly_where_single_shooting_breaks():
    """On the SO(3) forbidden-orientation example (clearance 0.009 rad over 3 s) single
    shooting with symplectic Euler does not converge; it raises with its diagnostics."""
    p = so3_forbidden_problem()
    for init in ("zero", "direct"):
        with pytest.raises(planner.SolverError) as info:
            solve_paper(p, dt=0.02, init=init, max_iter=4)
        assert info.value.diagnostics.method == "paper"
        assert not info.value.diagnostics.residual < 1e-6
