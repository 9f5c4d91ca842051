"""Between-sample safety: where a converged curve dips into an obstacle between the
quadrature points, the direct method refines those intervals and solves again, so the
returned curve is clear at every t (checked at 1 kHz)."""

import numpy as np
import pytest

import planner
from planner.discretisation import Mesh


def _small_spheres_problem(seed):
    """Coarse knots (dt = 0.25 s) and 1–4 cm spheres near the path: the quadrature points
    (5 per interval) can step over a sphere."""
    rng = np.random.default_rng(seed)
    W = np.cumsum(rng.uniform(0.5, 1.5, size=(3, 3)), axis=0)
    W[0] = 0
    obs = []
    for _ in range(4):
        c = W[1] * rng.uniform(0.2, 0.8) + rng.normal(scale=0.05, size=3)
        r = rng.uniform(0.01, 0.04)
        if np.min(np.linalg.norm(W - c, axis=1)) > r + 0.1:
            obs.append(planner.Sphere(c, r, tau=1e-4))
    return planner.Problem(planner.Euclidean(3), [0, 1, 2], W, np.zeros(3), np.zeros(3), obstacles=obs)


@pytest.mark.parametrize("seed", [4, 8, 10, 11])
def test_dipping_curves_are_refined_until_clear(seed):
    pb = _small_spheres_problem(seed)
    traj = planner.solve(pb, dt=0.25)
    assert traj.info.notes.get("refined_intervals", 0) > 0, f"seed {seed}: expected a refinement"
    t = np.linspace(traj.t0, traj.tf, 2001)
    assert np.min(traj.clearance_profile(t)) > 0, f"seed {seed}"
    assert np.max(traj.waypoint_errors()) < 1e-9


def test_mesh_refined_keeps_waypoints_and_segments():
    mesh = Mesh.build(np.array([0.0, 1.0, 2.5]), 0.25)
    fine = mesh.refined(np.array([0, 3, 4]), parts=4)
    assert fine.num_intervals == mesh.num_intervals + 3 * 3
    assert np.allclose(fine.knots[fine.waypoint_knots], [0.0, 1.0, 2.5])
    assert np.all(np.diff(fine.knots) > 0)
    assert np.isclose(fine.h[:4].sum(), mesh.h[0])
    assert fine.segment_of_interval.size == fine.num_intervals
    assert np.all(fine.segment_of_interval[fine.knots[:-1] >= 1.0] == 1)
