"""planner.clearance_bound: the speed bound bounds the body speed on every interval, and a
curve it proves clear is clear on a grid far finer than any check's; a dip between the
knots is never proved clear."""

import numpy as np
import pytest
import random_problems as gen
from line_problems import line_past, line_past_a_small_disk

import planner
from planner import clearance_bound
from planner.direct import dipping_intervals
from planner.trajectory import Trajectory

KINDS = ["rn", "so3", "se2", "se3"]


def _solved(kind, seed, dt=0.02):
    return planner.solve(getattr(gen, f"{kind}_problem")(seed), dt=dt)


def _dense(traj, per_interval=64):
    """Times per_interval times finer than the knots, (M, per_interval + 1)."""
    tau = np.linspace(0.0, 1.0, per_interval + 1)
    return traj.mesh.knots[:-1, None] + traj.mesh.h[:, None] * tau[None, :]


@pytest.mark.parametrize("kind", KINDS)
def test_the_speed_bound_bounds_the_body_speed(kind):
    """On solved curves and on their nodal data perturbed at random (the bound holds for
    any nodal data, not only near a solution)."""
    rng = np.random.default_rng(7)
    for seed in range(4):
        traj = _solved(kind, seed)
        noisy = Trajectory(traj.problem, traj.mesh, traj.X, traj.V + rng.normal(scale=0.5, size=traj.V.shape),
                           traj.A + rng.normal(scale=5.0, size=traj.A.shape))
        for tr in (traj, noisy):
            t = _dense(tr)
            v = tr.state(t.ravel())[1].reshape(*t.shape, -1)
            speed = np.linalg.norm(v, axis=-1).max(axis=1)
            bound = tr.speed_bound()
            assert np.all(speed <= bound), f"{kind} seed {seed}: max speed/bound {np.max(speed / bound):.3f}"


@pytest.mark.parametrize("kind", KINDS)
def test_curves_proven_clear_are_clear_on_a_fine_grid(kind):
    proven = 0
    for seed in range(12):
        traj = _solved(kind, seed)
        if not traj.problem.obstacles or not traj.proven_clear():
            continue
        proven += 1
        t = _dense(traj, 128).ravel()
        assert np.min(traj.clearance_profile(t)) > 0, f"{kind} seed {seed}"
        assert dipping_intervals(traj.problem, traj).size == 0
    assert proven >= 8, f"{kind}: only {proven} of 12 solutions proven clear"


def test_a_dip_between_the_knots_is_not_proven_clear():
    """A straight line 0.5 mm off the centre of a 1 mm disk that lies between two knots
    (and between the samples of a 16-per-interval grid): not proven, and the sampled
    check finds the dip; the same line past a far disk is proven clear."""
    pb, traj = line_past_a_small_disk(0.00625)
    mesh = traj.mesh
    assert np.min(traj.clearance_profile(mesh.knots)) > 5e-3  # every knot is clear
    assert not traj.proven_clear()
    assert dipping_intervals(pb, traj).tolist() == [5]
    _, far = line_past([planner.Sphere([0.0, 0.5], 0.1, tau=1e-3)])
    assert far.proven_clear()


def test_the_sampled_stage_proves_what_the_knots_cannot(monkeypatch):
    """Solutions that pass closer to an obstacle than their knots' test can prove on a few
    intervals: the grid on those intervals proves them; with that stage off (no interval
    sampled) the test gives up and the callers' grids decide."""
    both = []
    for seed in range(6):
        traj = _solved("rn", seed)
        if not traj.problem.obstacles:
            continue
        args = (traj.problem, traj.mesh, traj.X, traj.V, traj.A, traj._chart)
        with monkeypatch.context() as m:
            m.setattr(clearance_bound, "SAMPLED_SHARE", 0.0)
            knots_only = clearance_bound.proven_clear(*args)
        if not knots_only and clearance_bound.proven_clear(*args):
            both.append(seed)
    assert len(both) >= 2, both


def test_interval_clearance_matches_the_numpy_grid():
    traj = planner.solve(planner.bundled("se3_two_spheres").problem, dt=0.05)
    sel = np.array([0, 3, 7, traj.mesh.num_intervals - 1])
    got = planner.compiled.interval_clearance(traj.problem, traj.mesh, traj.X, traj.V, traj.A, 16, traj._chart, sel)
    want = traj.interval_clearance(16)[:, sel]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_compiled_speed_bound_is_the_numpy_one(kind):
    """The kernel (interval by interval) against the numpy twin (batched), on solved
    curves of each space and on random nodal data of the same shapes: equal to rounding."""
    from planner import compiled

    rng = np.random.default_rng(7)
    for seed in (0, 1, 2):
        traj = planner.solve(getattr(gen, f"{kind}_problem")(seed), dt=0.02)
        assert compiled.supports(traj.problem)
        h, V, A, chart = traj.mesh.h, traj.V, traj.A, traj._chart
        for data in ((V, A, chart), (rng.normal(size=V.shape), rng.normal(size=A.shape),
                                     tuple(rng.normal(size=c.shape) for c in chart))):
            ref = clearance_bound.speed_bound(h, *data)
            got = clearance_bound.speed_bound(h, *data, compiled_kernel=True)
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)
            assert np.all(got > 0)
