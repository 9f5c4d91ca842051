"""A solved trajectory as a meshcat animation (:class:`planner.viz.Scene`).

:func:`animate` draws any :class:`planner.Trajectory` and puts its motion on the meshcat
timeline, played back in real time (1 s of trajectory = 1 s on screen, looping);
:func:`write_animation_html` writes it as a self-contained HTML page and
:func:`show_live` serves it on 127.0.0.1.

What is drawn, by space (meshcat world frame, z up, lengths in m):

* **SE(3)**: the body at x(t) — the hector quadrotor mesh (``body="hector"``, read through
  Pinocchio's URDF parser from example-robot-data), any URDF (``body="path/to.urdf"``),
  or a box (``body="box"``, the default) whose edges are those of the homogeneous box with
  the body's inertia (mass m, principal moments I₁, I₂, I₃ about the centre of mass give
  edges aᵢ = √(6 (Iⱼ + Iₖ − Iᵢ) / m)), centred on the centre of mass along the principal
  axes; when that box would be large compared with the scene it is scaled down uniformly
  (the scale is in ``scene.body_info``). Body axes (x red, y green, z blue) ride along.
  Sphere obstacles: translucent red spheres; a moving sphere (``velocity``) moves on the
  body's timeline (keyframed at the same instants, centre ``center_at(t − T_0)``) along a
  thin red line, the track of its centre. Forbidden orientations of SE(3): like SO(3),
  at the waypoint ``x_0``'s position.
* **SO(3)**: the attitude R(t) as a box from the rotational inertia J (as above with
  m = 1 and edges scaled to 1 m), with its axes, at the origin. The path is the trace of
  the tip of the body x axis, R(t)·e_x, on the sphere of radius ``axis_length`` (the
  length of the drawn body axes: the red axis' tip runs along the path). Each
  :class:`~planner.ForbiddenOrientation` Q is drawn as a translucent red copy of the body
  at attitude Q (a "ghost"), and a red cone (half-angle ρ, or an arrow when ρ = 0) along
  Q·e_x: where the body's x axis would point at the forbidden attitude. (Any attitude
  whose angle to Q is < ρ has its x axis inside that cone; the converse need not hold.)
* **SE(2)** (and :class:`planner.Unicycle`, a subclass of SE(2)) on the plane z = 0: a
  unicycle is a wheel (a thin cylinder rolling along the body x axis, axle along body y),
  a free planar body a flat box; both carry a heading arrow along body x. Disk obstacles
  are translucent red cylinders standing on the plane (moving ones move, as in SE(3)).
* **Rⁿ** (n = 2, 3): a small sphere (2-D points on the plane z = 0).
* **Robots** (:class:`planner.JointSpace`): drawn by :func:`planner.viz.robot.animate_robot`
  — the visual meshes moved by forward kinematics, Box/Cylinder/Sphere obstacles, the
  end-effector path. A space class gets its own drawing through :func:`drawer_for`'s
  registry (no space names are tested here for it).

In every space the waypoints are small axes triads (their pose; for SO(3) at the
waypoint's x-axis tip), and the path is a dark polyline sampled at ``path_rate`` [Hz].
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np

from planner.viz.moving import DISK_HEIGHT, OBSTACLE_COLOR, _animate_moving_obstacles, moving_obstacle_keyframes
from planner.viz.scene import Scene, _translation, hector_urdf_path

BODY_COLOR = 0x3366CC
PATH_COLOR = 0x222222
WAYPOINT_SCALE = 0.15


# ------------------------------------------------------------------ geometry helpers
def _rot_z(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _hat(c: np.ndarray) -> np.ndarray:
    return np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0.0]])


def inertia_parts(space) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass [kg], centre of mass [m] (3,), rotational inertia about the CoM [kg m²] (3, 3))
    of an SE(3) space's metric (Pinocchio layout [[m I, −m ĉ], [m ĉ, I_c − m ĉ ĉ]]), or of
    an SO(3) space (mass 1, CoM 0)."""
    M = np.asarray(space.metric.inertia, dtype=float)
    if M.shape == (3, 3):
        return 1.0, np.zeros(3), M
    m = float(np.trace(M[:3, :3]) / 3)
    C = M[3:, :3] / m
    c = np.array([C[2, 1], C[0, 2], C[1, 0]])
    Ic = M[3:, 3:] + m * _hat(c) @ _hat(c)
    return m, c, 0.5 * (Ic + Ic.T)


def equivalent_box(mass: float, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges (3,) [m] and axes (3x3 rotation, columns = edge directions) of the
    homogeneous box with mass ``mass`` and rotational inertia ``inertia`` about its centre:
    aᵢ² = 6 (Iⱼ + Iₖ − Iᵢ) / m for the principal moments Iᵢ. Inertias that no box has
    (Iⱼ + Iₖ < Iᵢ) get that edge clamped to 2 % of the longest."""
    w, U = np.linalg.eigh(np.asarray(inertia, dtype=float))
    if np.linalg.det(U) < 0:
        U[:, 0] = -U[:, 0]
    sq = 6.0 / mass * (w.sum() - 2 * w)
    edges = np.sqrt(np.maximum(sq, 0.0))
    edges = np.maximum(edges, 0.02 * max(edges.max(), 1e-9))
    return edges, U


def space_kind(space) -> str:
    """'SE3', 'SO3', 'SE2' (also for subclasses such as Unicycle) or 'Euclidean': the
    space's declared ``group_kind`` (its name for other spaces)."""
    return space.group_kind or space.name


def _is_unicycle(space) -> bool:
    """A planar space with a velocity constraint (the knife edge) is drawn as a wheel."""
    return space.group_kind == "SE2" and space.velocity_constraint is not None


def _poses(space, x: np.ndarray, z: float = 0.0) -> np.ndarray:
    """4x4 world poses of internal points x (batched)."""
    name = space_kind(space)
    n = x.shape[0]
    T = np.tile(np.eye(4), (n, 1, 1))
    if name == "SE3":
        return np.asarray(x, dtype=float).copy()
    if name == "SO3":
        T[:, :3, :3] = x
    elif name == "SE2":
        T[:, :3, :3] = _rot_z(x[:, 2])
        T[:, :2, 3] = x[:, :2]
        T[:, 2, 3] = z
    else:  # Euclidean
        T[:, : x.shape[1], 3] = x
        if x.shape[1] == 2:
            T[:, 2, 3] = z
    return T


def _sample_times(traj, rate: float) -> np.ndarray:
    n = max(int(math.ceil((traj.tf - traj.t0) * rate)), 1)
    return np.linspace(traj.t0, traj.tf, n + 1)


def _drawers() -> dict[type, Any]:
    """Space class -> its own animation (same keywords as :func:`animate`)."""
    from planner.joint_space import JointSpace
    from planner.viz.robot import animate_robot

    return {JointSpace: animate_robot}


def drawer_for(space):
    """The animation registered for ``space``'s class or a base class (None: the rigid-body
    drawing of this module)."""
    drawers = _drawers()
    return next((drawers[c] for c in type(space).__mro__ if c in drawers), None)


# --------------------------------------------------------------------- the animation
def animate(traj, scene: Scene | None = None, body: str | pathlib.Path = "auto",
            fps: float = 30.0, title: str | None = None, path_rate: float = 100.0,
            body_scale: float | None = None, loop: bool = True,
            axis_length: float = 1.2) -> Scene:
    """Draw a solved trajectory and animate its body in real time.

    Args:
        traj: a :class:`planner.Trajectory` (SE(3), SO(3), SE(2)/Unicycle, R² or R³, or a
            robot's JointSpace: see :func:`planner.viz.robot.animate_robot`).
        scene: add to this :class:`Scene` (default: a new one).
        body: ``"auto"`` (SE(3)/SO(3): ``"box"``; Unicycle: ``"wheel"``; SE(2): a flat
            box), ``"box"`` (the inertia's equivalent box), ``"hector"`` (the hector
            quadrotor mesh), ``"wheel"`` (SE(2)), or the path of a URDF file (SE(3), SE(2):
            its visuals, placed in the body frame; ``package://`` URIs resolve against
            the URDF's folder).
        fps: keyframes per second of trajectory time (three.js interpolates between them).
        title: page title (default: the space and J).
        path_rate: sampling rate [Hz] of the drawn path.
        body_scale: uniform scale of the body's drawing (default: true size for meshes
            and wheels, the equivalent box scaled down to fit the scene).
        loop: repeat the animation.
        axis_length: SO(3): length [m] of the body x axis whose tip traces the path.

    Returns:
        The :class:`Scene` (``scene.animation_duration == traj.tf − traj.t0``); extra
        attribute ``scene.body_info`` (dict: what the body is drawn as, its scale).
    """
    space = traj.space
    own = drawer_for(space)
    if own is not None:
        return own(traj, scene=scene, body=body, fps=fps, title=title, path_rate=path_rate,
                   loop=loop)
    problem = traj.problem
    name = space_kind(space)
    if name == "Euclidean" and space.dim not in (2, 3):
        raise ValueError(f"animate: Euclidean({space.dim}) cannot be drawn in 3-D (n must be 2 or 3)")
    if title is None:
        title = f"{type(space).__name__}: J = {traj.cost:.5g}, T = {traj.tf - traj.t0:.3g} s"
    if scene is None:
        scene = Scene(title=title)
    planar = name == "SE2" or (name == "Euclidean" and space.dim == 2)
    z = 0.0

    # path, samples and scene extent
    tp = _sample_times(traj, path_rate)
    xp = traj.points(tp)
    Tp = _poses(space, xp, z)
    if name == "SO3":
        tips = axis_length * xp[:, :, 0]
        scene.add_line("path", tips, color=PATH_COLOR)
        pts = [tips]
    else:
        lift = np.array([0.0, 0.0, 0.005 if planar else 0.0])
        scene.add_line("path", Tp[:, :3, 3] + lift, color=PATH_COLOR)
        pts = [Tp[:, :3, 3]]
    extent = _extent(np.concatenate(pts + _obstacle_points(problem), axis=0))

    # obstacles
    _draw_obstacles(scene, traj, planar, extent, axis_length)

    # waypoints
    Tw = _poses(space, problem.waypoints, z)
    for i, T in enumerate(Tw):
        if name == "SO3":
            T = T.copy()
            T[:3, 3] = axis_length * T[:3, 0]
        scene.add_frame(f"waypoints/{i}", T, scale=WAYPOINT_SCALE * (1.0 if name != "SO3" else 1.3))

    # body
    info = _draw_body(scene, traj, body, body_scale, extent, planar, axis_length)
    scene.body_info = info

    # animation keyframes (times from 0), the moving obstacles on the same timeline
    tk = _sample_times(traj, fps)
    Tk = _poses(space, traj.points(tk), z)
    scene.set_animation("body", tk - tk[0], Tk, fps=fps, loop=loop)
    _animate_moving_obstacles(scene, traj, tk, planar, fps, loop)
    return scene


def _extent(points: np.ndarray) -> float:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return max(float(np.linalg.norm(hi - lo)), 1.0)


def _obstacle_points(problem) -> list[np.ndarray]:
    """Corners of each sphere's bounding box (a moving one: at T_0 and T_N)."""
    from planner.obstacles import Sphere

    out = []
    span = problem.times[-1] - problem.times[0]
    for ob in problem.obstacles:
        if isinstance(ob, Sphere):
            for t in ((0.0, span) if ob.moving else (0.0,)):
                c = np.zeros(3)
                c[: ob.center.size] = ob.center_at(t)
                out.append(np.array([c - ob.radius, c + ob.radius]))
    return out


def _draw_obstacles(scene: Scene, traj, planar: bool, extent: float, axis_length: float) -> None:
    from planner.obstacles import ForbiddenOrientation, Sphere

    space = traj.space
    for j, ob in enumerate(traj.problem.obstacles):
        node = f"obstacles/{j}"
        if isinstance(ob, Sphere):
            if planar:  # (a moving one is keyframed by _animate_moving_obstacles)
                scene.add_cylinder(node, center=(ob.center[0], ob.center[1], DISK_HEIGHT / 2),
                                   radius=ob.radius, height=DISK_HEIGHT, color=OBSTACLE_COLOR,
                                   opacity=0.4)
            else:
                scene.add_sphere(node, center=ob.center, radius=ob.radius, color=OBSTACLE_COLOR,
                                 opacity=0.35)
        elif isinstance(ob, ForbiddenOrientation):
            origin = np.zeros(3)
            if space_kind(space) == "SE3":
                origin = space.position(traj.problem.waypoints[0])
            d = ob.Q[:, 0]
            if ob.radius > 1e-6 and ob.radius < math.pi / 2 - 1e-3:
                scene.add_arrow_or_cone(f"{node}/cone", direction=d, half_angle=ob.radius,
                                        length=axis_length, origin=origin, color=OBSTACLE_COLOR,
                                        opacity=0.3)
            else:
                scene.add_arrow_or_cone(f"{node}/arrow", direction=d, half_angle=None,
                                        length=axis_length, origin=origin, color=OBSTACLE_COLOR,
                                        opacity=0.8)
            # the forbidden attitude as a translucent ghost of the body
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = ob.Q, origin
            edges, U, c = _box_for(space, 1.0 if space_kind(space) == "SO3" else 0.08 * extent)
            ghost = f"{node}/ghost"
            scene.set_object(f"{ghost}/box", _box_geometry(edges), _material(OBSTACLE_COLOR, 0.25),
                             intrinsic=_pose(U, c))
            scene.set_transform(ghost, T)


def _box_geometry(edges):
    from meshcat import geometry as mg

    return mg.Box([float(e) for e in edges])


def _material(color: int, opacity: float):
    from planner.viz.scene import _phong

    return _phong(color, opacity)


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _box_for(space, max_edge: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Equivalent box (edges, axes, centre) of an SE(3)/SO(3) space, the longest edge
    scaled to ``max_edge`` when it is longer (SO(3): always scaled to ``max_edge``)."""
    m, c, Ic = inertia_parts(space)
    edges, U = equivalent_box(m, Ic)
    if max_edge is not None:
        s = max_edge / edges.max()
        if space_kind(space) == "SO3" or s < 1:
            edges, c = edges * s, c * s
    return edges, U, c


def _draw_body(scene: Scene, traj, body, body_scale, extent: float, planar: bool,
               axis_length: float) -> dict[str, Any]:
    space = traj.space
    name = space_kind(space)
    body = str(body)
    info: dict[str, Any] = {"kind": body, "scale": 1.0}
    if name in ("SE3", "SO3"):
        if body == "auto":
            body = "box"
        if body == "hector" or body.endswith(".urdf"):
            if name != "SE3":
                raise ValueError(f"animate: body={body!r} needs an SE(3) trajectory")
            urdf = hector_urdf_path() if body == "hector" else pathlib.Path(body)
            kw = {} if body == "hector" else {"package_dirs": [str(urdf.parent)]}
            scale = 1.0 if body_scale is None else float(body_scale)
            scene.add_body_urdf("body/model", urdf, **kw)
            scene.set_transform("body/model", np.diag([scale, scale, scale, 1.0]))
            info = {"kind": "hector" if body == "hector" else f"urdf {urdf}", "scale": scale}
            axes = 0.4 * scale
        elif body == "box":
            target = 1.0 if name == "SO3" else 0.08 * extent
            edges, U, c = _box_for(space, None)
            if body_scale is not None:
                s = float(body_scale)
            elif name == "SO3":
                s = target / edges.max()
            else:
                s = min(1.0, target / edges.max())
            edges, c = edges * s, c * s
            scene.set_object("body/box", _box_geometry(edges), _material(BODY_COLOR, 1.0),
                             intrinsic=_pose(U, c))
            info = {"kind": "inertia box", "edges": edges.tolist(), "scale": s}
            axes = axis_length if name == "SO3" else 0.8 * float(edges.max())
        else:
            raise ValueError(f"animate: unknown body {body!r} for {name} "
                             "(use 'auto', 'box', 'hector' or a .urdf path)")
        scene.add_body_axes("body", scale=max(axes, 0.2))
        return info
    if name == "SE2":
        unicycle = _is_unicycle(space)
        if body == "auto":
            body = "wheel" if unicycle else "box"
        s = 1.0 if body_scale is None else float(body_scale)
        if body.endswith(".urdf"):
            urdf = pathlib.Path(body)
            scene.add_body_urdf("body/model", urdf, package_dirs=[str(urdf.parent)])
            scene.set_transform("body/model", np.diag([s, s, s, 1.0]))
            info = {"kind": f"urdf {urdf}", "scale": s}
            arrow_z = 0.02
        elif body == "wheel":
            r, w = 0.2 * s, 0.06 * s
            from meshcat import geometry as mg

            # three.js cylinders run along y: the axle is the body y axis
            scene.set_object("body/wheel", mg.Cylinder(float(w), float(r)), _material(BODY_COLOR, 1.0),
                             intrinsic=_translation((0, 0, r)))
            scene.set_object("body/hub", mg.Cylinder(float(w * 1.6), float(0.25 * r)),
                             _material(0xDDDDDD, 1.0), intrinsic=_translation((0, 0, r)))
            info = {"kind": "wheel", "radius": r, "scale": s}
            arrow_z = 2 * r + 0.02
        elif body == "box":
            edges = np.array([0.5, 0.3, 0.08]) * s
            scene.set_object("body/box", _box_geometry(edges), _material(BODY_COLOR, 1.0),
                             intrinsic=_translation((0, 0, edges[2] / 2)))
            info = {"kind": "planar box", "edges": edges.tolist(), "scale": s}
            arrow_z = edges[2] + 0.02
        else:
            raise ValueError(f"animate: unknown body {body!r} for SE(2) "
                             "(use 'auto', 'wheel', 'box' or a .urdf path)")
        from planner.viz.scene import _add_arrow

        scene.set_transform("body/heading", _translation((0, 0, arrow_z)))
        _add_arrow(scene, "body/heading", np.array([1.0, 0.0, 0.0]), 0.5 * s, 0xE0A020, 1.0)
        return info
    # Euclidean: a point
    from meshcat import geometry as mg

    r = 0.05 * extent if body_scale is None else float(body_scale)
    scene.set_object("body/point", mg.Sphere(float(r)), _material(BODY_COLOR, 1.0))
    return {"kind": "point", "radius": r, "scale": 1.0}


# ------------------------------------------------------------------- conveniences
def write_animation_html(traj, path: str | pathlib.Path, **kw: Any) -> pathlib.Path:
    """Animate ``traj`` (keywords of :func:`animate`) and write the self-contained HTML
    page to ``path``; returns its absolute path."""
    return animate(traj, **kw).write_html(path)


def show_live(traj, open_browser: bool = False, **kw: Any):
    """Animate ``traj`` and serve it from a meshcat server on 127.0.0.1 (prints the URL);
    returns the :class:`planner.viz.live.LiveViewer` (``close()`` stops it)."""
    return animate(traj, **kw).show_live(open_browser=open_browser)


__all__ = ["animate", "write_animation_html", "show_live", "equivalent_box", "inertia_parts",
           "drawer_for", "moving_obstacle_keyframes"]
