"""A solved trajectory: a C² function of time on the group.

Evaluation at any t ∈ [T_0, T_N] (scalar or array) uses the C² quintic-Hermite
exponential-chart interpolant of the nodal data (see :mod:`planner.interpolation`), so a
controller can sample it at any rate: point, body velocity v [(m/s, rad/s)], body
acceleration v' and covariant acceleration D²x = v' + ∇_v v, all continuous across knots
and waypoints.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import clearance_bound, compiled
from .errors import ProblemError
from .discretisation import Mesh, evaluate_curve, fine_clearance
from .interpolation import chart_curve, curve_state, hermite_basis
from .problem import Problem


@dataclass
class SolverInfo:
    """What the solver did: method, iterations, final residual, cost history, time [s]."""

    method: str
    iterations: int = 0
    residual: float = float("nan")
    cost_history: list = field(default_factory=list)
    solve_time: float = float("nan")
    converged: bool = True
    notes: dict = field(default_factory=dict)


def checked_times(t, t0: float, tf: float) -> np.ndarray:
    """t as an array, or ProblemError if any time is NaN or outside [t0, tf] (a relative
    1e-9 slack at the ends)."""
    t = np.asarray(t, dtype=float)
    tol = 1e-9 * max(1.0, abs(tf))
    if np.any(~np.isfinite(t)) or np.any(t < t0 - tol) or np.any(t > tf + tol):
        raise ProblemError(f"t: outside the trajectory's time range [{t0}, {tf}]: {t}")
    return t


#: Trajectory.contact_clearance (robots): the clearance's rate estimate over the largest sampled rate
SLOPE_SAFETY = 2.0
#: Trajectory.contact_clearance: the shortest sub-interval it samples [s], and the most
#: sub-intervals it samples in one round (a curve sliding along a surface a micron away
#: would otherwise double them every round)
MIN_SPACING = 1e-6
MAX_REFINED = 20000


class Trajectory:
    """A C² trajectory through nodal data (X, V, A) on a knot mesh.

    Attributes:
        problem: the :class:`~planner.problem.Problem` it solves.
        times: knot times [s].
        cost: J of this trajectory (Gauss quadrature of the interpolant).
        cost_terms: J by term: ``acceleration``, ``velocity``, ``obstacle j``.
        info: :class:`SolverInfo`.
    """

    def __init__(self, problem: Problem, mesh: Mesh, X, V, A, info: SolverInfo | None = None):
        self._set(problem, mesh, X, V, A, info, evaluate_curve(problem, mesh, X, V, A))

    @classmethod
    def _from_evaluation(cls, problem: Problem, mesh: Mesh, X, V, A, info, ev) -> Trajectory:
        """The trajectory through (X, V, A) whose :func:`evaluate_curve` result ``ev`` the
        solver already has (same attributes as the constructor, without evaluating again)."""
        self = cls.__new__(cls)
        self._set(problem, mesh, X, V, A, info, ev)
        return self

    def _set(self, problem, mesh, X, V, A, info, ev) -> None:
        self.problem = problem
        self.space = problem.space
        self.mesh = mesh
        self.X = np.asarray(X, dtype=float)
        self.V = np.asarray(V, dtype=float)
        self.A = np.asarray(A, dtype=float)
        self.info = info or SolverInfo(method="given")
        self._chart = ev.chart
        self.cost = float(ev.cost)
        self.cost_terms = {k: float(v) for k, v in ev.cost_terms.items()}

    # ---- evaluation ---------------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        """Knot times [s]."""
        return self.mesh.knots

    @property
    def waypoint_times(self) -> np.ndarray:
        """The waypoint times T_0 … T_N of the problem this trajectory solves [s] (the
        optimised ones after ``solve(..., optimize_times=True)``)."""
        return self.problem.times

    @property
    def t0(self) -> float:
        return float(self.mesh.knots[0])

    @property
    def tf(self) -> float:
        return float(self.mesh.knots[-1])

    def _check_t(self, t) -> np.ndarray:
        return checked_times(t, self.t0, self.tf)

    def state(self, t):
        """Internal arrays (x, v, v', D²x) at times t (any shape), batched."""
        t = self._check_t(t)
        if compiled.supports_space(self.space):
            return compiled.curve_states(self.space, self.mesh, self.X, self.V, self.A, self._chart, t)
        k, tau = self.mesh.locate(t)
        h = self.mesh.h[k]
        B = hermite_basis(tau, h)
        xih, d1, s1 = (c[k] for c in self._chart)
        xi, dxi, ddxi = chart_curve(self.space, B, self.V[k], self.A[k], xih, d1, s1)
        return curve_state(self.space, self.X[k], xi, dxi, ddxi)

    def __call__(self, t):
        """Point at t: the waypoints' type for a scalar t (pin.SE3, 3x3 matrix, ndarray);
        for an array of times, a list of those (SE3) or a stacked ndarray."""
        x = self.state(t)[0]
        if np.ndim(t) == 0:
            return self.space.to_user_point(x)
        return self.space.to_user_points(x)

    def velocity(self, t):
        """Body velocity at t (pin.Motion on SE3 for a scalar t; else an (..., n) array)."""
        v = self.state(t)[1]
        return self.space.to_user_velocity(v) if np.ndim(t) == 0 else v

    def body_acceleration(self, t) -> np.ndarray:
        """dv/dt, the derivative of the body velocity, (..., n)."""
        return self.state(t)[2]

    def covariant_acceleration(self, t):
        """D²x/dt² in body coordinates, (..., n) (pin.Motion on SE3 for a scalar t)."""
        w = self.state(t)[3]
        return self.space.to_user_velocity(w) if np.ndim(t) == 0 else w

    def points(self, t) -> np.ndarray:
        """Internal point arrays at t (4x4 on SE3, 3x3 on SO3, (x, y, θ) on SE2, q on a
        JointSpace)."""
        return self.state(t)[0]

    def configurations(self, t) -> np.ndarray:
        """Pinocchio-layout configuration vectors q at t (free-flyer xyz+quat on SE3,
        quaternion on SO3, (x, y, cos θ, sin θ) on SE2)."""
        return self.space.configuration(self.points(t))

    def positions(self, t) -> np.ndarray:
        """Position part p(x(t)) [m] (SE3 translation, SE2 (x, y), Rⁿ point)."""
        return self.space.position(self.points(t))

    def sample(self, rate: float = 1000.0) -> dict:
        """Sample uniformly at ``rate`` [Hz]: dict of arrays t, x, v, dv, w2, q."""
        n = int(np.floor((self.tf - self.t0) * rate + 1e-9)) + 1
        t = self.t0 + np.arange(n) / rate
        x, v, a, w2 = self.state(t)
        return {"t": t, "x": x, "v": v, "dv": a, "w2": w2, "q": self.space.configuration(x)}

    # ---- diagnostics ----------------------------------------------------------------------
    def clearance(self, samples_per_interval: int = 8) -> np.ndarray:
        """Minimum signed clearance to each obstacle over the whole trajectory, checked on a
        grid ``samples_per_interval`` times finer than the knots [m or rad]."""
        cache = self.__dict__.setdefault("_clearance", {})
        if samples_per_interval not in cache:
            cache[samples_per_interval] = fine_clearance(
                self.problem, self.mesh, self.X, self.V, self.A, samples_per_interval, self._chart)
        return cache[samples_per_interval]

    def interval_clearance(self, samples_per_interval: int = 16) -> np.ndarray:
        """Minimum signed clearance to each obstacle on each knot interval, on a grid
        ``samples_per_interval`` times finer than the knots, (len(obstacles), intervals);
        also fills :meth:`clearance` for that grid."""
        return self._grid_clearance(samples_per_interval)[1].min(axis=2)

    def _grid_clearance(self, n: int):
        """(t (intervals, n + 1), c (len(obstacles), intervals, n + 1)): the grid n times finer
        than the knots and the clearances on it (fills :meth:`clearance` for that grid)."""
        tau = np.linspace(0.0, 1.0, n + 1)
        t = self.mesh.knots[:-1, None] + self.mesh.h[:, None] * tau[None, :]
        c = self.space.obstacle_clearances(self.problem.obstacles, self.points(t.ravel()),
                                           t.ravel() - self.problem.times[0])
        c = c.reshape(len(self.problem.obstacles), self.mesh.num_intervals, n + 1)
        self.__dict__.setdefault("_clearance", {})[n] = c.min(axis=(1, 2), initial=np.inf)
        return t, c

    def speed_bound(self) -> np.ndarray | None:
        """A bound on the body velocity's norm |v| on each knot interval [m/s, rad/s], from
        the nodal data (:func:`planner.clearance_bound.speed_bound`). None where the space's
        clearances do not follow the body velocity (a robot), or the curve is not the
        Hermite chart curve of (X, V, A) with its chart data."""
        if not (self.space.clearance_follows_speed and self.nodal_curve) or self._chart is None or len(self._chart) != 3:
            return None  # (a constrained space's plain trajectory keeps (S_left, S_right) in the chart slot)
        return clearance_bound.speed_bound(self.mesh.h, self.V, self.A, self._chart, compiled.supports_space(self.space))

    def proven_clear(self) -> bool:
        """True if the curve is outside every obstacle at every t, proved from its knots'
        clearances and :meth:`speed_bound` (:func:`planner.clearance_bound.proven_clear`);
        False where that test does not prove it (then :meth:`contact_clearance` decides).
        Cached."""
        if "_proven_clear" not in self.__dict__:
            self._proven_clear = bool(self.nodal_curve) and clearance_bound.proven_clear(
                self.problem, self.mesh, self.X, self.V, self.A, self._chart)
        return self._proven_clear

    def contact_clearance(self, samples_per_interval: int = 16) -> np.ndarray:
        """:meth:`interval_clearance` (len(obstacles), intervals), refined where the curve
        may dip into an obstacle between the samples: a curve that grazes an obstacle's
        edge or corner has a V-shaped clearance profile whose dip can fall between them (a
        Panda hand 0.12 mm into a box over 0.9 ms, between samples 1.25 ms apart that read
        0.08 and 0.013 mm). Between two samples (t_a, c_a), (t_b, c_b) the clearance is at
        least (c_a + c_b)/2 − L(t_b − t_a)/2 if its rate stays below L: L is
        :meth:`speed_bound` plus the obstacle's own speed where the space has one (free
        bodies: a bound), else :data:`SLOPE_SAFETY` × the largest rate between the
        interval's samples and its neighbours' (robots: an estimate). Sub-intervals whose
        bound is not positive are halved and sampled at their midpoints, down to
        :data:`MIN_SPACING` [s] (at most :data:`MAX_REFINED` of them per round); the
        smallest sample found is the interval's clearance.
        Where every sample of the compiled grid is farther than the speed bound allows,
        its per-obstacle minima stand for every interval (one pass, as the plain grid
        check). Cached."""
        cache = self.__dict__.setdefault("_contact_clearance", {})
        if samples_per_interval in cache:
            return cache[samples_per_interval]
        O, M = len(self.problem.obstacles), self.mesh.num_intervals
        n = samples_per_interval
        bound = self.speed_bound() if O else None
        if bound is not None:
            bound = bound + clearance_bound.obstacle_drift(self.problem)
            low = self.clearance(n)
            if np.min(low) > float(np.max(bound * self.mesh.h)) / n / 2:
                per = np.broadcast_to(low[:, None], (O, M)).copy()  # (lower bounds per interval)
                cache[n] = per
                return per
        t, c = self._grid_clearance(n)
        per = c.min(axis=2)
        if O and M:
            if bound is not None:
                L = np.broadcast_to(bound[None, :], (O, M))
            else:
                rate = np.abs(np.diff(c, axis=2)) / (self.mesh.h[None, :, None] / n)  # (O, M, n)
                L = rate.max(axis=2)
                Lp = np.pad(L, ((0, 0), (1, 1)), mode="edge")
                L = SLOPE_SAFETY * np.maximum(L, np.maximum(Lp[:, :-2], Lp[:, 2:]))

            def unproven(ca, cb, slope, dt):
                """Sub-intervals whose lower bound (c_a + c_b)/2 − slope·Δt/2 is not
                positive, both ends clear."""
                return (0.5 * (ca + cb) - 0.5 * slope * dt <= 0) & (ca > 0) & (cb > 0)

            # sub-intervals (obstacle, interval, t_a, t_b, c_a, c_b) whose bound is not positive
            j, m, k = np.nonzero(unproven(c[..., :-1], c[..., 1:], L[..., None], self.mesh.h[None, :, None] / n))
            ta, tb = t[m, k], t[m, k + 1]
            ca, cb = c[j, m, k], c[j, m, k + 1]
            while 0 < j.size <= MAX_REFINED and np.min(tb - ta) > MIN_SPACING:
                tm = 0.5 * (ta + tb)
                cm = np.empty(j.size)
                for jj in np.unique(j):  # each midpoint against its own obstacle only
                    sel = j == jj
                    cm[sel] = self.space.obstacle_clearances([self.problem.obstacles[jj]], self.points(tm[sel]),
                                                             tm[sel] - self.problem.times[0])[0]
                np.minimum.at(per, (j, m), cm)
                # both halves, kept where their bound is still not positive and both ends clear
                j2 = np.concatenate([j, j]); m2 = np.concatenate([m, m])
                ta2 = np.concatenate([ta, tm]); tb2 = np.concatenate([tm, tb])
                ca2 = np.concatenate([ca, cm]); cb2 = np.concatenate([cm, cb])
                keep = unproven(ca2, cb2, L[j2, m2], tb2 - ta2) & (per[j2, m2] > 0)
                j, m, ta, tb, ca, cb = j2[keep], m2[keep], ta2[keep], tb2[keep], ca2[keep], cb2[keep]
        cache[n] = per
        return per

    def clearance_profile(self, t) -> np.ndarray:
        """Signed clearance to each obstacle at times t, shape (len(obstacles), ...)."""
        t = np.asarray(t, dtype=float)
        return self.space.obstacle_clearances(self.problem.obstacles, self.points(t), t - self.problem.times[0])

    #: the curve passes through its nodal points X at the knots exactly (the Hermite chart
    #: curve does: x(t_k) = X_k·Exp(0)); subclasses with another curve set False
    nodal_curve: bool = True

    def max_waypoint_error(self) -> float:
        """The largest waypoint error: on a nodal curve the pinned knots against the
        waypoints (exact by construction, checked in O(N)); else :meth:`waypoint_errors`."""
        if self.nodal_curve:
            pinned = self.X[self.mesh.waypoint_knots]
            scale = np.max(np.abs(pinned), initial=1.0)
            if np.max(np.abs(pinned - self.problem.waypoints)) <= 1e-14 * scale:
                return 0.0
        return float(np.max(self.waypoint_errors()))

    def waypoint_errors(self) -> np.ndarray:
        """Metric distance between x(T_i) and each waypoint (as configurations: on SE(2) the
        heading modulo 2π)."""
        x = self.points(self.problem.times)
        return self.space.configuration_distance(x, self.problem.waypoints)

    def end_velocity_errors(self) -> tuple[float, float]:
        """|v(T_0) − v0| and |v(T_N) − vT| (Euclidean norm of body-velocity coordinates)."""
        v = self.state(np.array([self.t0, self.tf]))[1]
        return float(np.linalg.norm(v[0] - self.problem.v0)), float(np.linalg.norm(v[1] - self.problem.vT))

    def summary(self) -> str:
        """A short readable report: J by term, clearances, errors, solver info."""
        lines = [f"{self.info.method}: J = {self.cost:.6g}  ({self.mesh.num_intervals} intervals)"]
        for k, v in self.cost_terms.items():
            lines.append(f"  {k:>14s}: {v:.6g}")
        for j, c in enumerate(self.clearance()):
            ob = self.problem.obstacles[j]
            lines.append(f"  clearance to obstacle {j} ({ob.kind}): {c:.4g} {ob.unit}")
        e0, e1 = self.end_velocity_errors()
        lines.append(f"  max waypoint error: {np.max(self.waypoint_errors()):.2e}; end-velocity errors: {e0:.1e}, {e1:.1e}")
        lines.extend(self.space.report_lines(self))
        lines.append(
            f"  iterations: {self.info.iterations}, residual: {self.info.residual:.2e}, "
            f"solve time: {self.info.solve_time * 1e3:.1f} ms"
            + (" (includes the kernels' one-time compilation)" if self.info.notes.get("includes_compilation") else "")
            + (" (the numpy reference: the compiled kernels were being built in the background)"
               if self.info.notes.get("kernels_building") else "")
        )
        return "\n".join(lines)

    # ---- export ---------------------------------------------------------------------------
    def save_npz(self, path, rate: float = 100.0) -> Path:
        """Write knots, nodal data and a uniform sampling at ``rate`` [Hz] to a .npz file."""
        path = Path(path)
        s = self.sample(rate)
        np.savez(
            path,
            knots=self.times, X=self.X, V=self.V, A=self.A,
            t=s["t"], x=s["x"], v=s["v"], w2=s["w2"], q=s["q"], cost=self.cost,
        )
        return path

    def save_csv(self, path, rate: float = 100.0) -> Path:
        """Write t, configuration q (Pinocchio layout), body velocity and covariant
        acceleration sampled at ``rate`` [Hz] to a CSV file."""
        path = Path(path)
        s = self.sample(rate)
        n = self.space.dim
        nq = s["q"].shape[-1]
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t"] + [f"q{i}" for i in range(nq)] + [f"v{i}" for i in range(n)] + [f"w2_{i}" for i in range(n)])
            for i in range(s["t"].size):
                w.writerow([f"{s['t'][i]:.6f}"] + [f"{c:.12g}" for c in np.concatenate([s["q"][i], s["v"][i], s["w2"][i]])])
        return path

    def __repr__(self) -> str:
        return f"Trajectory({self.space!r}, {self.mesh.num_intervals} intervals, J={self.cost:.6g})"
