"""Moving spheres: the centre at time T_0 + t is c + ċ t in every potential, gradient,
Gauss–Newton term and clearance check; trajectories are clear of the moving centre at
1 kHz, where the static solution would collide."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.direct import _retract
from planner.discretisation import Mesh, evaluate_curve
from planner import kernels


def _crossing(space_name):
    """A sphere that sweeps across the straight path, at the path's midpoint at t = 1 s;
    the space's waypoints, velocities and the moving sphere."""
    if space_name == "R2":
        space = planner.Euclidean(2)
        W = [np.zeros(2), np.array([4.0, 0.0])]
        sph = planner.Sphere([2.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 2.0])
        v0 = np.zeros(2)
    elif space_name == "SE2":
        space = planner.SE2(mass=1.0, inertia=0.5)
        W = [np.zeros(3), np.array([4.0, 0.0, 0.0])]
        sph = planner.Sphere([2.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 2.0])
        v0 = np.zeros(3)
    else:
        space = planner.SE3(pin.Inertia(1.2, np.zeros(3), np.diag([0.3, 0.4, 0.5])))
        W = [pin.SE3.Identity(), pin.SE3(np.eye(3), np.array([4.0, 0.0, 0.0]))]
        sph = planner.Sphere([2.0, -2.0, 0.3], 0.5, tau=0.1, velocity=[0.0, 2.0, 0.0])
        v0 = np.zeros(6)
    return space, W, sph, v0


@pytest.mark.parametrize("name", ["R2", "SE2", "SE3"])
def test_moving_sphere_is_avoided_where_the_static_solution_collides(name):
    space, W, sph, v0 = _crossing(name)
    pb = planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph])
    traj = planner.solve(pb, dt=0.02)
    t = np.linspace(0.0, 2.0, 2001)
    assert np.min(traj.clearance_profile(t)) > 0
    assert np.min(traj.clearance()) > 0
    free = planner.solve(planner.Problem(space, [0.0, 2.0], W, v0, v0), dt=0.02)
    assert np.min(space.obstacle_clearances([sph], free.points(t), t)) < 0  # would collide


def test_time_shift_of_the_first_waypoint():
    """The centre is c + ċ (t − T_0): the same problem shifted in time gives the same J."""
    space, W, sph, v0 = _crossing("R2")
    a = planner.solve(planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph]), dt=0.02)
    b = planner.solve(planner.Problem(space, [5.0, 7.0], W, v0, v0, obstacles=[sph]), dt=0.02)
    assert a.cost == pytest.approx(b.cost, rel=1e-9)


def test_gradient_with_a_moving_sphere_matches_finite_differences():
    """On Rⁿ the curve is linear in the nodal data, so the Galerkin gradient is the exact
    derivative of the discrete J (on the Lie groups it is the first variation along the
    Hermite field, which the retraction follows only to first order in the chart)."""
    space, W, sph, v0 = _crossing("R2")
    pb = planner.Problem(space, [0.0, 2.0], W, v0, v0, obstacles=[sph])
    mesh = Mesh.build(pb.times, 0.1)
    rng = np.random.default_rng(2)
    traj = planner.solve(pb, dt=0.1)
    X, V, A = traj.X, traj.V + 0.1 * rng.normal(size=traj.V.shape), traj.A
    ev = evaluate_curve(pb, mesh, X, V, A, derivatives=True)
    assert ev.feasible
    g = np.empty(X.shape[0] * 3 * space.dim)
    kernels.assemble_gradient(ev.gradient, np.ones(g.size, dtype=bool), g)
    for _ in range(3):
        c = rng.normal(size=g.size)
        e = 1e-6
        Jp = evaluate_curve(pb, mesh, *_retract(space, X, V, A, c, e)).cost
        Jm = evaluate_curve(pb, mesh, *_retract(space, X, V, A, c, -e)).cost
        assert (Jp - Jm) / (2 * e) == pytest.approx(g @ c, rel=1e-6)


def test_potential_time_derivative_consistency():
    """V(x, t) with the moving centre equals V of the static sphere placed at c(t)."""
    space = planner.Euclidean(3)
    sph = planner.Sphere([1.0, 0.0, 0.0], 0.3, tau=0.2, velocity=[0.5, -1.0, 0.25])
    x = np.array([[0.0, 0.5, 0.2], [2.0, -1.0, 1.0]])
    t = np.array([0.3, 1.7])
    for i in range(2):
        still = planner.Sphere(sph.center_at(t[i]), 0.3, tau=0.2)
        assert sph.value(space, x[i], t[i]) == pytest.approx(still.value(space, x[i]))
        assert np.allclose(sph.differential(space, x[i], t[i]), still.differential(space, x[i]))


def test_bad_input_names_both():
    space = planner.Euclidean(2)
    with pytest.raises(planner.ProblemError, match="velocity"):
        planner.Sphere([0.0, 0.0], 0.5, 0.1, velocity=[1.0, 0.0, 0.0])
    sph = planner.Sphere([4.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 1.0])  # at (4, 0) at t = 2
    with pytest.raises(planner.ProblemError, match=r"waypoints\[1\]: inside obstacle 0 at t = 2"):
        planner.Problem(space, [0.0, 2.0], [np.zeros(2), np.array([4.0, 0.0])], np.zeros(2), np.zeros(2),
                        obstacles=[sph])
    ok = planner.Problem(space, [0.0, 1.0], [np.zeros(2), np.array([4.0, 0.0])], np.zeros(2), np.zeros(2),
                         obstacles=[sph])
    assert planner.solve(ok, method="shooting", dt=0.05).info.converged  # V(x, t) in the extremals
    robot = planner.Robot.from_example("double_pendulum_simple")
    # a JointSpace takes moving spheres: its clearances follow the moving centre
    pb = planner.Problem(planner.JointSpace(robot), [0, 1], [np.zeros(2) + 0.1, np.zeros(2) + 0.2],
                         np.zeros(2), np.zeros(2),
                         obstacles=[planner.Sphere([2.0, 2.0, 2.0], 0.1, 0.1, velocity=[0.0, 0.0, 1.0])])
    q = np.stack([pb.waypoints[0]] * 2)
    c0, c1 = pb.space.obstacle_clearances(pb.obstacles, q, np.array([0.0, 1.0]))[0]
    assert c1 > c0 + 0.5  # the sphere rises 1 m away from a robot below it
