"""Seeded random admissible unicycle problems (tests/twins/unicycle_problems.py): 3–5
waypoints a metre or two apart on a random walk, headings near the direction of travel,
vy = 0 end velocities, 1–4 disks near the path (some as pairs with a tight gap), every
waypoint at least 0.3 m clear. Every one must be solved by the direct method, clear of the
disks at 1 kHz, through the waypoints, with J equal to the shooting method's (started from
the direct solution) to 1e-6 relative. A failure names its seed."""

import numpy as np
import pytest

import planner
from twins.unicycle_problems import random_problem

DT = 0.05
SEEDS = list(range(50))  # about 30 s on a loaded 2-core machine: not marked slow


def _check(seed: int) -> str | None:
    """None if the problem of ``seed`` passes, else why."""
    pr = random_problem(seed)
    try:
        d = planner.solve(pr, method="direct", dt=DT)
    except planner.SolverError as exc:
        return f"seed {seed}: direct failed: {exc}"
    t = np.arange(int(np.floor((d.tf - d.t0) * 1000)) + 1) / 1000.0 + d.t0
    p = d.positions(t)
    clr = min(float(np.min(np.linalg.norm(p - ob.center, axis=1) - ob.radius)) for ob in pr.obstacles)
    if clr <= 0:
        return f"seed {seed}: touches a disk at 1 kHz (clearance {clr:.3g} m)"
    if np.max(d.waypoint_errors()) > 1e-12:
        return f"seed {seed}: misses a waypoint by {np.max(d.waypoint_errors()):.3g}"
    if np.max(np.abs(d.sample(1000.0)["v"][:, 1])) != 0.0:
        return f"seed {seed}: vy != 0"
    try:
        s = planner.solve(pr, method="shooting", guess=d)
    except planner.SolverError as exc:
        return f"seed {seed}: shooting failed: {exc}"
    rel = abs(d.cost - s.cost) / s.cost
    if rel > 1e-6:
        return f"seed {seed}: J direct {d.cost:.10g} vs shooting {s.cost:.10g} (relative {rel:.2e})"
    return None


def _sweep(seeds):
    bad = [msg for msg in (_check(s) for s in seeds) if msg]
    for msg in bad:
        print(msg)
    assert not bad, f"{len(bad)} of {len(seeds)} random problems failed: " + "; ".join(bad)


def test_random_problems():
    _sweep(SEEDS)


def test_an_sqp_level_past_a_hundred_iterations_is_solved():
    """Seed 2045 (benchmarks/results/stress.md): at the sweep's dt its SQP levels need 158
    iterations in all; the default budget (200 per level) lets them finish, where 100
    ended in "did not converge". Its J there is 2.9e-5 above shooting's, which is the
    step, not the solver: at dt = 0.025 the direct method's J is shooting's to 1e-6."""
    pr = random_problem(2045)
    d = planner.solve(pr, method="direct", dt=DT)
    assert d.info.converged and d.info.iterations > 100
    t = np.arange(int(np.floor((d.tf - d.t0) * 1000)) + 1) / 1000.0 + d.t0
    p = d.positions(t)
    assert min(float(np.min(np.linalg.norm(p - ob.center, axis=1) - ob.radius)) for ob in pr.obstacles) > 0
    assert np.max(d.waypoint_errors()) < 1e-12
    with pytest.raises(planner.SolverError, match="did not converge"):
        planner.solve(pr, method="direct", dt=DT, max_iter=100)
    fine = planner.solve(pr, method="direct", dt=DT / 2)
    shot = planner.solve(pr, method="shooting", guess=fine)
    assert abs(fine.cost - shot.cost) < 1e-6 * shot.cost
    assert 1e-5 < (d.cost - shot.cost) / shot.cost < 1e-4
