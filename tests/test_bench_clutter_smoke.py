"""Smoke tests of benchmarks/bench_clutter.py: the common evaluator against an analytic J,
the OMPL peer on one easy query, the Drake peer's geometry and one KTO solve (skipped
without pydrake)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("ompl")

from benchmarks import bench_clutter as bc  # noqa: E402
from benchmarks import peer_ompl  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _pendulum(mass=2.0, lever=0.5, inertia=(0.1, 0.2, 0.3)):
    """One revolute joint about y, a body of ``mass`` at (lever, 0, 0): inertia about the
    axis I = I_yy + m·lever²."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j")
    model.appendBodyToJoint(j, pin.Inertia(mass, np.array([lever, 0.0, 0.0]), np.diag(inertia)),
                            pin.SE3.Identity())
    return model, inertia[1] + mass * lever**2


def test_evaluator_analytic_cubic():
    # q = c t³ on [0, T]: τ = I q̈ = 6 I c t (zero gravity, one joint: no Coriolis term),
    # M = I, J = ∫ ½ τ²/I dt = 18 I c² T³ / 3 = 6 I c² T³
    model, I = _pendulum()
    c, T = 0.7, 3.0
    t = np.arange(int(T * 1000) + 1) / 1000.0
    q = (c * t**3)[:, None]
    exact = 6.0 * I * c**2 * T**3
    J_own = bc.kinetic_energy_J(model, t, q, (3 * c * t**2)[:, None], (6 * c * t)[:, None])
    J_fd = bc.kinetic_energy_J(model, t, q)  # positions only: finite differences
    assert J_own == pytest.approx(exact, rel=1e-6)
    assert J_fd == pytest.approx(exact, rel=1e-4)
    # gravity is ignored (the model's default gravity would add a torque here)
    assert np.linalg.norm(model.gravity.linear) > 0


def test_evaluator_matches_mass_matrix_form():
    # two joints, constant velocity and zero acceleration: τ = C(q, v) v, compared with an
    # independent evaluation through pin.computeCoriolisMatrix
    model = pin.buildSampleModelManipulator()
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 1001)
    v0 = rng.normal(size=model.nv) * 0.3
    q0 = pin.neutral(model)
    q = q0[None, :] + t[:, None] * v0[None, :]
    v = np.repeat(v0[None, :], len(t), axis=0)
    a = np.zeros_like(v)
    J = bc.kinetic_energy_J(model, t, q, v, a)
    d = model.createData()
    f = []
    for qk in q:
        C = pin.computeCoriolisMatrix(model, d, qk, v0)
        M = pin.crba(model, d, qk)
        M = np.triu(M) + np.triu(M, 1).T
        tau = C @ v0
        f.append(0.5 * tau @ np.linalg.solve(M, tau))
    assert J == pytest.approx(float(np.trapezoid(f, t)), rel=1e-9)


def _easy_problem():
    # bookshelf tall, goal 2: RRTConnect's shortcut reaches a straight line (fast)
    return bc.load_problem("panda_bookshelf_tall", 2)


def test_ompl_peer_easy_query():
    p = _easy_problem()
    res = peer_ompl.solve_ompl(p, seed=0, plan_time=2.0)  # OMPL's own time budget bounds it
    assert res.success, res.message
    s = res.sample(1000.0)
    assert s["q"].shape == (3001, 7)
    np.testing.assert_allclose(s["q"][0], p.waypoints[0], atol=1e-9)
    np.testing.assert_allclose(s["q"][-1], p.waypoints[-1], atol=1e-9)
    np.testing.assert_allclose(s["v"][[0, -1]], 0.0, atol=1e-12)
    # the analytic derivatives agree with finite differences of the positions
    ev = bc.evaluate(s, p, np.asarray(p.waypoints[-1]))
    assert np.isfinite(ev["J"]) and ev["J"] > 0
    assert ev["J_fd"] == pytest.approx(ev["J"], rel=1e-3)
    # same seed, same path
    again = peer_ompl.solve_ompl(p, seed=0, plan_time=2.0)
    np.testing.assert_array_equal(again.simplified, res.simplified)


def test_drake_peer_geometry_and_solve():
    pytest.importorskip("pydrake")
    from benchmarks import peer_drake

    p = _easy_problem()
    diagram, plant, sg, gids, oids = peer_drake.build_plant(p)
    rc = p.space.collision(p.obstacles)
    assert len(sg.model_inspector().GetCollisionCandidates()) == rc.num_pairs
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(ctx)
    rng = np.random.default_rng(1)
    robot = p.space.robot
    for _ in range(3):
        q = rng.uniform(robot.lower, robot.upper)
        plant.SetPositions(pctx, q)
        qo = plant.get_geometry_query_input_port().Eval(pctx)
        d = min(x.distance for x in qo.ComputeSignedDistancePairwiseClosestPoints(10.0))
        assert d == pytest.approx(float(np.min(rc.distances(q))), abs=1e-6)
    dend = min(float(np.min(rc.distances(q))) for q in (p.waypoints[0], p.waypoints[-1]))
    res = peer_drake.solve_kto(p, end_clearance=dend)
    assert res.time_total < 30.0
    s = res.sample(1000.0)
    np.testing.assert_allclose(s["q"][0], p.waypoints[0], atol=1e-6)
    np.testing.assert_allclose(s["q"][-1], p.waypoints[-1], atol=1e-6)
