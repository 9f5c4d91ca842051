"""A robot's joint space: Pinocchio's configuration manifold with its kinetic-energy metric.

Points are configurations q (nq, Pinocchio's layout), tangent vectors are Pinocchio's
velocities v (nv, joint by joint; a free-flyer's is its body twist (linear [m/s],
angular [rad/s]), a planar joint's (vx, vy, ω), a spherical joint's body ω), and the group
operations are Pinocchio's: integrate(q, v) = ``pin.integrate``, difference(q0, q1) =
``pin.difference``. The configuration space is the product of the joints' Lie groups —
ℝ (revolute, prismatic), SO(2) (continuous), SE(2) (planar), SO(3) (spherical), SE(3)
(free-flyer) — whose algebra has a block-diagonal bracket; the direct method's
exponential charts q ⊕ ξ(t) and their right Jacobians use it.

Metrics:

- ``"kinetic"``: ⟨u, w⟩_q = uᵀ M(q) w, M = ``pin.crba``; the Levi-Civita covariant
  acceleration is D²q/dt² = M⁻¹ rnea₀(q, v, v') (``pin.rnea`` with zero gravity: M v' +
  C(q, v) v), so ½‖D²q‖² = ½ τᵀ M⁻¹ τ with τ = rnea₀(q, v, v').
- ``"identity"``: the left-invariant metric with 𝕀 = I joint by joint: D²q = v' + ∇_v v
  (just v' on revolute and prismatic joints: the clamped cubic spline per joint when σ = 0
  and there are no obstacles).

Obstacles (Sphere, Box, Cylinder) act on every collision geometry of the robot through
coal's signed distances (:mod:`planner.robot_collision`), and the robot's SRDF-enabled
self-collision pairs are kept apart the same way. A Sphere with a ``velocity`` is met at
each configuration's time (the queries of :class:`~planner.robot_collision.RobotCollision`
take the configurations' times: quadrature points, the fine-grid checks, the waypoints at
their times), and a colliding start is
repaired against it (:meth:`JointSpace._moving_guess`). Bounded joints carry a barrier that
keeps them strictly inside their position limits
(:func:`planner.joint_transcription.limit_barrier`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .errors import ProblemError, SolverError
from .frame_pose import FramePose, solve_frame_pose
from .groups import SE2, SE3, SO3, _as_float_array
from .joint_transcription import JointTranscription
from .metric import LeftInvariantMetric
from .robot_push import pushed_clear
from .space import Space

#: Pinocchio joint models (by ``shortname()``) and the Lie algebra of their tangent space
_ABELIAN = {
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
    "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned",
    "JointModelTranslation",
}
_VECTOR = {
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned", "JointModelTranslation",
}
_BLOCKS = {"JointModelPlanar": SE2, "JointModelSpherical": SO3, "JointModelFreeFlyer": SE3}


def _structure_constants(model: pin.Model) -> np.ndarray:
    """c[i, j] = [e_i, e_j] of the product algebra of the model's joints, (nv, nv, nv)."""
    nv = model.nv
    c = np.zeros((nv, nv, nv))
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        kind = joint.shortname()
        if kind in _ABELIAN:
            continue
        group = _BLOCKS.get(kind)
        if group is None:
            supported = sorted(_ABELIAN | set(_BLOCKS))
            raise ProblemError(
                f"robot: joint {model.names[jid]!r} is a {kind}, which the planner does not "
                f"support; supported joint models: {', '.join(supported)}"
            )
        s = slice(joint.idx_v, joint.idx_v + joint.nv)
        c[s, s, s] = group().structure_constants()
    return c


def _batched(f, out_dim: int, *arrays: np.ndarray) -> np.ndarray:
    """Apply the Pinocchio function f(a, b, ...) → (out_dim,) over broadcast leading axes."""
    batch = np.broadcast_shapes(*(a.shape[:-1] for a in arrays))
    flat = [np.broadcast_to(a, batch + a.shape[-1:]).reshape(-1, a.shape[-1]) for a in arrays]
    out = np.empty((flat[0].shape[0], out_dim))
    for k in range(out.shape[0]):
        out[k] = f(*(a[k] for a in flat))
    return out.reshape(batch + (out_dim,))


class JointSpace(Space):
    """A robot's configuration space (see the module docstring).

    Args:
        robot: a :class:`planner.Robot`.
        metric: ``"kinetic"`` (M(q), the default) or ``"identity"``.
        self_collision: keep the robot's SRDF-enabled self pairs apart (default True).
        influence: distance [m] beyond which a geometry pair contributes no potential
            (the barrier's C² cut-off); pairs farther apart cost nothing.
        limit_margin: width [rad or m] of the joint-limit barrier inside each bounded
            joint's range (capped at a tenth of the range).
        limit_tau: strength of the joint-limit barrier, in the cost's units.
    """

    supports_world_shapes = True
    sampled_homotopies = True
    cost_resolution = 1e-9
    default_tol = 1e-6
    supports_certificate = False
    supports_shooting = False
    position_dim = 3

    def __init__(
        self,
        robot,
        metric: str = "kinetic",
        self_collision: bool = True,
        influence: float = 0.1,
        limit_margin: float = 0.05,
        limit_tau: float = 1e-3,
    ):
        if metric not in ("kinetic", "identity"):
            raise ProblemError(f"metric: expected 'kinetic' or 'identity', got {metric!r}")
        for name, val in (("influence", influence), ("limit_margin", limit_margin), ("limit_tau", limit_tau)):
            if not np.isfinite(val) or val <= 0:
                raise ProblemError(f"{name}: expected a positive number, got {val!r}")
        self.robot = robot
        self.metric_name = metric
        self.self_collision = bool(self_collision)
        self.influence = float(influence)
        self.limit_tau = float(limit_tau)
        self.model = pin.Model(robot.model)
        self.model.gravity.setZero()  # rnea₀: the covariant acceleration needs no gravity
        self.nq = self.model.nq
        self.nv = self.dim = self.model.nv
        self.point_shape = (self.nq,)
        self.name = f"JointSpace({robot.name})"
        structure = _structure_constants(self.model)
        self._algebra = LeftInvariantMetric(structure, np.eye(self.nv))
        self.abelian = not np.any(structure)
        #: every joint is revolute or prismatic (q ∈ ℝⁿ, ⊕ is +)
        self.vector_space = all(
            self.model.joints[j].shortname() in _VECTOR for j in range(1, self.model.njoints)
        )
        # bounded scalar joints: their q index, v index, limits and barrier width
        lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
        idx_q, idx_v, widths, names = [], [], [], []
        for jid in range(1, self.model.njoints):
            j = self.model.joints[jid]
            if j.nq == 1 and j.nv == 1 and np.isfinite(lo[j.idx_q]) and np.isfinite(hi[j.idx_q]):
                idx_q.append(j.idx_q)
                idx_v.append(j.idx_v)
                widths.append(min(float(limit_margin), 0.1 * (hi[j.idx_q] - lo[j.idx_q])))
                names.append(self.model.names[jid])
        self.limit_q = np.array(idx_q, dtype=int)
        self.limit_v = np.array(idx_v, dtype=int)
        self.limit_width = np.array(widths)
        self.limit_names = names
        self.lower = lo
        self.upper = hi
        self.transcription = JointTranscription(self)
        self.guess_repair = self._sampled_guess
        self.resample_repair = pushed_clear
        self.clearance_follows_speed = False
        self._collisions = {}

    def __reduce__(self):
        return (
            _rebuild_joint_space,
            (self.robot, self.metric_name, self.self_collision, self.influence,
             float(self.limit_width.max(initial=0.05)), self.limit_tau),
        )

    # ---- geometry ------------------------------------------------------------------------
    @property
    def algebra(self):
        return self._algebra

    def integrate(self, x, v):
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        if self.vector_space:  # revolute and prismatic joints only: pin.integrate is q + v
            return x + v
        return _batched(lambda q, w: pin.integrate(self.model, q, w), self.nq, x, v)

    def difference(self, x0, x1):
        x0 = np.asarray(x0, dtype=float)
        x1 = np.asarray(x1, dtype=float)
        if self.vector_space:
            return x1 - x0
        return _batched(lambda a, b: pin.difference(self.model, a, b), self.nv, x0, x1)

    def covariant_acceleration(self, x, v, a):
        """D²q/dt²: M(q)⁻¹ rnea₀(q, v, a) (kinetic) or a + ∇_v v (identity), batched."""
        if self.metric_name == "identity":
            return a + self._algebra.connection(v, v)
        data = self.model.createData()

        def one(q, w, dw):
            tau = pin.rnea(self.model, data, q, w, dw)
            return np.linalg.solve(pin.crba(self.model, data, q), tau)

        return _batched(one, self.nv, np.asarray(x, float), np.asarray(v, float), np.asarray(a, float))

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg, kg m, kg m²] (symmetric), one configuration."""
        if self.metric_name == "identity":
            return np.eye(self.nv)
        M = pin.crba(self.model, self.model.createData(), np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def configuration_distance(self, x0, x1):
        return np.linalg.norm(self.difference(x0, x1), axis=-1)

    # ---- limits and collisions ---------------------------------------------------------------
    def collision(self, obstacles: Sequence):
        """The :class:`~planner.robot_collision.RobotCollision` of this robot against
        ``obstacles`` (and its enabled self pairs), built once per obstacle set (its
        queries take the configurations' times, where any moving sphere is)."""
        key = tuple(id(ob) for ob in obstacles)
        hit = self._collisions.get(key)
        if hit is None or hit[0] != list(obstacles):
            from .robot_collision import RobotCollision

            pairs = self.robot.self_collision_pairs if self.self_collision else ()
            rc = RobotCollision(self.robot.model, self.robot.collision_model, list(obstacles),
                      self_pairs=pairs, influence=self.influence)
            hit = self._collisions[key] = (list(obstacles), rc)
        return hit[1]

    def limit_margins(self, q: np.ndarray) -> np.ndarray:
        """Margins to the lower and upper limits of the bounded joints, (..., 2, k) [rad or m]."""
        qb = np.asarray(q)[..., self.limit_q]
        return np.stack([qb - self.lower[self.limit_q], self.upper[self.limit_q] - qb], axis=-2)

    def _sampled_guess(self, problem, mesh, X, V, A, seed=0, plan_time=2.0, **_):
        """A collision-free start from OMPL (RRTConnect per segment, shortcut, timed over
        the segment: :mod:`planner.seeding`) when the geodesic and the obstacle-free
        solution collide; with moving spheres :meth:`_moving_guess`."""
        from .seeding import sampled_seed, seed_nodal_data

        if any(ob.moving for ob in problem.obstacles):
            return self._moving_guess(problem, mesh, X, V, A, seed, plan_time)
        points = sampled_seed(problem, mesh, seed=seed, plan_time=plan_time)
        return seed_nodal_data(problem, mesh, points, verify=False)

    #: [s] added on each side of the time window in which a curve meets a moving sphere
    MOVING_WINDOW_PAD = 0.15

    def _moving_guess(self, problem, mesh, X, V, A, seed=0, plan_time=2.0):
        """A collision-free start against moving spheres: OMPL plans paths, not timed
        motions, so each moving sphere is replaced by a static proxy — a Cylinder holding
        every place its ball visits during a time window (the capsule swept from c(t_a) to
        c(t_b), radius ρ) — the path is planned and timed against the proxies
        (:func:`planner.seeding.sampled_seed`), and the timed curve is then verified against
        the moving spheres themselves (quadrature points and a grid 8 times finer than the
        knots, each at its time). The windows tried, in order: where the colliding curve
        (X, V, A) comes within the influence distance of the sphere, padded by
        :attr:`MOVING_WINDOW_PAD` (the sphere's path over the time the robot is near it);
        where it collides, unpadded (a shorter proxy, for a waypoint near the sphere's
        track); the problem's whole time span (the full sweep: conservative, every place
        the sphere ever is). The first seed that passes the check is returned.

        Raises:
            SolverError: no proxy gives a seed clear of the moving spheres.
        """
        from .direct import _clear
        from .discretisation import quadrature_times
        from .errors import SolverDiagnostics
        from .problem import Problem
        from .seeding import sampled_seed, seed_nodal_data
        from .shapes import Cylinder

        tau = np.linspace(0.0, 1.0, 9)
        x = self.transcription.points(mesh, X, V, A, tau).reshape(-1, self.nq)
        ts = quadrature_times(problem, mesh, tau).reshape(-1)
        clr = self.obstacle_clearances(problem.obstacles, x, ts)  # (O, S)
        span = float(problem.times[-1] - problem.times[0])
        pad = self.MOVING_WINDOW_PAD

        def proxy(ob, ta, tb):
            a, b = ob.center_at(ta), ob.center_at(tb)
            axis = b - a
            L = float(np.linalg.norm(axis))
            z = axis / L if L > 0 else np.array([0.0, 0.0, 1.0])
            e = np.eye(3)[int(np.argmin(np.abs(z)))]
            xax = np.cross(e, z)
            xax /= np.linalg.norm(xax)
            R = np.stack([xax, np.cross(z, xax), z], axis=1)
            return Cylinder(pin.SE3(R, 0.5 * (a + b)), ob.radius, L + 2 * ob.radius, ob.tau)

        def window(j, within, pad_):
            near = ts[clr[j] < within]
            if near.size == 0:
                near = ts[[int(np.argmin(clr[j]))]]
            return max(0.0, float(near.min()) - pad_), min(span, float(near.max()) + pad_)

        candidates = {"near window": (self.influence, pad), "collision window": (0.0, 0.0), "whole span": None}
        tried = []
        for label, spec in candidates.items():
            obs = []
            for j, ob in enumerate(problem.obstacles):
                if ob.moving:
                    ta, tb = (0.0, span) if spec is None else window(j, *spec)
                    obs.append(proxy(ob, ta, tb))
                else:
                    obs.append(ob)
            static = Problem.__new__(Problem)
            static.__dict__.update(problem.__dict__)
            static.obstacles = tuple(obs)
            static._derived = {}
            try:
                points = sampled_seed(static, mesh, seed=seed, plan_time=plan_time)
                Xs, Vs, As = seed_nodal_data(static, mesh, points, verify=False)
            except SolverError as exc:
                tried.append(f"{label}: {str(exc).splitlines()[0]}")
                continue
            if _clear(problem, mesh, Xs, Vs, As):
                return Xs, Vs, As
            tried.append(f"{label}: the timed seed meets a moving sphere")
        raise SolverError("no collision-free seed against the moving spheres (" + "; ".join(tried) + ")",
                          SolverDiagnostics(method="direct", message="moving guess repair failed"))

    def check_waypoints(self, waypoints, obstacles, t=None):
        """ProblemError naming the first waypoint in collision and the pair (a moving
        sphere at the waypoint's time ``t`` since T_0)."""
        rc = self.collision(obstacles)
        names = rc.pair_names()
        moving = any(ob.moving for ob in obstacles)
        for i, q in enumerate(waypoints):
            ti = None if t is None else float(np.asarray(t)[i])
            d = rc.distances(q, ti)
            if d.size and np.min(d) <= 0:
                p = int(np.argmin(d))
                a, b = names[p]
                when = f" at t = {ti:.6g} s" if moving and ti is not None and "moving" in b else ""
                raise ProblemError(
                    f"waypoints[{i}]: in collision{when}: {a} and {b} (signed distance {d[p]:+.4g} m)"
                )

    def obstacle_clearances(self, obstacles, x, t=None):
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1, self.nq)
        rc = self.collision(obstacles)
        tt = None if t is None else np.broadcast_to(np.asarray(t, float), x.shape[:-1]).reshape(-1)
        clr = rc.clearances(flat, t=tt)[:, : len(obstacles)]
        return clr.T.reshape((len(obstacles),) + x.shape[:-1])

    def self_clearance(self, x) -> np.ndarray:
        """Smallest signed distance over the enabled self-collision pairs at each point [m]
        (inf without pairs)."""
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1, self.nq)
        rc = self.collision(())
        if not rc.num_pairs:
            return np.full(flat.shape[0], np.inf).reshape(x.shape[:-1])
        return rc.clearances(flat)[:, -1].reshape(x.shape[:-1])

    def check_states(self, x: np.ndarray, what: str = "trajectory", self_collision_stride: int = 1) -> None:
        """SolverError if any configuration leaves the joint limits or (every
        ``self_collision_stride``-th one) self-collides."""
        x = np.asarray(x, dtype=float).reshape(-1, self.nq)
        if self.limit_q.size:
            m = self.limit_margins(x)
            if np.min(m) < 0:
                k, side, i = np.unravel_index(np.argmin(m), m.shape)
                jq = self.limit_q[i]
                raise SolverError(
                    f"{what} leaves the joint limits: q[{jq}] {'below' if side == 0 else 'above'} "
                    f"its limit by {-m[k, side, i]:.3g}"
                )
        if self.self_collision:
            rc = self.collision(())
            xs = x[::self_collision_stride]
            ok, i = rc.all_clear(xs) if rc.num_pairs else (True, -1)
            if not ok:
                raise SolverError(f"{what} self-collides (signed distance {np.min(rc.distances(xs[i])):.3g} m)")

    def check_trajectory(self, trajectory) -> None:
        """Joint limits on a grid 16 times finer than the knots, self-collision on a grid 4
        times finer (SolverError otherwise)."""
        tau = np.linspace(0.0, 1.0, 17)
        x = self.transcription.points(trajectory.mesh, trajectory.X, trajectory.V, trajectory.A, tau)
        self.check_states(x.reshape(-1, self.nq), "trajectory", self_collision_stride=4)

    # ---- user types --------------------------------------------------------------------------
    def parse_point(self, p, name):
        q = self.robot.check_configuration(p, name)
        if self.limit_q.size:
            m = self.limit_margins(q)
            if np.min(m) <= 0:
                side, i = np.unravel_index(np.argmin(m), m.shape)
                jq = self.limit_q[i]
                joint = self.limit_names[i]
                bound = self.lower[jq] if side == 0 else self.upper[jq]
                raise ProblemError(
                    f"{name}: joint {joint} = {q[jq]:.6g} is on its {'lower' if side == 0 else 'upper'} "
                    f"limit {bound:.6g}; waypoints must lie strictly inside the limits (the "
                    f"joint-limit barrier is infinite on them)"
                )
        return q

    def parse_waypoint(self, p, name, previous, obstacles, t=None):
        if isinstance(p, FramePose):
            start = self.robot.q_reference if previous is None else previous
            return solve_frame_pose(self, p, start, obstacles, name, t=t)
        return self.parse_point(p, name)

    def parse_velocity(self, v, name):
        arr = _as_float_array(v, name)
        if arr.shape != (self.nv,):
            raise ProblemError(f"{name}: expected a joint velocity of shape ({self.nv},), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ProblemError(f"{name}: contains NaN or inf: {arr}")
        return arr

    def report_lines(self, trajectory) -> list[str]:
        s = trajectory.sample(1000.0)
        vmax = np.max(np.abs(s["v"]), axis=0)
        lim = np.asarray(self.robot.velocity_limit, float)
        ratio = np.where(np.isfinite(lim) & (lim > 0), vmax / np.where(lim > 0, lim, 1.0), 0.0)
        i = int(np.argmax(ratio))
        lines = [f"  peak |v|: {vmax.max():.3g} (joint velocity {i}: {vmax[i]:.3g} of its limit "
                 f"{lim[i]:.3g}, {100 * ratio[i]:.0f} %)"]
        if self.limit_q.size:
            lines.append(f"  smallest joint-limit margin: {np.min(self.limit_margins(s['x'])):.3g}")
        if self.self_collision and self.robot.self_collision_pairs:
            lines.append(f"  smallest self-collision distance: {np.min(self.self_clearance(s['x'][::10])):.3g} m")
        return lines

    def __repr__(self):
        return f"JointSpace({self.robot.name!r}, metric={self.metric_name!r}, nq={self.nq}, nv={self.nv})"


def _rebuild_joint_space(robot, metric, self_collision, influence, limit_margin, limit_tau):
    return JointSpace(robot, metric, self_collision, influence, limit_margin, limit_tau)
