"""Moving obstacles in a meshcat scene: each moving sphere keyframed on the body's (or
robot's) timeline, centre c + ċ (t − T_0), with the track of its centre as a thin line.
Shared by :mod:`planner.viz.animate` (free bodies) and :mod:`planner.viz.robot`."""

from __future__ import annotations

import numpy as np

from planner.viz.scene import Scene

OBSTACLE_COLOR = 0xCC3333
DISK_HEIGHT = 0.3  # [m], the height of the cylinders that draw SE(2)/R² disks


def moving_obstacle_keyframes(traj, times: np.ndarray, planar: bool = False) -> dict[int, np.ndarray]:
    """Obstacle index -> (M, 4, 4) world poses of each moving sphere at trajectory times
    ``times`` [s] (a translation to ``center_at(t − T_0)``; a disk of SE(2)/R² is lifted to
    the height it is drawn at)."""
    from planner.obstacles import Sphere

    out = {}
    t_rel = np.asarray(times, dtype=float) - traj.problem.times[0]
    for j, ob in enumerate(traj.problem.obstacles):
        if isinstance(ob, Sphere) and ob.moving:
            T = np.tile(np.eye(4), (t_rel.size, 1, 1))
            c = ob.center_at(t_rel)
            T[:, : c.shape[1], 3] = c
            if planar:
                T[:, 2, 3] = DISK_HEIGHT / 2
            out[j] = T
    return out


def _animate_moving_obstacles(scene: Scene, traj, tk: np.ndarray, planar: bool, fps: float,
                              loop: bool) -> None:
    """Moving spheres: keyframed at the body's keyframe times (one meshcat timeline), and
    the track of their centre as a thin red line."""
    for j, T in moving_obstacle_keyframes(traj, tk, planar).items():
        node = f"obstacles/{j}"
        scene.set_animation(node, tk - tk[0], T, fps=fps, loop=loop)
        lift = np.array([0.0, 0.0, 0.005 - DISK_HEIGHT / 2 if planar else 0.0])
        scene.add_line(f"{node}_track", T[[0, -1], :3, 3] + lift, color=OBSTACLE_COLOR, linewidth=1.0)
