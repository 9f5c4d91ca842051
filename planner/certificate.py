"""An optimality certificate: how well a trajectory satisfies the necessary conditions.

Computed from the trajectory's own evaluation ``traj.state(t) = (x, v, v', D²x)`` only (no
solver data), so it applies to any :class:`~planner.trajectory.Trajectory`:

* the residual of D⁴x + R(D²x, ẋ)ẋ − σ D²x + ½ Σ grad V_r(x, t) = 0 (a moving sphere's
  potential at each sample's own time: the same equation) at interior sample points of
  every knot interval (τ = ¼, ½, ¾, never at a knot or a waypoint), with, in body
  coordinates and D = d/dt + ∇_v,

      w₂ = D²x,  D³x = w₂' + ∇_v w₂,  D⁴x = w₂'' + ∇_{v'} w₂ + ∇_v w₂' + ∇_v(D³x),

  w₂' and w₂'' by 5-point central differences in time of traj.state(t)[3] with a step of
  h/16 (h the knot interval), so the stencil stays inside the interval where the curve is
  smooth; reported per segment as the maximum metric norm, absolute and relative to the
  size of the equation's terms;
* the jump of D²x at every interior waypoint (one-sided limits by 5-point extrapolation);
* waypoint errors, end-velocity errors, the minimum clearance to each obstacle (on a grid
  16 times finer than the knots), and J by term (5-point Gauss quadrature of traj.state).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .discretisation import GAUSS_TAU, GAUSS_WEIGHTS
from .obstacles import potential_gradient_at
from .problem import Problem
from .errors import ProblemError

if TYPE_CHECKING:  # pragma: no cover
    from .trajectory import Trajectory

_C1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
_C2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0
_EXTRAP = np.array([5.0, -10.0, 10.0, -5.0, 1.0])  # f(0) from f(1..5), exact for quartics


@dataclass
class Certificate:
    """Residuals of the necessary conditions of one trajectory.

    Attributes:
        method: the trajectory's solver (traj.info.method).
        residual: per segment, max ‖D⁴x + R(D²x, ẋ)ẋ − σD²x + ½ΣgradV‖ over the samples.
        residual_scale: per segment, max of the sum of the terms' norms (for the relative
            residual).
        jumps: ‖D²x(T_i⁺) − D²x(T_i⁻)‖ at the interior waypoints.
        jump_scale: ‖D²x(T_i)‖ at the interior waypoints.
        waypoint_errors: distance of x(T_i) to each waypoint.
        end_velocity_errors: (|v(T_0) − v0|, |v(T_N) − vT|).
        clearance: minimum clearance to each obstacle (obstacle's unit).
        cost: J by the certificate's own quadrature; cost_terms: J by term.
        samples: number of residual samples.
    """

    method: str
    residual: np.ndarray
    residual_scale: np.ndarray
    jumps: np.ndarray
    jump_scale: np.ndarray
    waypoint_errors: np.ndarray
    end_velocity_errors: tuple
    clearance: np.ndarray
    cost: float
    cost_terms: dict = field(default_factory=dict)
    samples: int = 0

    @property
    def relative_residual(self) -> np.ndarray:
        """Per-segment residual / scale of the equation's terms."""
        return self.residual / np.maximum(self.residual_scale, 1e-300)

    @property
    def max_residual(self) -> float:
        return float(np.max(self.residual))

    @property
    def max_relative_residual(self) -> float:
        return float(np.max(self.relative_residual))

    @property
    def max_jump(self) -> float:
        return float(np.max(self.jumps)) if self.jumps.size else 0.0

    def __str__(self) -> str:
        lines = [f"certificate ({self.method}), {self.samples} residual samples"]
        lines.append(f"  {'segment':>8s} {'residual':>12s} {'relative':>12s} {'scale':>12s}")
        for i, (r, s) in enumerate(zip(self.residual, self.residual_scale)):
            lines.append(f"  {i:>8d} {r:12.3e} {r / max(s, 1e-300):12.3e} {s:12.3e}")
        if self.jumps.size:
            lines.append(f"  {'waypoint':>8s} {'|jump D2x|':>12s} {'|D2x|':>12s}")
            for i, (j, s) in enumerate(zip(self.jumps, self.jump_scale)):
                lines.append(f"  {i + 1:>8d} {j:12.3e} {s:12.3e}")
        lines.append(f"  max waypoint error: {np.max(self.waypoint_errors):.3e}")
        e0, e1 = self.end_velocity_errors
        lines.append(f"  end-velocity errors: {e0:.3e}, {e1:.3e}")
        for j, c in enumerate(self.clearance):
            lines.append(f"  clearance to obstacle {j}: {c:.6g}")
        lines.append(f"  J = {self.cost:.10g}  (" + ", ".join(f"{k} {v:.6g}" for k, v in self.cost_terms.items()) + ")")
        return "\n".join(lines)


def _residual_samples(problem: Problem, traj: Trajectory, taus=(0.25, 0.5, 0.75), frac=1.0 / 16):
    space = problem.space
    m = space.metric
    mesh = traj.mesh
    M = mesh.num_intervals
    tau = np.asarray(taus)
    t0 = mesh.knots[:-1, None] + tau[None, :] * mesh.h[:, None]  # (M, S)
    eps = frac * mesh.h[:, None]
    off = np.arange(-2, 3)
    ts = t0[..., None] + eps[..., None] * off  # (M, S, 5)
    x, v, a, w2 = traj.state(ts)
    xc, vc, ac = x[:, :, 2], v[:, :, 2], a[:, :, 2]
    w2c = w2[:, :, 2]
    dw2 = np.einsum("j,msjn->msn", _C1, w2) / eps[..., None]
    ddw2 = np.einsum("j,msjn->msn", _C2, w2) / (eps**2)[..., None]
    con = m.connection
    w3 = dw2 + con(vc, w2c)
    d4 = ddw2 + con(ac, w2c) + con(vc, dw2) + con(vc, w3)
    curv = m.curvature(w2c, vc, vc)
    # ∇V(x, t) at each sample's own time (a moving sphere's centre there)
    grad = potential_gradient_at(space, problem.obstacles, xc, t0 - problem.times[0])
    r = d4 + curv - problem.sigma * w2c + 0.5 * grad

    def norm(u):
        return np.sqrt(np.maximum(m.inner(u, u), 0.0))

    scale = norm(d4) + norm(curv) + problem.sigma * norm(w2c) + 0.5 * norm(grad)
    seg = mesh.segment_of_interval
    N = problem.num_segments
    res = np.array([np.max(norm(r)[seg == i]) for i in range(N)])
    sc = np.array([np.max(scale[seg == i]) for i in range(N)])
    return res, sc, M * tau.size


def _jumps(problem: Problem, traj: Trajectory):
    space = problem.space
    m = space.metric
    mesh = traj.mesh
    wk = mesh.waypoint_knots[1:-1]
    if wk.size == 0:
        return np.zeros(0), np.zeros(0)
    T = mesh.knots[wk]
    epl = mesh.h[wk - 1] / 64
    epr = mesh.h[wk] / 64
    j = np.arange(1, 6)
    left = traj.state(T[:, None] - epl[:, None] * j)[3]
    right = traj.state(T[:, None] + epr[:, None] * j)[3]
    wl = np.einsum("j,kjn->kn", _EXTRAP, left)
    wr = np.einsum("j,kjn->kn", _EXTRAP, right)
    d = wr - wl
    jump = np.sqrt(np.maximum(m.inner(d, d), 0.0))
    mid = 0.5 * (wl + wr)
    return jump, np.sqrt(np.maximum(m.inner(mid, mid), 0.0))


def _cost(problem: Problem, traj: Trajectory):
    mesh = traj.mesh
    m = problem.space.metric
    t = mesh.knots[:-1, None] + GAUSS_TAU[None, :] * mesh.h[:, None]
    om = mesh.h[:, None] * GAUSS_WEIGHTS[None, :]
    x, v, _, w2 = traj.state(t)
    terms = {
        "acceleration": float(0.5 * np.sum(om * m.inner(w2, w2))),
        "velocity": float(0.5 * problem.sigma * np.sum(om * m.inner(v, v))),
    }
    for j, ob in enumerate(problem.obstacles):
        terms[f"obstacle {j}"] = float(0.5 * np.sum(om * ob.value(problem.space, x, t - problem.times[0])))
    return float(sum(terms.values())), terms


def _clearance(problem: Problem, traj: Trajectory, per_interval: int = 16):
    if not problem.obstacles:
        return np.zeros(0)
    mesh = traj.mesh
    tau = np.arange(per_interval) / per_interval
    t = np.concatenate([(mesh.knots[:-1, None] + tau[None, :] * mesh.h[:, None]).reshape(-1), mesh.knots[-1:]])
    x = traj.state(t)[0]
    ts = t - problem.times[0]
    return np.array([float(np.min(ob.clearance(problem.space, x, ts))) for ob in problem.obstacles])


@dataclass
class UnicycleCertificate:
    """The constrained necessary condition E = λ'Y + λS(v) of a Unicycle trajectory
    (:func:`planner.unicycle.unicycle_residual`): per segment the residual (metric norm,
    absolute and relative to max(1, max‖E‖)) and the range of the fitted λ, and the
    knife-edge violation max |vy| (from finite differences of the positions, and of the
    returned velocities) at 1 kHz. ``data`` is unicycle_residual's dict."""

    method: str
    data: dict
    clearance: np.ndarray
    cost: float
    cost_terms: dict = field(default_factory=dict)

    @property
    def residual(self) -> np.ndarray:
        return np.array([s["residual"] for s in self.data["segments"]])

    @property
    def relative_residual(self) -> np.ndarray:
        return np.array([s["relative"] for s in self.data["segments"]])

    @property
    def max_residual(self) -> float:
        return float(self.data["max_residual"])

    @property
    def max_relative_residual(self) -> float:
        return float(self.data["max_relative"])

    @property
    def constraint_violation(self) -> float:
        return float(self.data["constraint_violation"])

    @property
    def waypoint_errors(self) -> float:
        return self.data["waypoint_error"]

    def __str__(self) -> str:
        d = self.data
        lines = [f"certificate ({self.method}), constrained condition E = lambda' Y + lambda S(v)"]
        lines.append(f"  {'segment':>8s} {'residual':>12s} {'relative':>12s} {'lambda min':>12s} {'lambda max':>12s}")
        for sgm in d["segments"]:
            if sgm["degenerate"]:
                lines.append(f"  {sgm['segment']:>8d} {'degenerate: S(v) = 0, no information on lambda':>52s}")
                continue
            lo, hi = sgm["lambda_range"]
            lines.append(f"  {sgm['segment']:>8d} {sgm['residual']:12.3e} {sgm['relative']:12.3e} {lo:12.5g} {hi:12.5g}")
        lines.append(f"  constraint violation max |vy| at 1 kHz: {d['constraint_violation']:.3e} (finite differences "
                     f"of the positions), {d['vy_max']:.1e} (returned velocities)")
        lines.append(f"  max waypoint error: {d['waypoint_error']:.3e}; end-velocity error: {d['end_velocity_error']:.3e}")
        for j, c in enumerate(self.clearance):
            lines.append(f"  clearance to obstacle {j}: {c:.6g}")
        lines.append(f"  J = {self.cost:.10g}  (" + ", ".join(f"{k} {v:.6g}" for k, v in self.cost_terms.items()) + ")")
        return "\n".join(lines)


def certify(problem: Problem, traj: Trajectory) -> Certificate:
    """The :class:`Certificate` of ``traj`` as a solution of ``problem`` (for a Unicycle
    problem a :class:`UnicycleCertificate` of the constrained condition)."""
    space = problem.space
    if not space.supports_certificate:
        raise ProblemError(
            f"certify: the necessary-condition certificate is not implemented on {space.name} "
            f"(configuration-dependent metric); check the trajectory's cost, clearance and "
            f"waypoint errors instead"
        )
    own = space.own_certificate(problem, traj)
    if own is not None:
        return own
    res, sc, ns = _residual_samples(problem, traj)
    jumps, jsc = _jumps(problem, traj)
    cost, terms = _cost(problem, traj)
    return Certificate(
        method=traj.info.method,
        residual=res,
        residual_scale=sc,
        jumps=jumps,
        jump_scale=jsc,
        waypoint_errors=np.asarray(traj.waypoint_errors()),
        end_velocity_errors=traj.end_velocity_errors(),
        clearance=_clearance(problem, traj),
        cost=cost,
        cost_terms=terms,
        samples=ns,
    )
