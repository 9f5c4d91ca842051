"""The configuration-space protocol every planner space implements.

A space is a manifold G with a group-like retraction (Pinocchio's conventions):

    integrate(x, v) = x ⊕ v      (x·Exp(v) on a Lie group, ``pin.integrate`` for a robot)
    difference(x0, x1) = x1 ⊖ x0 (log(x0⁻¹x1), ``pin.difference``)

tangent vectors are body velocities of dimension ``dim`` (nv), and a Riemannian metric
gives the covariant acceleration D²x/dt² = covariant_acceleration(x, v, v'). The direct
method interpolates in the exponential charts of ``algebra`` (the Lie bracket of the
tangent space: zero on Rⁿ and on revolute / prismatic joints, so(3), se(2), se(3)
blocks for spherical, planar and free-flyer joints).

What a space can do beyond that is declared, not sniffed:

- ``transcription``: None for the constant-metric Lie groups, whose energy, gradient and
  Gauss–Newton blocks come from :mod:`planner.discretisation` (and the compiled kernels);
  otherwise an object with ``evaluate`` and ``clearance`` of the same signature (a robot's
  joint space, whose metric M(q) varies).
- ``velocity_constraint``: None, or a :class:`~planner.constraint.VelocityConstraint`
  (body-velocity components that must vanish: the unicycle's knife edge vy = 0); the direct
  method then runs the SQP of :mod:`planner.constraint` on ``transcription`` (a
  :class:`~planner.constraint.solve.ConstrainedHermite`), started from ``relaxed()``, the
  same space without the constraint.
- ``supports_world_shapes``: Box and Cylinder act on it (a robot's collision geometry).
- ``supports_certificate`` / ``supports_shooting``: :func:`planner.certify` and
  ``method="shooting"`` / ``"paper"`` apply.
- ``kernel_id``: the group of the compiled kernels (:mod:`planner.kernels`), or None (no
  compiled path); a class attribute, so subclasses inherit it (the Unicycle SE(2)'s).
- ``group_kind``: the Lie group the points are elements of, ``"Euclidean"``, ``"SO3"``,
  ``"SE2"`` or ``"SE3"`` (inherited likewise: the Unicycle's is ``"SE2"``), or None (a
  robot's joint space); the drawings and plots choose by it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ProblemError


class Space:
    """Base class of the planner's configuration spaces (see the module docstring).

    Attributes:
        name: readable name.
        dim: tangent dimension n (= nv).
        point_shape: shape of one internal point.
        position_dim: dimension of the position a Sphere obstacle acts on (0: none).
    """

    name: str = "space"
    dim: int
    point_shape: tuple[int, ...]
    position_dim: int = 0
    rotation_slice: slice | None = None
    unwrapped_heading: bool = False
    transcription = None
    velocity_constraint = None
    supports_world_shapes: bool = False
    supports_certificate: bool = True
    supports_shooting: bool = True
    kernel_id: int | None = None
    group_kind: str | None = None
    #: relative resolution of the energy's evaluation with obstacles beyond floating-point
    #: rounding (a robot's distances come from GJK/EPA on convex hulls, accurate to about
    #: 1e-9 relative); the direct method's rounding-floor stop uses it
    cost_resolution: float = 0.0
    #: the direct method's default relative step tolerance
    default_tol: float = 1e-8
    #: closed-form batched J_r(ξ)⁻¹ of the charts, or None (the series is inverted)
    closed_form_right_jacobian_inv = None
    #: closed-form batched bound of ‖ad_ξ‖₂, or None (the Frobenius norm bounds it)
    ad_norm_bound = None

    # ---- geometry --------------------------------------------------------------------------
    def integrate(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:  # pragma: no cover
        """x ⊕ v, batched."""
        raise NotImplementedError

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:  # pragma: no cover
        """x1 ⊖ x0, batched."""
        raise NotImplementedError

    @property
    def algebra(self):  # pragma: no cover - abstract
        """The tangent space's Lie bracket: an object with ``ad_matrix(u)`` (..., n, n) and
        ``bracket(u, w)``, batched."""
        raise NotImplementedError

    def covariant_acceleration(self, x: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """D²x/dt² of a curve with point x, body velocity v and v' = a, batched."""
        raise NotImplementedError  # pragma: no cover

    def nearest_representative(self, g: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """The representative of the configurations g nearest to ``reference`` (on SE(2)
        the heading shifted by a multiple of 2π; elsewhere g itself)."""
        return np.array(g, dtype=float)

    def configuration_distance(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Distance between configurations, batched (a norm of their difference)."""
        d = self.difference(x0, self.nearest_representative(x1, x0))
        return np.linalg.norm(d, axis=-1)

    # ---- obstacles --------------------------------------------------------------------------
    def check_waypoints(self, waypoints: np.ndarray, obstacles: Sequence, t=None) -> None:
        """Raise ProblemError naming the first waypoint inside (or on) an obstacle (a moving
        one at the waypoint's time ``t`` since T_0)."""
        for j, ob in enumerate(obstacles):
            clr = ob.clearance(self, waypoints, t)
            lvl = ob.level(self, waypoints, t)
            for i in range(waypoints.shape[0]):
                if lvl[i] <= 0 or clr[i] <= 0:
                    where = "on" if abs(clr[i]) < 1e-12 else "inside"
                    when = f" at t = {t[i]:.6g} s" if ob.moving and t is not None else ""
                    raise ProblemError(
                        f"waypoints[{i}]: {where} obstacle {j}{when} ({ob.kind}, clearance "
                        f"{clr[i]:+.3g} {ob.unit})"
                    )

    def obstacle_clearances(self, obstacles: Sequence, x: np.ndarray, t=None) -> np.ndarray:
        """Signed clearance of the points x (at times t since T_0 for moving obstacles) to
        each obstacle, shape (len(obstacles), ...)."""
        return np.array([ob.clearance(self, x, t) for ob in obstacles])

    def check_trajectory(self, trajectory) -> None:
        """Raise SolverError if a trajectory breaks a limit of the space itself (a robot's
        joint limits, its self-collision pairs); nothing by default."""

    def own_certificate(self, problem, trajectory):
        """The space's own optimality certificate (a constrained condition), or None for
        :func:`planner.certify`'s Riemannian one."""
        return None

    def solver_for(self, method: str):
        """The space's own solver for ``method`` (a callable like ``solve_direct``), or
        None for the shared one."""
        return None

    #: the discrete homotopy choice of each segment that explore=True searches: "rotation"
    #: (the short or the long way round: SO3, SE3), "winding" (the heading ±2π: SE2 and the
    #: Unicycle), or None
    homotopy: str | None = None
    #: explore=True solves from several sampling-based seeds (a robot in clutter) instead of
    #: enumerating discrete homotopy choices
    sampled_homotopies: bool = False
    #: the space's own repair of a colliding initial guess, a callable
    #: (problem, mesh, X, V, A, sides) → (X, V, A), or None for the direct method's
    #: push-out of points out of the obstacles (positions and rotations)
    guess_repair = None
    #: an obstacle's clearance changes no faster than the body velocity's norm |v| (a
    #: sphere's |p − c| − ρ: |ṗ| ≤ |v|; an orientation's: |ω| ≤ |v|), which bounds the
    #: clearance between samples (:meth:`planner.trajectory.Trajectory.speed_bound`); False
    #: where it does not (a robot's links move with the joint speeds times lever arms)
    clearance_follows_speed: bool = True
    #: pushes a solution resampled on a finer mesh clear where it dips into an obstacle
    #: between its old quadrature points, a callable (problem, mesh, X, V, A) → (X, V, A)
    #: or None (it failed); None here: spaces without their own ``guess_repair`` use the
    #: push-out, spaces with one start anew from it
    resample_repair = None

    # ---- user types ---------------------------------------------------------------------------
    def parse_point(self, p, name: str) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def parse_waypoint(self, p, name: str, previous, obstacles, t: float | None = None) -> np.ndarray:
        """A waypoint from user input, knowing the previous (parsed) one, the obstacles and
        its time ``t`` [s since T_0] (a robot's FramePose is solved by inverse kinematics
        from there, clear of the moving obstacles where they are at t)."""
        return self.parse_point(p, name)

    def parse_velocity(self, v, name: str) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def to_user_point(self, g: np.ndarray):
        """Internal point (one, not batched) to the user type."""
        return np.array(g, dtype=float)

    def to_user_points(self, g: np.ndarray):
        """Internal points (batched) to the user type: a stacked array, or a list where the
        user type is an object (pin.SE3)."""
        return np.array(g, dtype=float)

    def to_user_velocity(self, v: np.ndarray):
        """Internal body velocity (one) to the user type."""
        return np.array(v, dtype=float)

    def configuration(self, g: np.ndarray) -> np.ndarray:
        """Pinocchio-layout configuration vectors q, batched."""
        return np.array(g, dtype=float)

    def report_lines(self, trajectory) -> list[str]:
        """Extra lines for :meth:`Trajectory.summary` (e.g. a robot's velocity limits)."""
        return []
