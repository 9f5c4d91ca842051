"""The dynamic interpolation problem (the paper's Problems 1 and 2), validated.

Minimise J(x) = ∫ ½ (‖D²x/dt²‖² + σ ‖dx/dt‖² + Σ_r V_r(x)) dt over C¹ curves with
x(T_i) = x_i at the given times and body velocities v0 at T_0 and vT at T_N.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ProblemError
from .space import Space
from .obstacles import Obstacle


class Problem:
    """A validated planning problem.

    Args:
        space: a :class:`~planner.space.Space` (Euclidean, SO3, SE2, SE3, Unicycle, JointSpace).
        times: waypoint times T_0 < … < T_N [s].
        waypoints: points x_0 … x_N, of the space's point type (on a JointSpace also
            :class:`~planner.frame_pose.FramePose`, solved by inverse kinematics nearest
            the previous waypoint).
        v0, vT: body velocities at T_0 and T_N.
        sigma: σ ≥ 0, weight of the velocity term [s⁻²].
        obstacles: potentials (Sphere, ForbiddenOrientation; Box, Cylinder on a JointSpace).

    Raises:
        ProblemError: naming the offending item, for any inadmissible input.
    """

    def __init__(
        self,
        space: Space,
        times: Sequence[float],
        waypoints: Sequence,
        v0,
        vT,
        sigma: float = 0.0,
        obstacles: Sequence[Obstacle] = (),
    ):
        if not isinstance(space, Space):
            raise ProblemError(
                f"space: expected a planner space (Euclidean, SO3, SE2, SE3, Unicycle, JointSpace), "
                f"got {type(space).__name__}"
            )
        self.space = space
        try:
            t = np.array(times, dtype=float)
        except (TypeError, ValueError):
            raise ProblemError(f"times: cannot be read as numbers: {times!r}") from None
        if t.ndim != 1 or t.size < 2:
            raise ProblemError(f"times: expected a 1-D sequence of at least 2 times, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ProblemError(f"times: contains NaN or inf: {t}")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            i = bad[0]
            raise ProblemError(
                f"times: not strictly increasing at times[{i + 1}] = {t[i + 1]} "
                f"(times[{i}] = {t[i]})"
            )
        self.times = t
        waypoints = list(waypoints) if not isinstance(waypoints, np.ndarray) else list(waypoints)
        if len(waypoints) != t.size:
            raise ProblemError(
                f"waypoints: got {len(waypoints)} waypoints for {t.size} times (they must match)"
            )
        self.obstacles = self._checked_obstacles(space, obstacles)
        parsed = []
        for i, p in enumerate(waypoints):
            previous = parsed[-1] if parsed else None
            parsed.append(space.parse_waypoint(p, f"waypoints[{i}]", previous, self.obstacles,
                                               t=float(t[i] - t[0])))
        self.waypoints = np.array(parsed)
        self.v0 = space.parse_velocity(v0, "v0")
        self.vT = space.parse_velocity(vT, "vT")
        try:
            s = float(sigma)
        except (TypeError, ValueError):
            raise ProblemError(f"sigma: expected a number, got {sigma!r}") from None
        if not np.isfinite(s):
            raise ProblemError(f"sigma: must be finite, got {s}")
        if s < 0:
            raise ProblemError(f"sigma: must be >= 0, got {s}")
        self.sigma = s
        space.check_waypoints(self.waypoints, self.obstacles, self.times - self.times[0])

    @staticmethod
    def _checked_obstacles(space, obstacles) -> tuple:
        obstacles = list(obstacles)
        for j, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise ProblemError(
                    f"obstacles[{j}]: expected a planner obstacle (Sphere, ForbiddenOrientation, "
                    f"Box, Cylinder), got {ob!r}"
                )
            ob.check_space(space, f"obstacles[{j}]")
        return tuple(obstacles)

    @property
    def num_segments(self) -> int:
        """N, the number of segments between waypoints."""
        return self.times.size - 1

    def with_times(self, times) -> "Problem":
        """The same problem with other waypoint times (strictly increasing, same count);
        the waypoints are re-checked against the obstacles only where these move."""
        t = np.asarray(times, dtype=float)
        if t.shape != self.times.shape or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ProblemError(f"times: expected {self.times.size} strictly increasing times, got {times!r}")
        out = Problem.__new__(Problem)
        out.__dict__.update(self.__dict__)
        out.times = t
        out._derived = {}
        if any(ob.moving for ob in self.obstacles):
            self.space.check_waypoints(self.waypoints, self.obstacles, t - t[0])
        return out

    def without_obstacles(self) -> "Problem":
        """The same problem with no obstacles (already validated: no re-check)."""
        free = Problem.__new__(Problem)
        free.__dict__.update(self.__dict__)
        free.obstacles = ()
        free._derived = {}
        return free

    def derived(self, name: str, build):
        """``build(self)``, computed once and kept with the problem (the solvers' arrays of
        its obstacles and metric); rebuilt if the space, the obstacles or σ were replaced."""
        cache = self.__dict__.setdefault("_derived", {})
        hit = cache.get(name)
        if hit is None or hit[0] is not self.space or hit[1] is not self.obstacles or hit[2] != self.sigma:
            hit = cache[name] = (self.space, self.obstacles, float(self.sigma), build(self))
        return hit[3]

    def potential(self, g: np.ndarray) -> np.ndarray:
        """Σ_r V_r(x), batched."""
        total = np.zeros(np.shape(g)[: np.ndim(g) - len(self.space.point_shape)])
        for ob in self.obstacles:
            total = total + ob.value(self.space, g)
        return total

    def __repr__(self) -> str:
        return (
            f"Problem({self.space!r}, times={self.times.tolist()}, sigma={self.sigma}, "
            f"obstacles={list(self.obstacles)})"
        )
