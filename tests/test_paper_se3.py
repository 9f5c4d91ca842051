"""The paper's SE(3) example (section 3), with J = M = I and with the hector
quadrotor's inertia read through Pinocchio from example-robot-data."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from paper_data import hector_inertia, paper_se3_problem


@pytest.fixture(scope="module")
def solved():
    return {
        "identity": planner.solve(paper_se3_problem(), dt=0.01),
        "hector": planner.solve(paper_se3_problem(hector_inertia()), dt=0.01),
    }


def test_hector_inertia_from_urdf():
    I = hector_inertia()
    assert I.mass == pytest.approx(1.477)
    assert np.all(np.linalg.eigvalsh(I.inertia) > 0)


@pytest.mark.parametrize("name", ["identity", "hector"])
def test_waypoints_end_velocities_clearance(solved, name):
    traj = solved[name]
    p = traj.problem
    for T, W in zip(p.times, p.waypoints):
        g = traj(T)
        assert isinstance(g, pin.SE3)
        assert np.linalg.norm(pin.log6(pin.SE3(W[:3, :3], W[:3, 3]).inverse() * g).vector) < 1e-12
    v0, vT = traj.velocity(p.times[0]), traj.velocity(p.times[-1])
    assert isinstance(v0, pin.Motion)
    assert np.allclose(v0.vector, p.v0, atol=1e-12)
    assert np.allclose(vT.vector, p.vT, atol=1e-12)
    assert np.all(traj.clearance(32) > 0)
    assert traj.info.converged
    assert np.isfinite(traj.cost) and traj.cost > 0
    assert set(traj.cost_terms) == {"acceleration", "velocity", "obstacle 0", "obstacle 1"}
    assert sum(traj.cost_terms.values()) == pytest.approx(traj.cost)


@pytest.mark.parametrize("name", ["identity", "hector"])
def test_c2_at_waypoints_and_knots(solved, name):
    traj = solved[name]
    eps = 1e-9
    for T in list(traj.problem.times[1:-1]) + list(traj.times[5:180:37]):
        x0, v0, _, w0 = traj.state(np.array([T - eps]))
        x1, v1, _, w1 = traj.state(np.array([T + eps]))
        assert np.max(np.abs(v1 - v0)) < 1e-6
        assert np.max(np.abs(w1 - w0)) < 1e-5


def test_refinement_converges(solved):
    """The dt = 0.01 solution agrees with dt = 0.005 to high order."""
    fine = planner.solve(paper_se3_problem(), dt=0.005)
    coarse = planner.solve(paper_se3_problem(), dt=0.02)
    t = np.linspace(0, 1.87, 500)
    p_ref = fine.positions(t)
    e01 = np.max(np.abs(solved["identity"].positions(t) - p_ref))
    e02 = np.max(np.abs(coarse.positions(t) - p_ref))
    print("path differences vs dt=0.005:", e02, e01)
    assert e01 < 1e-6
    assert e02 > e01


def test_sampling_1khz(solved):
    s = solved["identity"].sample(1000.0)
    assert s["t"].shape == (1871,)
    assert s["q"].shape == (1871, 7)
    assert np.allclose(np.linalg.norm(s["q"][:, 3:], axis=1), 1.0)
    # velocities are the derivative of the sampled points
    G = solved["identity"].space
    vfd = G.difference(s["x"][:-2], s["x"][2:]) / 0.002
    assert np.max(np.abs(vfd - s["v"][1:-1])) < 5e-3
