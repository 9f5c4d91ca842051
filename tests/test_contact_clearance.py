"""Trajectory.contact_clearance: dips into an obstacle between the check's samples are
found (the final check and the between-sample refinement use it)."""

import numpy as np
import pytest
from line_problems import line_past, line_past_a_small_disk

import planner
from planner.errors import SolverError
from planner.solve import check_result
from planner.trajectory import Trajectory


def test_a_dip_between_the_samples_is_found():
    pb, traj = line_past_a_small_disk(0.00625)  # midway between two samples
    assert np.min(traj.clearance(16)) > 4e-3  # the grid sees 5.3 mm
    per = traj.contact_clearance(16)
    assert per.shape == (1, 10)
    assert np.min(per) < 0 and np.argmin(per[0]) == 5  # the interval of t = 0.503 s
    assert np.all(per[0, [0, 1, 2, 3, 4, 6, 7, 8, 9]] > 0)
    with pytest.raises(SolverError, match="touches obstacle 0"):
        check_result(pb, traj)


def test_a_dip_is_found_where_the_knots_stand_still():
    """Knots with zero velocity and acceleration (a stop at every knot): the curve still
    moves fast between them, so the knots' speeds bound nothing; the bound from the chart
    data (the chord ξ_k over h) does, and the dip between two samples is found."""
    pb, traj = line_past_a_small_disk(0.00625)
    still = Trajectory(pb, traj.mesh, traj.X, np.zeros_like(traj.V), np.zeros_like(traj.A))
    assert np.all(still.speed_bound() >= 0.2 * 1.875 / 0.1)  # |ξ_k| = 0.2 m per 0.1 s
    assert np.min(still.clearance(16)) > 0
    assert np.min(still.contact_clearance(16)) < 0


def test_a_curve_a_few_millimetres_off_has_no_false_dip():
    """A line 4 mm off a 1 mm disk (3 mm clear): the grid is too coarse for the speed bound
    to settle it at once, so the sub-intervals are sampled, and the result is the true
    clearance to within the sampling (no dip is reported where there is none)."""
    pb, traj = line_past_a_small_disk(0.00625, offset=4e-3)
    per = traj.contact_clearance(16)
    assert np.min(per) > 0
    assert np.min(per) == pytest.approx(3e-3, abs=2e-5)  # the grid alone reads 6.1 mm
    assert np.min(traj.clearance(16)) > 6e-3


def test_a_moving_sphere_dip_is_found():
    """A 1 mm sphere crossing the line at 1 m/s, at the line between two samples: found."""
    ball = planner.Sphere([0.00625, -0.503125], 1e-3, tau=1e-3, velocity=[0.0, 1.0])  # at y = 0 at t = 0.503 s
    pb, traj = line_past([ball])
    assert np.min(traj.clearance(16)) > 0
    assert np.min(traj.contact_clearance(16)) < 0


def test_clear_curves_keep_the_grid_minimum():
    pb, traj = line_past_a_small_disk(0.00625)
    far = planner.Problem(pb.space, pb.times, pb.waypoints, pb.v0, pb.vT,
                          obstacles=[planner.Sphere([0.0, 0.5], 0.1, tau=1e-3)])
    traj = Trajectory(far, traj.mesh, traj.X, traj.V, traj.A)
    per = traj.contact_clearance(16)
    assert traj.speed_bound() is not None  # (the one-pass path: the compiled grid's minima)
    # against the numpy grid, evaluated apart: the same minimum, and no interval reads lower
    grid = traj.interval_clearance(16)
    np.testing.assert_allclose(per.min(axis=1), grid.min(axis=1), rtol=0, atol=1e-12)
    assert np.all(per <= grid + 1e-12)
    assert check_result(far, traj) is traj
