"""A straight line in the plane at 2 m/s past small obstacles, on knots 0.1 s apart (the
16-per-interval grid samples it every 12.5 mm): the clearance checks' exact cases."""

import numpy as np

import planner
from planner.discretisation import Mesh
from planner.trajectory import Trajectory


def line_past(obstacles, offset: float = 5e-4):
    """(problem, trajectory): the line y = ``offset`` from x = −1 to 1 over 1 s past
    ``obstacles``, as nodal data on its knots."""
    W = np.array([[-1.0, offset], [1.0, offset]])
    pb = planner.Problem(planner.Euclidean(2), [0.0, 1.0], W, [2.0, 0.0], [2.0, 0.0], obstacles=list(obstacles))
    mesh = Mesh.build(pb.times, 0.1)
    X = W[0] + mesh.knots[:, None] * (W[1] - W[0])
    V = np.tile([2.0, 0.0], (mesh.knots.size, 1))
    return pb, Trajectory(pb, mesh, X, V, np.zeros_like(V))


def line_past_a_small_disk(x0: float, offset: float = 5e-4):
    """The line ``offset`` off the centre of a 1 mm disk at x0 (0.5 mm: 0.5 mm inside it
    over 1.7 mm of path, 0.9 ms)."""
    return line_past([planner.Sphere([x0, 0.0], 1e-3, tau=1e-3)], offset)
