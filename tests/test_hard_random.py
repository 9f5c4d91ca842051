"""Random problems beyond the suite's seeds (tests/random_problems.py, seeds 400–2000) that
failed before the fixes named in each test: each is solved and valid (through the
waypoints, with the end velocities, clear of every obstacle on a 1 kHz grid), and where a
fix changed the solver's steps, its J equals that of Newton with the Levenberg–Marquardt
shift alone (``PLANNER_NEWTON=lm``), an independent globalisation."""

import numpy as np
import pytest

import planner
import random_problems as gen


def _valid(pb, traj):
    assert np.max(traj.waypoint_errors()) < 1e-9
    assert max(traj.end_velocity_errors()) < 1e-9
    t = np.arange(traj.t0, traj.tf, 1e-3)
    assert np.min(traj.clearance_profile(t)) > 0


@pytest.mark.parametrize("seed, J", [(653, 22.1162218), (1114, 138.7797577)])
def test_se2_starts_where_the_push_out_failed(seed, J):
    """653: the free path crosses a disk near its centre while it turns, and the push-out
    sent the middle knot to the other side from its neighbours (each knot to the side of
    its own offset); now each pass through a disk goes to one side. 1114: two disks
    smaller than the coarse level's knot spacing lie between knots, so no knot was inside
    them until the margin had grown for three rounds; now the inflated disk grows with the
    knot spacing. Both raised "could not build a collision-free initial guess"."""
    pb = gen.se2_problem(seed)
    traj = planner.solve(pb, dt=0.02)
    _valid(pb, traj)
    assert traj.cost == pytest.approx(J, rel=1e-7)


@pytest.mark.parametrize("kind, seed, note", [("se2", 480, "expansions"), ("se3", 1289, "shifted_newton")])
def test_flat_valleys_converge_to_the_shifted_newton_minimum(kind, seed, note, monkeypatch):
    """SE(2) 480: full Gauss–Newton steps of ~1e-4 along a flat valley (the Newton matrix's
    lowest scaled eigenvalue −8e-9, the gradient along it) for 70 iterations, "did not
    converge"; now aligned full steps contracting slower than ×0.9 are doubled while J
    falls. SE(3) 1289: Newton steps cut to 1/16 by the line search, then two Gauss–Newton
    steps, over and over; now after four shortened Newton steps the level keeps Newton's
    matrix with the shift. Both reach the minimum Newton with the shift alone reaches."""
    from planner import direct

    pb = getattr(gen, f"{kind}_problem")(seed)
    levels = []
    solve_level = direct._gauss_newton

    def recorded(*args, **kwargs):
        out = solve_level(*args, **kwargs)
        levels.append(out[3])
        return out

    monkeypatch.setattr(direct, "_gauss_newton", recorded)
    traj = planner.solve(pb, dt=0.02)
    _valid(pb, traj)
    assert traj.info.converged and all(info.converged for info in levels)
    assert any(note in info.notes for info in levels)  # the rule acted, on some level
    monkeypatch.setattr(direct, "_gauss_newton", solve_level)
    monkeypatch.setenv("PLANNER_NEWTON", "lm")
    ref = planner.solve(pb, dt=0.02)
    assert traj.cost == pytest.approx(ref.cost, rel=1e-8)


def test_se3_transfer_repairs_the_coarse_curve():
    """SE(3) 793 (six spheres): the coarse level's solution, resampled on the fine mesh,
    dips into a sphere between the coarse quadrature points; the fine level then started
    again from the geodesic's repair (J 361 against 338) and did not converge in 100
    iterations. Now the resampled curve itself is pushed out."""
    pb = gen.se3_problem(793)
    traj = planner.solve(pb, dt=0.02)
    _valid(pb, traj)
    assert traj.cost == pytest.approx(338.6259018, rel=1e-7)



@pytest.mark.parametrize("seed, J", [(93, 62.28037871), (115, 46.62246697)])
def test_se2_clutter_chain_goes_round_one_side(seed, J, monkeypatch):
    """Dense SE(2) scenes (tests/random_problems.py's ``se2_clutter_problem``): 93 has three
    disks 5–7 cm apart in a chain across the first segment. The push-out sent each pass to
    the side of its own offset, so the knots zigzagged through the gaps and the growing
    margin pushed them from one disk into the next: "could not build a collision-free
    initial guess". Its first fallback sends every pass through overlapping inflated disks
    round them on one side; no sampled route is needed."""
    from planner import push_out

    def no_route(*args, **kwargs):
        raise AssertionError("the sampled route was not expected here")

    rounds = []
    pushed = push_out._pushed

    def spy(*args, **kwargs):
        out = pushed(*args, **kwargs)
        rounds.append((kwargs.get("clusters", False), out is not None))
        return out

    monkeypatch.setattr(push_out, "routed_points", no_route)
    monkeypatch.setattr(push_out, "_pushed", spy)
    pb = gen.se2_clutter_problem(seed)
    traj = planner.solve(pb, dt=0.02)
    _valid(pb, traj)
    assert traj.cost == pytest.approx(J, rel=1e-7)
    assert (False, False) in rounds and (True, True) in rounds  # the plain rounds failed, the clusters' did not


@pytest.mark.parametrize("seed", [69, 188])
def test_se2_clutter_pocket_gets_a_sampled_route(seed, monkeypatch):
    """Dense SE(2) scenes 69 and 188: a waypoint in a pocket between three or four disks,
    where both push-outs fail (the inflated disks soon cover the knots next to the
    waypoint); the crossing segments get OMPL routes round the disks and the push-out
    starts again from there."""
    from planner import push_out

    used = []
    routed = push_out.routed_points

    def spy(*args, **kwargs):
        out = routed(*args, **kwargs)
        used.append(out is not None)
        return out

    monkeypatch.setattr(push_out, "routed_points", spy)
    pb = gen.se2_clutter_problem(seed)
    traj = planner.solve(pb, dt=0.02)
    _valid(pb, traj)
    assert used and all(used)
