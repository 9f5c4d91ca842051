"""A collision-free initial guess is built when the obstacle-free interpolation would
cross an obstacle; the result never touches one."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.direct import geodesic_guess, internal_waypoints
from planner.push_out import collision_free_guess
from planner.discretisation import Mesh, fine_clearance


def _straight_through_sphere():
    W = [pin.SE3(np.eye(3), np.array([-3.0, 0, 0])), pin.SE3(np.eye(3), np.array([3.0, 0, 0]))]
    v = pin.Motion(np.array([3.0, 0, 0]), np.zeros(3))
    return planner.Problem(planner.SE3(), [0, 2], W, v, v, sigma=0.1, obstacles=[planner.Sphere([0, 0, 0], 1.0, 0.5)])


def test_straight_path_through_the_centre_of_a_sphere():
    p = _straight_through_sphere()
    traj = planner.solve(p, dt=0.01)
    assert np.all(traj.clearance(32) > 0)
    assert np.linalg.norm(traj.positions(1.0)) > 1.0
    assert np.max(traj.waypoint_errors()) < 1e-12


@pytest.mark.parametrize("side", [1, -1])
def test_repair_guess_is_clear_and_takes_the_side(side):
    p = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1,
                        obstacles=[planner.Sphere([0, 0], 1.0, 0.5)])
    mesh = Mesh.build(p.times, 0.05)
    X, V, A = geodesic_guess(p, mesh, internal_waypoints(p))
    assert fine_clearance(p, mesh, X, V, A)[0] < 0
    X, V, A = collision_free_guess(p, mesh, X, V, A, sides={0: side})
    assert fine_clearance(p, mesh, X, V, A)[0] > 0
    assert np.sign(X[mesh.knots.size // 2, 1]) == side
    traj = planner.solve(p, dt=0.05, sides={0: side})
    assert np.sign(traj.positions(1.0)[1]) == side
    assert np.all(traj.clearance(32) > 0)


def test_forbidden_orientation_on_the_geodesic():
    S = planner.SO3(np.diag([1.0, 2.0, 3.0]))
    Q = pin.exp3(np.array([0, 0, 1.0]))
    p = planner.Problem(S, [0, 2], [np.eye(3), pin.exp3(np.array([0, 0, 2.0]))], np.zeros(3), np.zeros(3),
                        obstacles=[planner.ForbiddenOrientation(Q, 0.05, radius=0.2)])
    traj = planner.solve(p, dt=0.02)
    assert np.all(traj.clearance(32) > 0)
    assert traj.info.converged


def test_arc_offsets_lie_on_the_ball_on_one_side_with_the_path_coordinate():
    """The push-out's arc (spheres and, in the chart at Q, forbidden orientations): points
    inside a ball, crossed by a straight path off its centre, go to its surface with their
    along-path coordinate, all on the side of the path's offset; ``flip`` mirrors them."""
    from planner.push_out import _arc_offsets

    s = np.linspace(-0.15, 0.15, 7)
    off = np.array([0.0, 0.03, 0.01])
    d = s[:, None] * np.array([1.0, 0.0, 0.0]) + off  # path along x, 0.032 from the centre
    T = np.tile([2.0, 0.0, 0.0], (s.size, 1))
    for flip in (False, True):
        new = _arc_offsets(d, T, 0.3, 0.3, False, flip)
        np.testing.assert_allclose(np.linalg.norm(new, axis=1), 0.3, rtol=1e-12)
        np.testing.assert_allclose(new[:, 0], s, atol=1e-15)  # the along-path coordinate kept
        side = new[:, 1:] @ off[1:]
        assert np.all(side < 0) if flip else np.all(side > 0)


def test_so3_path_near_the_cones_axis_gets_a_start():
    """Random SO(3) problem 266 (tests/random_problems.py): the obstacle-free path passes
    near Q, inside the forbidden cone; pushing its knots along the geodesics away from Q sent
    neighbours to opposite sides, and every repair round failed ("could not build a
    collision-free initial guess"). With the arc around the cone it solves, clear on a
    1 kHz grid, through the waypoints."""
    import random_problems as gen

    pb = gen.so3_problem(266)
    traj = planner.solve(pb, dt=0.02)
    assert np.max(traj.waypoint_errors()) < 1e-9
    t = np.arange(traj.t0, traj.tf, 1e-3)
    assert np.min(traj.clearance_profile(t)) > 0
    assert traj.cost == pytest.approx(51.1200965, rel=1e-6)


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("one_side", [False, True])
def test_arc_offsets_lie_on_the_ball_where_the_path_turns(flip, one_side):
    """With tangents that turn from point to point (and for the mirrored side, one side for
    every point, a path through the centre) every offset is on the ball and keeps its
    along-path coordinate."""
    from planner.push_out import _arc_offsets

    rng = np.random.default_rng(3)
    d = rng.uniform(-0.15, 0.15, size=(9, 3))
    T = rng.normal(size=(9, 3))
    new = _arc_offsets(d, T, 0.3, 0.3, one_side, flip)
    np.testing.assert_allclose(np.linalg.norm(new, axis=1), 0.3, rtol=1e-12)
    Tn = T / np.linalg.norm(T, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sum(new * Tn, axis=1), np.sum(d * Tn, axis=1), atol=1e-14)
    through = np.linspace(-0.2, 0.2, 5)[:, None] * np.array([1.0, 0.0, 0.0])  # dperp = 0
    new = _arc_offsets(through, np.tile([1.0, 0.0, 0.0], (5, 1)), 0.3, 0.3, one_side, flip)
    np.testing.assert_allclose(np.linalg.norm(new, axis=1), 0.3, rtol=1e-12)
    np.testing.assert_allclose(new[:, 0], through[:, 0], atol=1e-15)


@pytest.mark.parametrize("space", [planner.SO3(np.diag([1.0, 2.0, 3.0])), planner.SE3()], ids=["SO3", "SE3"])
def test_chart_velocity_is_the_derivative_of_log_in_the_cones_chart(space):
    """The push-out's tangent in the chart φ = Log(QᵀR): dφ/dt = J_r(φ)⁻¹ω with ω the angular
    part of the body velocity (SE(3): the last three components), against a central
    difference along x·Exp(t v)."""
    from planner.push_out import _chart_velocity
    from planner.groups import so3_log

    rng = np.random.default_rng(5)
    Q = pin.exp3(rng.normal(size=3))
    X = space.integrate(space.identity(), rng.normal(scale=0.5, size=space.dim))
    v = rng.normal(size=space.dim)
    phi = lambda t: so3_log(Q.T @ space.rotation(space.integrate(X, t * v)))  # noqa: E731
    h = 1e-6
    fd = (phi(h) - phi(-h)) / (2 * h)
    np.testing.assert_allclose(_chart_velocity(space, phi(0.0), v), fd, rtol=1e-6, atol=1e-8)


def test_arc_offsets_put_one_pass_on_one_side():
    """A path crossing a ball near its centre while it turns: the points' own offsets
    across their tangents change sign (the middle one on the other side); all go to the
    side of their summed offset, on the ball, with their along-path coordinates."""
    from planner.push_out import _arc_offsets

    d = np.array([[-0.2, 0.04, 0.0], [-0.1, 0.02, 0.0], [0.0, -0.01, 0.0], [0.1, 0.03, 0.0], [0.2, 0.05, 0.0]])
    T = np.tile([1.0, 0.0, 0.0], (5, 1))
    new = _arc_offsets(d, T, 0.3, 0.3, False, False)
    np.testing.assert_allclose(np.linalg.norm(new, axis=1), 0.3, rtol=1e-12)
    np.testing.assert_allclose(new[:, 0], d[:, 0], atol=1e-15)
    assert np.all(new[:, 1] > 0)
    assert np.all(_arc_offsets(d, T, 0.3, 0.3, False, True)[:, 1] < 0)


def test_push_out_catches_a_sphere_between_two_knots():
    """A sphere smaller than the knot spacing, centred between two knots of a straight
    path, 0.02 off it: neither knot is within the inflated radius, but the chord between
    them crosses the sphere. The push-out's ball grows with the spacing, √(ρ_m² + s²/4):
    both knots move, to one side, and their chord clears the sphere."""
    from planner.push_out import _push_out

    space = planner.Euclidean(2)
    X = np.column_stack([np.linspace(0.0, 2.0, 6), np.zeros(6)])  # spacing 0.4
    ob = planner.Sphere([1.0, 0.02], 0.1, tau=0.01)
    pb = planner.Problem(space, [0.0, 1.0], X[[0, -1]], np.zeros(2), np.zeros(2), obstacles=[ob])
    V = np.tile([2.0, 0.0], (6, 1))
    Xp, moved = _push_out(pb, X, 0.25, V, t=np.linspace(0.0, 1.0, 6))
    assert moved.tolist() == [False, False, True, True, False, False]
    assert np.all(Xp[2:4, 1] < 0)  # away from the centre's side (+y)
    a, b = Xp[2], Xp[3]
    s = np.clip(np.dot(ob.center - a, b - a) / np.dot(b - a, b - a), 0, 1)
    assert np.linalg.norm(a + s * (b - a) - ob.center) > ob.radius


def test_push_out_sends_each_pass_to_its_own_side():
    """A path through a sphere, out, and back through it on the other side of the centre:
    two runs of knots inside, each pushed to the side of its own offset (one side for all
    of them would make the way back cross the way there)."""
    from planner.push_out import _push_out, _runs

    assert [r.tolist() for r in _runs(np.array([2, 3, 4, 9, 10]))] == [[0, 1, 2], [3, 4]]
    space = planner.Euclidean(2)
    X = np.array([[0.8, 0.03], [1.0, 0.03], [1.2, 0.03], [1.6, 0.5], [1.2, -0.03], [1.0, -0.03], [0.8, -0.03]])
    V = np.array([[1.0, 0.0]] * 3 + [[0.0, -1.0]] + [[-1.0, 0.0]] * 3)
    ob = planner.Sphere([1.0, 0.0], 0.2, tau=0.01)
    pb = planner.Problem(space, [0.0, 1.0], X[[0, -1]], np.zeros(2), np.zeros(2), obstacles=[ob])
    Xp, moved = _push_out(pb, X, 0.25, V, t=np.linspace(0.0, 1.0, 7))
    assert moved.tolist() == [True, True, True, False, True, True, True]
    assert np.all(Xp[:3, 1] > 0) and np.all(Xp[4:, 1] < 0)


def test_push_out_grows_a_moving_sphere_with_the_relative_chords():
    """A slow path (knots 0.02 m apart) and a sphere of radius 0.1 moving at 1.5 m/s across
    it between two knots: the knots are 0.15 m from the centre at their times, outside
    ρ(1 + margin) = 0.125, while the curve between them passes through it. The spacing
    that grows the inflated ball is the chord in the sphere's frame (0.30 m here), so both
    knots are caught."""
    from planner.push_out import _push_out

    space = planner.Euclidean(2)
    t = np.linspace(0.0, 1.0, 6)
    X = np.column_stack([np.linspace(0.0, 0.1, 6), np.zeros(6)])
    V = np.tile([0.1, 0.0], (6, 1))
    ob = planner.Sphere([0.05, -0.75], 0.1, tau=0.01, velocity=[0.0, 1.5])  # at y = 0 at t = 0.5
    pb = planner.Problem(space, [0.0, 1.0], X[[0, -1]], V[0], V[-1], obstacles=[ob])
    _, moved = _push_out(pb, X, 0.25, V, t=t)
    assert moved.tolist() == [False, False, True, True, False, False]


def test_a_resampled_solution_is_pushed_out_on_its_own_side():
    """A solution on the mirrored side of a disk (``sides={0: -1}``), resampled on a finer
    mesh and dipping into the disk: the push-out that the ladder's transfer and the
    refinement use (``direct._pushed_resample``) keeps it on that side. Repaired with the
    solve's ``sides`` again, as the refinement did, its detour was mirrored a second time,
    to the other side of the disk (another homotopy class)."""
    from planner import direct

    p = planner.Problem(planner.Euclidean(2), [0, 2], [[-3, 0.1], [3, 0.1]], [3, 0], [3, 0], sigma=0.1,
                        obstacles=[planner.Sphere([0, 0], 1.0, 0.5)])
    traj = planner.solve(p, dt=0.05, sides={0: -1})
    mesh = Mesh.build(p.times, 0.025)
    X, V, A = direct._from_guess(p, mesh, traj, internal_waypoints(p))
    k = mesh.knots.size // 2
    assert X[k, 1] < -1.0
    X[k] *= 0.9 / np.linalg.norm(X[k])  # the middle knot inside the disk
    assert fine_clearance(p, mesh, X, V, A)[0] < 0
    Xp, Vp, Ap = direct._pushed_resample(p, mesh, X, V, A)
    assert fine_clearance(p, mesh, Xp, Vp, Ap)[0] > 0 and Xp[k, 1] < -1.0
    again = collision_free_guess(p, mesh, X, V, A, sides={0: -1})[0]
    assert again[k, 1] > 1.0  # what the refinement did before


def test_push_out_takes_a_cluster_round_one_side():
    """Two disks 0.06 apart straddle a straight path: it passes below the first one's
    centre and above the second's. Each pass alone goes to its own side, under the first
    and over the second, threading the 6 cm gap between them; with ``clusters`` (the
    push-out's first fallback) their balls inflated by the margin overlap, so they form one
    cluster, and the pass goes round both on one side: the side of the path's offset from
    the cluster's centre (below)."""
    from planner.push_out import _cluster_sides, _push_out

    space = planner.Euclidean(2)
    X = np.column_stack([np.linspace(0.5, 2.0, 16), np.full(16, -0.02)])
    V = np.tile([1.5, 0.0], (16, 1))
    obs = [planner.Sphere([1.0, 0.05], 0.2, tau=0.01), planner.Sphere([1.45, -0.05], 0.2, tau=0.01)]
    pb = planner.Problem(space, [0.0, 1.0], X[[0, -1]], V[0], V[-1], obstacles=obs)
    t = np.linspace(0.0, 1.0, 16)
    assert set(_cluster_sides(pb, X, 0.25, V)) == {0, 1}
    Xp, moved = _push_out(pb, X, 0.25, V, t=t)
    assert np.any(Xp[moved, 1] > 0) and np.any(Xp[moved, 1] < 0)  # alone: each to its own side
    Xp, moved = _push_out(pb, X, 0.25, V, t=t, clusters=True)
    assert moved.any() and np.all(Xp[moved, 1] < 0)
    for ob in obs:  # every pushed knot on (or outside) both inflated balls
        assert np.all(np.linalg.norm(Xp[moved] - ob.center, axis=1) > ob.radius)
    # apart (0.5 m gap), each pass goes to its own side again
    far = [obs[0], planner.Sphere([2.1, -0.05], 0.2, tau=0.01)]
    X2 = np.column_stack([np.linspace(0.5, 2.6, 22), np.full(22, -0.02)])
    V2 = np.tile([2.1, 0.0], (22, 1))
    pb2 = planner.Problem(space, [0.0, 1.0], X2[[0, -1]], V2[0], V2[-1], obstacles=far)
    assert _cluster_sides(pb2, X2, 0.25, V2) == {}
    Xp2, moved2 = _push_out(pb2, X2, 0.25, V2, t=np.linspace(0.0, 1.0, 22), clusters=True)
    near_first = moved2 & (X2[:, 0] < 1.5)
    near_second = moved2 & (X2[:, 0] > 1.5)
    assert np.all(Xp2[near_first, 1] < 0) and np.all(Xp2[near_second, 1] > 0)
