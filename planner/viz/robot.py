"""A robot trajectory as a meshcat animation: the visual meshes moved by forward kinematics.

:func:`animate_robot` draws a :class:`planner.JointSpace` trajectory: every geometry of the
robot's ``visual_model`` (mesh files — .dae with their own materials, .stl, .obj — or
primitives) is a node of the :class:`~planner.viz.Scene`, and its keyframes are the
world placements ``oMg`` that ``pin.forwardKinematics`` + ``pin.updateGeometryPlacements``
give at each frame; all nodes share the scene's one timeline (real time, looping).

Also drawn: the world shapes of the problem (:class:`planner.shapes.Box`,
:class:`~planner.shapes.Cylinder`, 3-D :class:`planner.Sphere`; a moving sphere keyframed
on the robot's timeline, with the track of its centre) semi-transparent red, the
path of the end-effector frame (the frame of the last joint farthest from it, e.g. the
UR5's ``tool0``, the Panda's ``panda_hand_tcp``) as a dark polyline, and that frame's pose
at each waypoint as a small axes triad. Lengths in m, meshcat world frame = the robot's
base frame (z up).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from planner.viz.moving import _animate_moving_obstacles
from planner.viz.scene import Scene, _add_pinocchio_geometry

OBSTACLE_COLOR = 0xCC3333
OBSTACLE_OPACITY = 0.35
PATH_COLOR = 0x222222
WAYPOINT_SCALE = 0.08


def end_effector_frame(model) -> int:
    """Id of the frame on the model's last joint that is farthest from that joint (the
    last such frame on ties): where the robot's tool is."""
    last = model.njoints - 1
    best, dist = 0, -1.0
    for i, f in enumerate(model.frames):
        if f.parentJoint == last:
            d = float(np.linalg.norm(f.placement.translation))
            if d >= dist:
                best, dist = i, d
    return best


def geometry_placements(robot, Q: np.ndarray, frame: int | None = None):
    """World placements of every visual geometry at configurations Q (M, nq).

    Returns:
        (oMg (M, ngeoms, 4, 4), oMf (M, 4, 4) of ``frame`` or None).
    """
    import pinocchio as pin

    model, visual = robot.model, robot.visual_model
    data, vdata = model.createData(), visual.createData()
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    out = np.empty((Q.shape[0], visual.ngeoms, 4, 4))
    frames = None if frame is None else np.empty((Q.shape[0], 4, 4))
    for k, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, visual, vdata)
        for i in range(visual.ngeoms):
            out[k, i] = vdata.oMg[i].homogeneous
        if frame is not None:
            frames[k] = pin.updateFramePlacement(model, data, frame).homogeneous
    return out, frames


def add_robot(scene: Scene, name: str, robot, q: np.ndarray | None = None,
              color: int | None = None, opacity: float = 1.0) -> list[str | None]:
    """Draw the visual geometries of ``robot`` at configuration ``q`` (default its
    reference) under ``name/visuals/<i>_<geometry name>``.

    Args:
        color: 0xRRGGBB override of the meshes' own colours (None: keep them).
        opacity: with ``color``.

    Returns:
        The node of each visual geometry (None where it could not be drawn).
    """
    q = robot.q_reference if q is None else q
    oMg, _ = geometry_placements(robot, np.asarray(q)[None])
    nodes: list[str | None] = []
    for i, gobj in enumerate(robot.visual_model.geometryObjects):
        node = f"{name}/visuals/{i}_{gobj.name}"
        if _add_pinocchio_geometry(scene, node, gobj, color, opacity):
            scene.set_transform(node, oMg[0, i])
            nodes.append(node)
        else:
            nodes.append(None)
    return nodes


# -------------------------------------------------------------------- world shapes
def _draw_box(scene: Scene, node: str, ob, color: int, opacity: float) -> None:
    g = ob.geometry()
    scene.add_box(node, g["placement"], g["size"], color=color, opacity=opacity)


def _draw_cylinder(scene: Scene, node: str, ob, color: int, opacity: float) -> None:
    g = ob.geometry()
    scene.add_oriented_cylinder(node, g["placement"], g["radius"], g["length"], color=color,
                                opacity=opacity)


def _draw_sphere(scene: Scene, node: str, ob, color: int, opacity: float) -> None:
    scene.add_sphere(node, center=ob.center, radius=ob.radius, color=color, opacity=opacity)


#: obstacle kind -> drawer(scene, node, obstacle, colour, opacity) of the world shapes
SHAPE_DRAWERS: dict[str, Callable[..., None]] = {
    "box": _draw_box, "cylinder": _draw_cylinder, "sphere": _draw_sphere}


def add_world_shapes(scene: Scene, obstacles, name: str = "obstacles", color: int = OBSTACLE_COLOR,
                     opacity: float = OBSTACLE_OPACITY) -> None:
    """Draw Box, Cylinder and Sphere obstacles at ``name/<j>`` (semi-transparent)."""
    for j, ob in enumerate(obstacles):
        draw = SHAPE_DRAWERS.get(ob.kind)
        if draw is None:
            raise ValueError(f"animate: cannot draw obstacle {j} ({ob.kind}) in a robot scene")
        draw(scene, f"{name}/{j}", ob, color, opacity)


# ----------------------------------------------------------------------- animation
def _sample_times(traj, rate: float) -> np.ndarray:
    n = max(int(math.ceil((traj.tf - traj.t0) * rate)), 1)
    return np.linspace(traj.t0, traj.tf, n + 1)


def animate_robot(traj, scene: Scene | None = None, body: str = "auto", fps: float = 30.0,
                  title: str | None = None, path_rate: float = 100.0, loop: bool = True,
                  path_frame: str | int | None = None, **_ignored: Any) -> Scene:
    """Draw a robot trajectory (a :class:`planner.JointSpace` one) and animate it.

    Args:
        traj: the trajectory; ``traj.space.robot`` gives the model and its visual meshes.
        scene: add to this scene (default: a new one).
        body: must be ``"auto"`` (a robot is drawn with its own meshes).
        fps: keyframes per second of trajectory time (three.js interpolates between them).
        title: page title (default: the robot, J and T).
        path_rate: sampling rate [Hz] of the drawn end-effector path.
        loop: repeat the animation.
        path_frame: the frame whose path is drawn (name or id; default
            :func:`end_effector_frame`).

    Returns:
        The :class:`Scene`; ``scene.body_info`` says what was drawn (robot, meshes, frame).
    """
    if str(body) != "auto":
        raise ValueError(f"animate: a robot is drawn with its visual meshes; body={body!r} "
                         "does not apply (use 'auto')")
    robot = traj.space.robot
    model = robot.model
    if path_frame is None:
        fid = end_effector_frame(model)
    elif isinstance(path_frame, str):
        if not model.existFrame(path_frame):
            raise ValueError(f"animate: no frame {path_frame!r} in {robot.name}")
        fid = model.getFrameId(path_frame)
    else:
        fid = int(path_frame)
    if title is None:
        title = f"{robot.name}: J = {traj.cost:.5g}, T = {traj.tf - traj.t0:.3g} s"
    if scene is None:
        scene = Scene(title=title)

    add_world_shapes(scene, traj.problem.obstacles)
    # end-effector path and its pose at the waypoints
    tp = _sample_times(traj, path_rate)
    _, oMf = geometry_placements(robot, traj.configurations(tp), fid)
    scene.add_line("path", oMf[:, :3, 3], color=PATH_COLOR)
    _, oMw = geometry_placements(robot, traj.space.configuration(traj.problem.waypoints), fid)
    for i, T in enumerate(oMw):
        scene.add_frame(f"waypoints/{i}", T, scale=WAYPOINT_SCALE)

    # the robot, each visual geometry animated through its FK placements
    tk = _sample_times(traj, fps)
    oMg, _ = geometry_placements(robot, traj.configurations(tk))
    nodes = add_robot(scene, "robot", robot, traj.configurations(np.array([traj.t0]))[0])
    moving = 0
    for i, node in enumerate(nodes):
        if node is None:
            continue
        if robot.visual_model.geometryObjects[i].parentJoint == 0:
            continue  # fixed to the world: its placement is set once
        scene.set_animation(node, tk - tk[0], oMg[:, i], fps=fps, loop=loop)
        moving += 1
    # moving spheres on the robot's timeline (centre c + ċ (t − T_0)), with their track
    _animate_moving_obstacles(scene, traj, tk, False, fps, loop)
    # the camera behind the robot's base, to its right, looking at its workspace
    origins = oMg[:, :, :3, 3].reshape(-1, 3)
    pts = np.concatenate([origins, oMf[:, :3, 3], np.zeros((1, 3))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.5)
    view = np.array([-0.55, -1.0, 0.6])
    scene.set_camera(eye=target + 2.4 * radius * view / np.linalg.norm(view), target=target)
    files = [g.meshPath for g in robot.visual_model.geometryObjects if g.meshPath]
    scene.body_info = {"kind": f"robot {robot.name}", "scale": 1.0,
                       "geometries": sum(n is not None for n in nodes), "animated": moving,
                       "meshes": files, "path_frame": model.frames[fid].name}
    return scene


__all__ = ["animate_robot", "add_robot", "add_world_shapes", "geometry_placements",
           "end_effector_frame", "SHAPE_DRAWERS"]
