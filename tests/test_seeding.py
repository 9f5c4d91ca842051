"""Seeding from OMPL (planner.seeding): collision-free seeds where the straight joint-space
path collides, reproducibility, the no-seed-found error, kept intermediate waypoints."""

import contextlib

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner import seeding
from planner.discretisation import Mesh, evaluate_curve, fine_clearance
from planner.errors import ProblemError, SolverError
from planner.shapes import Box

# the arm reaching out to one side, then to the other; a box stands in between
QA = np.array([-1.0, 0.5, 0.0, -1.5, 0.0, 2.0, 0.8])
QB = np.array([1.0, 0.5, 0.0, -1.5, 0.0, 2.0, 0.8])
#: back on the first side
QC = np.array([-0.9, 0.2, 0.0, -1.8, 0.0, 2.0, 0.8])
MARGIN = 0.01


def _box(centre, size):
    return Box(pin.SE3(np.eye(3), np.array(centre, dtype=float)), size, 1.0)


@pytest.fixture(scope="module")
def space():
    return planner.JointSpace(planner.Robot.from_example("panda"))


@pytest.fixture(scope="module")
def wall():
    return _box([0.55, 0.0, 0.35], [0.2, 0.1, 0.7])


@pytest.fixture(scope="module")
def problem(space, wall):
    return planner.Problem(space, [0.0, 2.0], [QA, QB], np.zeros(7), np.zeros(7), obstacles=[wall])


@pytest.fixture(scope="module")
def mesh(problem):
    return Mesh.build(problem.times, 0.1)


@pytest.fixture(scope="module")
def seed0(problem, mesh):
    return seeding.sampled_seed(problem, mesh, seed=0)


def _straight_min_distance(space, obstacles, qa, qb, n=101):
    rc = space.collision(obstacles)
    return min(float(np.min(rc.distances(qa + s * (qb - qa)))) for s in np.linspace(0.0, 1.0, n))


def _assert_valid_seed(problem, mesh, X):
    space = problem.space
    rc = space.collision(problem.obstacles)
    assert X.shape == (mesh.knots.size, space.nq)
    # the waypoints exactly
    np.testing.assert_array_equal(X[mesh.waypoint_knots], problem.waypoints)
    # every knot clear by the margin (world and self pairs) and inside the shrunk limits
    d = np.array([np.min(rc.distances(q)) for q in X])
    assert np.all(d > MARGIN - 1e-6), d.min()
    m = space.limit_margins(X)  # (K, 2, k)
    assert np.all(m > 0)
    inner = np.ones(len(X), dtype=bool)
    inner[mesh.waypoint_knots] = False
    assert np.all(m[inner] >= space.limit_width - 1e-12)
    # the Hermite curve of the nodal data: the solver's own checks
    X2, V, A = seeding.seed_nodal_data(problem, mesh, X)
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(V[0], problem.v0)
    np.testing.assert_array_equal(V[-1], problem.vT)
    assert not np.any(A[0]) and not np.any(A[-1])
    assert np.all(space.transcription.clearance(problem, mesh, X, V, A, 8) > 0)
    assert np.all(fine_clearance(problem, mesh, X, V, A, 8) > 0)
    ev = evaluate_curve(problem, mesh, X, V, A)  # quadrature points: obstacles, self pairs, limits
    assert ev.feasible and np.isfinite(ev.cost)
    check = seeding.hermite_clearance(problem, mesh, X, V, A, 8)
    assert check["self"] > 0 and check["limits"] > 0
    return X, V, A


def test_seed_where_the_straight_path_collides(problem, mesh, seed0, space, wall):
    assert _straight_min_distance(space, [wall], QA, QB) < 0  # the straight path collides
    _assert_valid_seed(problem, mesh, seed0)
    # it leaves the straight line
    s = np.linspace(0, 1, mesh.knots.size)[:, None]
    assert np.max(np.abs(seed0 - (QA + s * (QB - QA)))) > 0.1


def test_same_seed_same_points_other_seed_other_points(problem, mesh, seed0):
    again = seeding.sampled_seed(problem, mesh, seed=0)
    np.testing.assert_array_equal(again, seed0)
    other = seeding.sampled_seed(problem, mesh, seed=1)
    assert not np.allclose(other, seed0)
    _assert_valid_seed(problem, mesh, other)


def test_seeds_differ(problem, mesh):
    from scipy.spatial.distance import directed_hausdorff

    found = list(seeding.seeds(problem, mesh, 2, seed=0))
    assert len(found) == 2
    a, b = found
    assert max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0]) > seeding.MIN_SEED_DISTANCE
    for X in found:
        np.testing.assert_array_equal(X[mesh.waypoint_knots], problem.waypoints)


def test_three_waypoints_keep_the_middle_one(space, wall):
    # both segments cross the box
    assert _straight_min_distance(space, [wall], QA, QB) < 0
    assert _straight_min_distance(space, [wall], QB, QC) < 0
    problem = planner.Problem(space, [0.0, 2.0, 3.5], [QA, QB, QC], np.zeros(7), np.zeros(7), obstacles=[wall])
    mesh = Mesh.build(problem.times, 0.1)
    paths = seeding.plan_segments(problem, seed=3)
    assert [p.segment for p in paths] == [0, 1] and not any(p.notes.get("straight") for p in paths)
    X = seeding.time_paths(problem, mesh, paths)
    np.testing.assert_array_equal(X[mesh.waypoint_knots[1]], QB)
    _assert_valid_seed(problem, mesh, X)


def test_no_seed_found_is_a_solver_error(space):
    # walls in the plane y = 0 beyond |x| = 0.16 and a ceiling at z = 0.6: turning the arm
    # from one side to the other (through q1 = 0, the joint limits forbid the other way)
    # would put the elbow at |x| < 0.16 below the ceiling, which the upper arm cannot
    qa = np.array([-np.pi / 2, 1.0, 0.0, -1.8, 0.0, 2.0, 0.8])
    qb = np.array([np.pi / 2, 1.0, 0.0, -1.8, 0.0, 2.0, 0.8])
    obstacles = [_box([s * 1.16, 0.0, 0.0], [2.0, 0.02, 3.0]) for s in (1, -1)]
    obstacles.append(_box([0.0, 0.0, 0.65], [4.0, 4.0, 0.1]))
    problem = planner.Problem(space, [0.0, 2.0], [qa, qb], np.zeros(7), np.zeros(7), obstacles=obstacles)
    mesh = Mesh.build(problem.times, 0.1)
    msg = r"no collision-free seed found for segment 0 \(waypoints 0 → 1\) in plan_time 0.3 s"
    with pytest.raises(SolverError, match=msg):
        seeding.sampled_seed(problem, mesh, seed=0, plan_time=0.3)


def test_clear_straight_segment_needs_no_query(space):
    far = _box([-0.8, 0.0, 0.3], [0.1, 0.1, 0.1])
    problem = planner.Problem(space, [0.0, 1.0], [QA, QB], np.zeros(7), np.zeros(7), obstacles=[far])
    mesh = Mesh.build(problem.times, 0.1)
    paths = seeding.plan_segments(problem, seed=0)
    assert paths[0].notes.get("straight")
    X = seeding.time_paths(problem, mesh, paths)
    _assert_valid_seed(problem, mesh, X)


def test_coarse_mesh(problem):
    # four intervals for the whole detour: knots moved onto the path's corners, the
    # Hermite derivatives reduced where the curve would cut into the box
    mesh = Mesh.build(problem.times, 0.5)
    for seed in (0, 1):
        _assert_valid_seed(problem, mesh, seeding.sampled_seed(problem, mesh, seed=seed))


def test_continuous_joints_plan_in_local_coordinates():
    # nq = 4, nv = 2: ξ around the segment's start, q = pin.integrate(q_start, ξ)
    robot = planner.Robot.from_example("double_pendulum_continuous")
    space = planner.JointSpace(robot)

    def q(a, b):
        return np.array([np.cos(a), np.sin(a), np.cos(b), np.sin(b)])

    qa, qb = q(-2.0, 0.0), q(2.0, 0.0)
    box = _box([0.03, 0.0, -0.2], [0.3, 0.05, 0.1])
    problem = planner.Problem(space, [0.0, 1.0], [qa, qb], np.zeros(2), np.zeros(2), obstacles=[box])
    rc = space.collision([box])
    d = pin.difference(robot.model, qa, qb)  # the short way, through θ1 = π
    assert min(np.min(rc.distances(pin.integrate(robot.model, qa, s * d))) for s in np.linspace(0, 1, 101)) < 0
    mesh = Mesh.build(problem.times, 0.05)
    X = seeding.sampled_seed(problem, mesh, seed=0)
    np.testing.assert_allclose(np.linalg.norm(X.reshape(-1, 2, 2), axis=-1), 1.0, atol=1e-12)
    _assert_valid_seed(problem, mesh, X)


def test_silent(problem, mesh, capfd):
    seeding.sampled_seed(problem, mesh, seed=5)
    with contextlib.suppress(SolverError):  # most likely no path in 0.1 ms
        seeding.sampled_seed(problem, mesh, seed=5, plan_time=1e-4)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_bad_input():
    free = planner.Problem(planner.Euclidean(2), [0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]], [0.0, 0.0], [0.0, 0.0])
    mesh = Mesh.build(free.times, 0.1)
    with pytest.raises(ProblemError, match="JointSpace"):
        seeding.sampled_seed(free, mesh)


def test_unknown_planner(problem, mesh):
    with pytest.raises(ProblemError, match="planner"):
        seeding.sampled_seed(problem, mesh, planner="NoSuchPlanner")


def test_explore_solves_from_several_seeds_and_keeps_the_lowest_j(problem):
    """explore=True on a robot: the default start plus distinct OMPL seeds, each solved;
    the lowest J returned, the others listed."""
    best = planner.solve(problem, dt=0.1, explore=True, count=2, seed=0, tol=1e-6)
    solved = [a for a in best.alternatives if a.trajectory is not None]
    assert len(best.alternatives) >= 2 and solved
    assert best.cost == min(a.cost for a in best.alternatives)
    assert np.min(best.clearance(16)) > 0
    assert best.homotopy_description in {a.description for a in best.alternatives}
