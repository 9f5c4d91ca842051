"""World shapes for robots: Box and Cylinder, and their coal geometries.

A :class:`Box` or :class:`Cylinder` is a rigid shape fixed in the world. Unlike the
free-body obstacles of :mod:`planner.obstacles` (V = τ / f(x) on the position of a body),
it acts on a robot's collision geometry: the robot's potential is τ·b(d) summed over the
pairs (robot geometry, shape), d being their signed distance (see
:mod:`planner.robot_collision`). A :class:`planner.obstacles.Sphere` with a 3-D centre is
a world shape too.

:func:`coal_shape` turns any of the three into a coal geometry and its world placement.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import ProblemError
from .groups import _as_float_array, check_rotation
from .obstacles import Obstacle, Sphere, _positive


def _as_pose(pose, name: str = "pose") -> np.ndarray:
    """A pin.SE3 or a 4x4 homogeneous matrix as a 4x4 array (rotation re-orthonormalised)."""
    if isinstance(pose, pin.SE3):
        M = np.array(pose.homogeneous, dtype=float)
    else:
        if isinstance(pose, (pin.Motion, pin.Inertia, pin.Force)):
            raise ProblemError(
                f"{name}: got a {type(pose).__name__}, expected a pin.SE3 or a 4x4 matrix"
            )
        M = _as_float_array(pose, name)
        if M.shape != (4, 4):
            raise ProblemError(f"{name}: expected a pin.SE3 or a 4x4 matrix, got shape {M.shape}")
        if np.max(np.abs(M[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-9:
            raise ProblemError(
                f"{name}: the last row of a 4x4 pose must be [0, 0, 0, 1], got {M[3].tolist()}"
            )
    out = np.eye(4)
    out[:3, :3] = check_rotation(M[:3, :3], f"{name} rotation")
    out[:3, 3] = M[:3, 3]
    if not np.all(np.isfinite(out)):
        raise ProblemError(f"{name}: contains NaN or inf")
    return out


class WorldShape(Obstacle):
    """Base class of the shapes that act on a robot's collision geometry (not on a free
    body): Box, Cylinder. ``pose`` is the shape's centre, a pin.SE3 (stored as the 4x4
    matrix ``placement`` so that the shape pickles as plain arrays)."""

    unit = "m"
    placement: np.ndarray

    @property
    def pose(self) -> pin.SE3:
        return pin.SE3(self.placement)

    @property
    def center(self) -> np.ndarray:
        return self.placement[:3, 3].copy()

    def check_space(self, space, name):
        if not space.supports_world_shapes:
            raise ProblemError(
                f"{name}: a {type(self).__name__} acts on a robot's collision geometry; "
                f"{space.name} is a free body"
            )

    def _free_body(self, *_args, **_kwargs):
        raise ProblemError(
            f"a {type(self).__name__} has no free-body potential; it acts on a robot's "
            "collision geometry (planner.robot_collision)"
        )

    level = _free_body
    level_differential = _free_body
    clearance = _free_body
    value = _free_body
    differential = _free_body
    gauss_newton_hessian = _free_body
    gradient = _free_body

    def geometry(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError


class Box(WorldShape):
    """A box fixed in the world.

    Args:
        pose: pin.SE3 (or 4x4 matrix) of the box's centre; its axes are the box's edges.
        size: full edge lengths (lx, ly, lz) [m], all > 0.
        tau: τ > 0, the strength of the potential.
    """

    kind = "box"

    def __init__(self, pose, size, tau: float):
        self.placement = _as_pose(pose)
        s = _as_float_array(size, "size") if not isinstance(size, str) else None
        if s is None or s.shape != (3,) or not np.all(s > 0):
            raise ProblemError(f"size: expected 3 positive lengths, got {size!r}")
        self.size = s
        self.tau = _positive(tau, "tau")

    def geometry(self) -> dict:
        return {"kind": "box", "placement": self.placement.copy(), "size": self.size.copy()}

    def __repr__(self):
        return (
            f"Box(center={self.placement[:3, 3].tolist()}, size={self.size.tolist()}, "
            f"tau={self.tau})"
        )


class Cylinder(WorldShape):
    """A solid cylinder fixed in the world, its axis the z axis of ``pose``.

    Args:
        pose: pin.SE3 (or 4x4 matrix) of the cylinder's centre.
        radius: ρ [m] > 0.
        length: full length along the axis [m] > 0.
        tau: τ > 0, the strength of the potential.
    """

    kind = "cylinder"

    def __init__(self, pose, radius: float, length: float, tau: float):
        self.placement = _as_pose(pose)
        self.radius = _positive(radius, "radius")
        self.length = _positive(length, "length")
        self.tau = _positive(tau, "tau")

    def geometry(self) -> dict:
        return {
            "kind": "cylinder",
            "placement": self.placement.copy(),
            "radius": self.radius,
            "length": self.length,
        }

    def __repr__(self):
        return (
            f"Cylinder(center={self.placement[:3, 3].tolist()}, "
            f"axis={self.placement[:3, 2].tolist()}, radius={self.radius}, "
            f"length={self.length}, tau={self.tau})"
        )


def coal_shape(obstacle, name: str = "obstacle"):
    """The coal geometry of a world shape and its world placement.

    Sphere (3-D centre) → coal.Sphere(radius) at (I, centre); Box → coal.Box(size) (coal
    takes full edge lengths and stores halfSide = size/2); Cylinder → coal.Cylinder(radius,
    length) (coal's cylinder is centred, axis z, halfLength = length/2).

    Returns:
        (coal.CollisionGeometry, pin.SE3)
    """
    import coal

    if isinstance(obstacle, Box):
        return coal.Box(*map(float, obstacle.size)), pin.SE3(obstacle.placement)
    if isinstance(obstacle, Cylinder):
        return coal.Cylinder(obstacle.radius, obstacle.length), pin.SE3(obstacle.placement)
    if isinstance(obstacle, Sphere):
        c = np.asarray(obstacle.center, dtype=float)
        if c.shape != (3,):
            raise ProblemError(
                f"{name}.center: a Sphere around a robot needs a 3-D centre, "
                f"got {c.shape[0]} coordinates"
            )
        return coal.Sphere(obstacle.radius), pin.SE3(np.eye(3), c.copy())
    raise ProblemError(
        f"{name}: a {getattr(obstacle, 'kind', type(obstacle).__name__)} cannot act on a robot's "
        "collision geometry (expected a Sphere, Box or Cylinder)"
    )
