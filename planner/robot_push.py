"""Pushing a robot's resampled curve clear of collision along the distance gradients.

The coarse-to-fine ladder resamples a level's solution on the next, finer mesh, and the
between-sample refinement resamples the final one on split intervals. A solution that
grazes an obstacle (the barrier's optimum lies within a fraction of a millimetre of it)
is clear at its own quadrature points but may dip into the obstacle between them, so the
resampled curve is not a feasible start. A fresh sampling-based seed would throw the
converged solution away (and its fine level then starts 10–1000× higher in J:
benchmarks/results/stress_robot.md); :func:`pushed_clear` moves only the knots of the
intervals that fail instead.

For each such knot q (waypoint knots stay), the pairs p with signed distance d_p(q) below
the margin δ (world pairs and the enabled self pairs of
:class:`~planner.robot_collision.RobotCollision`, at the knot's time) are pushed out by
minimum-norm Gauss–Newton steps on d_p(q ⊕ η) ≥ δ:

    η = D_a⁺ (δ − d_a),   q ← q ⊕ η   (D_a⁺ the pseudo-inverse, singular values below 1e-3 of
                                      the largest dropped: least squares, minimum norm),

D_a the rows ∂d_p/∂q of the active pairs (tangent coordinates; two geometries of one link
near the same obstacle give equal rows), each step at most
:data:`MAX_STEP` and halved until the active pairs' smallest distance grows, repeated
while a pair is below δ (at most :data:`STEPS` times), clipped into the joint limits. The knots'
velocities and accelerations are kept. The intervals are checked again on a grid
``samples`` times finer than the knots (:func:`planner.seeding._bad_intervals`: joint
limits, world and self pairs, 0.1 mm security margin), and δ doubles each round, from
:data:`MARGIN`.
"""

from __future__ import annotations

import numpy as np

from .discretisation import Mesh
from .problem import Problem
from .seeding import _bad_intervals

#: The first round's target distance [m].
MARGIN = 2e-3
#: Rounds (δ doubles each).
ROUNDS = 6
#: Gauss–Newton steps per knot and round.
STEPS = 8
#: The largest step [rad, or m for prismatic joints] of a knot.
MAX_STEP = 0.05


def _push_knot(space, rc, q: np.ndarray, delta: float, t: float) -> np.ndarray:
    """q moved so that every pair is at least ``delta`` [m] apart (as far as STEPS
    minimum-norm steps get; each at most :data:`MAX_STEP` rad, halved until the smallest
    distance of the pairs it acts on grows), inside the joint limits."""
    for _ in range(STEPS):
        d, D = rc.distances_and_jacobians(q, within=2 * delta, t=t)
        act = d < delta
        if not np.any(act):
            break
        Da = D[act]
        eta = np.linalg.lstsq(Da, delta - d[act], rcond=1e-3)[0]  # (pairs on one link: near-equal rows)
        eta *= min(1.0, MAX_STEP / max(float(np.abs(eta).max()), 1e-300))
        worst = float(d[act].min())
        for _ in range(5):
            qn = space.integrate(q, eta)
            if space.limit_q.size:
                qn = np.array(qn, dtype=float)
                qn[space.limit_q] = np.clip(qn[space.limit_q], space.lower[space.limit_q] + 1e-6,
                                            space.upper[space.limit_q] - 1e-6)
            if float(np.min(rc.distances(qn, t=t)[act])) > worst:
                break
            eta = 0.5 * eta
        else:
            break  # no step along these gradients helps (a pair's witness features jump)
        q = qn
    return q


def pushed_clear(problem: Problem, mesh: Mesh, X, V, A, samples: int = 16):
    """(X, V, A) with the knots of the intervals whose curve comes within 0.1 mm of a
    collision (or leaves the joint limits) pushed out (see the module docstring), or None
    if some interval still fails after :data:`ROUNDS` rounds, or an obstacle moves (the
    caller then starts anew from the space's sampled seed, as before)."""
    if any(ob.moving for ob in problem.obstacles):
        return None  # (the interval check, planner.seeding's, is of static scenes)
    space = problem.space
    rc = space.collision(problem.obstacles)
    X = np.array(X, dtype=float)
    K = mesh.knots.size
    fixed = np.zeros(K, dtype=bool)
    fixed[mesh.waypoint_knots] = True
    t = mesh.knots - problem.times[0]
    todo = np.arange(mesh.num_intervals)
    delta = MARGIN
    for _ in range(ROUNDS):
        bad = _bad_intervals(problem, mesh, X, V, A, todo, samples)
        if bad.size == 0:
            return X, V, A
        knots = np.unique(np.concatenate([bad, bad + 1]))
        knots = knots[~fixed[knots]]
        if knots.size == 0:
            return None
        for k in knots:
            X[k] = _push_knot(space, rc, X[k], delta, float(t[k]))
        todo = np.unique(np.clip(np.concatenate([knots - 1, knots]), 0, mesh.num_intervals - 1))
        delta *= 2
    return None
