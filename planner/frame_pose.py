"""Waypoints given as a pose of a robot frame, solved to configurations by inverse kinematics.

``FramePose(frame, pose)`` asks that the frame ``frame`` of the robot be at ``pose``
(a pin.SE3 in the world frame) at the waypoint's time. :func:`solve_frame_pose` turns it
into a configuration: damped least squares (Levenberg–Marquardt) on the frame error
e(q) = log6(oMf(q)⁻¹ · pose) with the frame's LOCAL Jacobian J, J_e = −Jlog6 · J,

    q ← q ⊕ (−J_eᵀ (J_e J_eᵀ + λI)⁻¹ e),

started from the previous waypoint (the nearest solution is the one a smooth motion
wants), clamped inside the joint limits, and accepted when |e| < 1e-9 and the
configuration is collision-free (every pair's signed distance above ``clearance``). If
the first solution collides or does not converge, restarts from seeded random
perturbations of the start are tried and the collision-free solution nearest the start
(in the metric-free joint distance |q ⊖ q_start|) is kept.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import ProblemError


class FramePose:
    """A waypoint given as the pose of a robot frame.

    Args:
        frame: name of a frame of the robot's (reduced) model.
        pose: pin.SE3 (or a 4x4 homogeneous matrix) of the frame in the world [m].
    """

    def __init__(self, frame: str, pose):
        if not isinstance(frame, str):
            raise ProblemError(f"frame: expected a frame name, got {frame!r}")
        self.frame = frame
        if isinstance(pose, pin.SE3):
            self.pose = pin.SE3(pose)
        else:
            T = np.asarray(pose, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ProblemError(f"pose: expected a pin.SE3 or a finite 4x4 matrix, got {pose!r}")
            self.pose = pin.SE3(T)

    def __reduce__(self):
        return (FramePose, (self.frame, self.pose.homogeneous))

    def __repr__(self):
        return f"FramePose({self.frame!r}, translation={self.pose.translation.tolist()})"


def _ik(model, data, fid, target: pin.SE3, q: np.ndarray, lower, upper, iters=200, damping=1e-6):
    for _ in range(iters):
        pin.forwardKinematics(model, data, q)
        iMd = pin.updateFramePlacement(model, data, fid).actInv(target)
        err = pin.log6(iMd).vector  # the target in the frame's coordinates
        if np.linalg.norm(err) < 1e-10:
            return q, True
        # d err/dq = −Jlog6(iMd⁻¹) J (Pinocchio's inverse-kinematics example)
        Je = -pin.Jlog6(iMd.inverse()) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        dq = -Je.T @ np.linalg.solve(Je @ Je.T + damping * np.eye(6), err)
        q = pin.integrate(model, q, dq)
        q = np.where(np.isfinite(lower), np.maximum(q, lower), q)
        q = np.where(np.isfinite(upper), np.minimum(q, upper), q)
    pin.forwardKinematics(model, data, q)
    err = pin.log6(pin.updateFramePlacement(model, data, fid).actInv(target)).vector
    return q, bool(np.linalg.norm(err) < 1e-9)


def solve_frame_pose(space, waypoint: FramePose, q_start: np.ndarray, obstacles, name: str,
                     clearance: float = 1e-3, restarts: int = 30, seed: int = 0,
                     t: float | None = None) -> np.ndarray:
    """A collision-free configuration of ``space``'s robot with ``waypoint.frame`` at
    ``waypoint.pose``, nearest ``q_start`` (see the module docstring); moving spheres
    where they are at the waypoint's time ``t`` [s since T_0] (None: at T_0).

    Raises:
        ProblemError: unknown frame (the message lists the robot's frames), or no
            collision-free solution within the limits.
    """
    model = space.robot.model
    if not model.existFrame(waypoint.frame):
        frames = [f.name for f in model.frames]
        raise ProblemError(f"{name}: the robot has no frame {waypoint.frame!r}; frames: {', '.join(frames)}")
    fid = model.getFrameId(waypoint.frame)
    data = model.createData()
    lower, upper = space.lower, space.upper
    margin = np.where(np.isfinite(lower) & np.isfinite(upper), 1e-3 * (upper - lower), 0.0)
    lo, hi = lower + margin, upper - margin
    rc = space.collision(obstacles)
    rng = np.random.default_rng(seed)
    best, best_dist, reason = None, np.inf, "did not converge"
    starts = [np.asarray(q_start, float)]
    span = np.where(np.isfinite(hi - lo), hi - lo, 2 * np.pi)
    for _ in range(restarts):
        starts.append(pin.integrate(model, starts[0], rng.uniform(-0.5, 0.5, model.nv) * span[: model.nv]
                                    if model.nq == model.nv else rng.uniform(-0.5, 0.5, model.nv)))
    for q0 in starts:
        q, ok = _ik(model, data, fid, waypoint.pose, q0, lo, hi)
        if not ok:
            continue
        d = rc.distances(q, t)
        if d.size and np.min(d) <= clearance:
            reason = f"every solution found collides (signed distance {np.min(d):+.3g} m)"
            continue
        dist = float(np.linalg.norm(pin.difference(model, starts[0], q)))
        if dist < best_dist:
            best, best_dist = q, dist
        if q0 is starts[0]:
            break  # the solution from the previous waypoint is the nearest one wanted
    if best is None:
        raise ProblemError(f"{name}: no collision-free inverse-kinematics solution for frame "
                           f"{waypoint.frame!r} at {waypoint.pose.translation.tolist()} ({reason})")
    return best
