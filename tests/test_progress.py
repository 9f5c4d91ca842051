"""Solver progress through planner.progress: a callback per iteration, INFO records of the
"planner" logger, and verbose=True still printing the lines."""

import logging

import numpy as np
import pytest

import planner
from planner.progress import Iteration, report


def _problem():
    return planner.Problem(planner.Euclidean(2), [0.0, 1.0, 2.0],
                           [np.zeros(2), np.array([1.0, 0.6]), np.array([2.0, 0.0])],
                           np.zeros(2), np.zeros(2), sigma=0.5,
                           obstacles=[planner.Sphere([1.0, -0.2], 0.3, 0.5)])


@pytest.mark.parametrize("method", ["shooting", "paper"])
def test_callback_receives_iterations(method):
    seen = []
    traj = planner.solve(_problem(), method=method, dt=0.05, callback=seen.append)
    mine = [i for i in seen if i.solver == method]
    assert mine and all(isinstance(i, Iteration) for i in mine)
    assert [i.iteration for i in mine] == list(range(1, len(mine) + 1))
    assert all(np.isfinite(i.residual) and i.message.startswith(f"[{method}] it") for i in mine)
    assert mine[-1].residual <= 1e-6 and traj.info.converged
    if method == "shooting":
        assert mine[-1].cost == pytest.approx(traj.cost, rel=1e-6)


def test_logging_captures_iterations_and_verbose_prints(caplog, capsys):
    with caplog.at_level(logging.INFO, logger="planner"):
        planner.solve(_problem(), method="shooting", dt=0.05)
    shooting = [r.getMessage() for r in caplog.records if r.name == "planner" and r.funcName == "shooting"]
    assert shooting and all(m.startswith("[shooting] it") for m in shooting)
    assert capsys.readouterr().out == ""              # not verbose: nothing printed
    caplog.clear()
    planner.solve(_problem(), method="shooting", dt=0.05, verbose=True)
    out = capsys.readouterr().out
    assert "[shooting] it   1  max defect = " in out   # the line as before
    assert not caplog.records                          # the logger stays at its level


def test_report_without_listeners_is_silent(capsys):
    report("x", 1, "[x] it 1", cost=1.0)
    assert capsys.readouterr().out == ""


def test_callback_errors():
    with pytest.raises(planner.ProblemError, match="callback: expected a callable"):
        planner.solve(_problem(), method="shooting", dt=0.05, callback=3)

    class Stop(Exception):
        pass

    def stop(info):
        raise Stop(info.iteration)

    with pytest.raises(Stop):
        planner.solve(_problem(), method="shooting", dt=0.05, callback=stop)


def test_unicycle_sqp_reports():
    seen = []
    traj = planner.solve(planner.bundled("unicycle").problem, dt=0.08, callback=seen.append)
    sqp = [i for i in seen if i.step is not None]
    assert sqp and all(i.cost is not None and i.residual is not None and i.alpha is not None for i in sqp)
    assert sqp[-1].residual < 1e-6 and np.isfinite(traj.cost)


def test_direct_method_reports_each_iteration_to_the_callback():
    """The default method (the Gauss–Newton/Newton loop of planner.direct) reports every
    iteration of every ladder level; the last level's last report is the solution's J."""
    problem = planner.bundled("se3_two_spheres").problem
    seen = []
    traj = planner.solve(problem, dt=0.05, callback=seen.append)
    assert seen and all(s.solver.startswith("direct") for s in seen)
    assert all(s.cost is not None and s.residual is not None and s.step is not None for s in seen)
    assert seen[-1].cost == pytest.approx(traj.cost, rel=1e-9)
