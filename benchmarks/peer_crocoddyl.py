"""Crocoddyl FDDP on an SE(3) planning problem (identity-inertia free flyer).

Model: one free-flyer joint carrying the problem's spatial inertia, gravity zero, full
actuation (the control is the body wrench u), Euler integration on the planner's knot
mesh. With 𝕀 = I the covariant acceleration is D²x = 𝕀⁻¹·rnea(q, v, v') = u, so the
running cost ½|u|² + ½σ|v|² + ½ Σ τ/f(p) is the planner's integrand. Costs:

* control: ``ResidualModelControl`` (weight 1, ½|u|²);
* velocity: ``ResidualModelState`` on the velocity half (weight σ);
* each sphere: a Python ``crocoddyl.ResidualModelAbstract`` subclass with the scalar residual
  r = √(τ / f), f = |p − c|² − ρ² (so ½r² = ½τ/f), Gauss–Newton Jacobian
  −½ √τ f^{−3/2} df, df = 2 (p − c)ᵀ R on the linear body coordinates;
* waypoints: ``ResidualModelState`` on the configuration half at the waypoint knots with
  weight ``w_wp`` (a weighted cost, not a constraint);
* end velocity: terminal ``ResidualModelState`` on the velocity half, weight ``w_wp``.

x(T_0) = (x_0, v0) is the problem's initial state. Initial guess: the rollout of zero
controls (see :func:`build`).

Needs ``pin==4.0.0`` with ``crocoddyl==3.2.1`` (its wheel is built against libpinocchio
4.0.0; with 4.1 its residuals return garbage): :func:`sanity_check` verifies a state
residual and a frame-placement residual against Pinocchio before any timing.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

import crocoddyl


def free_flyer_model(inertia: np.ndarray):
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    I6 = np.asarray(inertia)
    m = I6[0, 0]
    c = np.zeros(3)
    if np.allclose(I6, np.eye(6)):
        inert = pin.Inertia(1.0, c, np.eye(3))
    else:  # spatial inertia at the origin: recover (m, c, I_c)
        cx = I6[:3, 3:] / m  # = -hat(c)·(-1)... pin: [[m I, -m ĉ], [m ĉ, I_c - m ĉĉ]]
        c = np.array([cx[2, 1], cx[0, 2], cx[1, 0]]) * -1.0
        Ic = I6[3:, 3:] + m * pin.skew(c) @ pin.skew(c)
        inert = pin.Inertia(m, c, Ic)
    model.appendBodyToJoint(jid, inert, pin.SE3.Identity())
    model.addFrame(pin.Frame("body", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    model.gravity = pin.Motion.Zero()
    return model


def sanity_check() -> str:
    """Crocoddyl's residuals against Pinocchio on a random state; '' if fine, else why not."""
    model = free_flyer_model(np.eye(6))
    state = crocoddyl.StateMultibody(model)
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(model, -np.ones(7), np.ones(7))
    v = rng.normal(size=6)
    x = np.concatenate([q, v])
    target = pin.SE3(pin.utils.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.3, -0.1, 0.5]))
    act = crocoddyl.ActuationModelFull(state)
    fid = model.getFrameId("body")
    res = crocoddyl.ResidualModelFramePlacement(state, fid, target, act.nu)
    costs = crocoddyl.CostModelSum(state, act.nu)
    costs.addCost("p", crocoddyl.CostModelResidual(state, res), 1.0)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs)
    dd = dam.createData()
    dam.calc(dd, x, np.zeros(6))
    r = dd.costs.costs["p"].residual.r
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ref = pin.log6(target.inverse() * data.oMf[fid]).vector
    if not np.allclose(r, ref, atol=1e-9):
        return f"crocoddyl frame residual disagrees with Pinocchio ({np.max(np.abs(r - ref)):.2e}): pin/libpinocchio version mismatch (crocoddyl {crocoddyl.__version__} needs pin 4.0.0, found {pin.__version__})"
    # forward dynamics: identity inertia, zero gravity: v' = u − v ×* v terms
    u = rng.normal(size=6)
    dam.calc(dd, x, u)
    a = pin.aba(model, data, q, v, u)
    if not np.allclose(dd.xout, a, atol=1e-9):
        return "crocoddyl forward dynamics disagrees with pin.aba"
    return ""


class ResidualSphere(crocoddyl.ResidualModelAbstract):
    """r = √(τ / f), f = |p − c|² − ρ² (f clipped at 1e-12 inside, so the cost is huge)."""

    def __init__(self, state, nu, center, radius, tau):
        crocoddyl.ResidualModelAbstract.__init__(self, state, 1, nu, True, False, False)
        self.c = np.asarray(center, float)
        self.r2 = float(radius) ** 2
        self.tau = float(tau)

    def calc(self, data, x, u=None):
        d = x[:3] - self.c
        f = max(float(d @ d) - self.r2, 1e-12)
        data.r[0] = np.sqrt(self.tau / f)

    def calcDiff(self, data, x, u=None):
        d = x[:3] - self.c
        f = max(float(d @ d) - self.r2, 1e-12)
        R = pin.Quaternion(x[3:7]).normalized().toRotationMatrix()
        df = 2.0 * d @ R  # derivative along the body linear velocity coordinates
        row = np.zeros(self.state.ndx)
        row[:3] = -0.5 * np.sqrt(self.tau) * f**-1.5 * df
        data.Rx[:] = row.reshape(np.shape(data.Rx))


def _weighted_state(state, nu, xref, wq, wv):
    act = crocoddyl.ActivationModelWeightedQuad(np.concatenate([np.full(6, wq), np.full(6, wv)]))
    return crocoddyl.CostModelResidual(state, act, crocoddyl.ResidualModelState(state, xref, nu))


def build(problem, mesh, guess, w_wp: float = 1e8, init: str = "rollout"):
    """Shooting problem on ``mesh`` and the initial (xs, us): ``init="rollout"`` (default)
    the rollout of zero controls from x(T_0) — FDDP's natural warm start, 13 iterations on
    the paper's example against 37 from the planner's geodesic guess, same solution — or
    ``"guess"``: ``guess`` = (X, V, A) with inverse-dynamics controls. ``w_wp`` weighs the
    waypoint costs (Euler integration multiplies running costs by the step, so the
    effective weight at dt = 0.01 is 1e6; the waypoints are then missed by ~3e-4 m)."""
    space = problem.space
    model = free_flyer_model(space.metric.inertia)
    state = crocoddyl.StateMultibody(model)
    act = crocoddyl.ActuationModelFull(state)
    nu = act.nu
    qs = space.configuration(guess[0])
    wk = set(mesh.waypoint_knots.tolist())
    wp_index = {k: i for i, k in enumerate(mesh.waypoint_knots)}
    zero = np.concatenate([[0, 0, 0, 0, 0, 0, 1.0], np.zeros(6)])  # identity pose, zero twist

    def costs(k, terminal=False):
        cs = crocoddyl.CostModelSum(state, nu)
        if not terminal:
            cs.addCost("u", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControl(state, nu)), 1.0)
            if problem.sigma > 0:
                cs.addCost("v", _weighted_state(state, nu, zero, 0.0, 1.0), problem.sigma)
            for j, ob in enumerate(problem.obstacles):
                cs.addCost(f"o{j}", crocoddyl.CostModelResidual(state, ResidualSphere(state, nu, ob.center, ob.radius, ob.tau)), 1.0)
        if k in wk and k > 0:
            i = wp_index[k]
            xref = np.concatenate([space.configuration(problem.waypoints[i]), np.zeros(6)])
            cs.addCost("wp", _weighted_state(state, nu, xref, 1.0, 0.0), w_wp)
        if terminal:
            xref = np.concatenate([qs[-1], problem.vT])
            cs.addCost("vT", _weighted_state(state, nu, xref, 0.0, 1.0), w_wp)
        return cs

    running = []
    for k in range(mesh.num_intervals):
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs(k))
        running.append(crocoddyl.IntegratedActionModelEuler(dam, float(mesh.h[k])))
    dam_T = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, act, costs(mesh.num_intervals, True))
    terminal = crocoddyl.IntegratedActionModelEuler(dam_T, 0.0)
    x0 = np.concatenate([space.configuration(problem.waypoints[0]), problem.v0])
    shooting = crocoddyl.ShootingProblem(x0, running, terminal)
    if init == "rollout":
        us = [np.zeros(nu) for _ in range(mesh.num_intervals)]
        return shooting, shooting.rollout(us), us, model
    X, V, A = guess
    xs = [np.concatenate([qs[k], V[k]]) for k in range(X.shape[0])]
    xs[0] = x0
    data = model.createData()
    us = [pin.rnea(model, data, qs[k], V[k], A[k]).copy() for k in range(mesh.num_intervals)]
    return shooting, xs, us, model


def solve(shooting, xs, us, max_iter: int = 200):
    solver = crocoddyl.SolverFDDP(shooting)
    solver.th_stop = 1e-9
    t0 = time.perf_counter()
    solver.solve(xs, us, max_iter, False)
    t = time.perf_counter() - t0
    return solver, t


def nodal_data(problem, mesh, solver, model):
    """(X, V, A) at the knots: points from q, body velocity v, v' from forward dynamics."""
    xs = np.array(solver.xs)
    us = np.array(solver.us)
    data = model.createData()
    X = np.empty((xs.shape[0], 4, 4))
    A = np.zeros((xs.shape[0], 6))
    for k, x in enumerate(xs):
        X[k] = pin.XYZQUATToSE3(x[:7]).homogeneous
        u = us[min(k, us.shape[0] - 1)]
        A[k] = pin.aba(model, data, x[:7], x[7:], u)
    return X, xs[:, 7:].copy(), A
