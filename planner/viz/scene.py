"""Solver-agnostic 3-D scene description rendered with meshcat.

A :class:`Scene` is built from plain arrays (positions in [m], times in [s],
4x4 homogeneous transforms) and records, once, the ordered list of meshcat
commands (``set_object`` / ``set_transform`` / ``set_property`` /
``set_animation``) that draw it. The same command list feeds both outputs:

* :meth:`Scene.write_html` -- a self-contained HTML page (no server, no network);
* :meth:`Scene.show_live` -- a meshcat server bound to 127.0.0.1.

Node names are slash-separated paths relative to the meshcat root
(``"obstacles/0"`` -> ``/meshcat/obstacles/0``). A body is a node whose
transform moves everything put under it (box, axes, URDF meshes).
"""

from __future__ import annotations

import importlib.metadata
import math
import pathlib
import site
import sys
import uuid
from typing import Any, Iterable, Sequence

import numpy as np
import umsgpack
from meshcat import geometry as mg
from meshcat import transformations as mtf

ROOT = "/meshcat"
CAMERA = "/Cameras/default"
HECTOR_URDF = "hector_description/robots/quadrotor_base.urdf"
#: Repetitions used for a looping animation (three.js LoopRepeat count).
LOOP_REPETITIONS = 1_000_000
_UUID_NS = uuid.UUID("6f1c2d4e-8a7b-4c3d-9e0f-1a2b3c4d5e6f")

ArrayLike = Sequence[float] | np.ndarray


def example_robot_data_share() -> pathlib.Path:
    """Find the ``share`` folder that holds ``example-robot-data/robots``.

    The folder is what URDF ``package://example-robot-data/...`` URIs resolve
    against, i.e. the value to pass in ``package_dirs``.

    Returns:
        The ``.../cmeel.prefix/share`` directory of the installed
        ``example-robot-data`` wheel.

    Raises:
        FileNotFoundError: If the package's robot data cannot be located.
    """
    candidates: list[pathlib.Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        for f in dist.files or ():
            parts = pathlib.PurePath(f).parts
            if "example-robot-data" in parts and "share" in parts:
                i = parts.index("example-robot-data")
                if i > 0 and parts[i - 1] == "share":
                    candidates.append(pathlib.Path(dist.locate_file(pathlib.PurePath(*parts[:i]))))
                    break
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = [*site.getsitepackages(), site.getusersitepackages(), *sys.path]
    candidates += [pathlib.Path(r) / "cmeel.prefix" / "share" for r in roots if r]
    candidates += [pathlib.Path(sys.prefix) / "share", pathlib.Path("/opt/openrobots/share")]
    for share in candidates:
        if (share / "example-robot-data" / "robots").is_dir():
            return share.resolve()
    raise FileNotFoundError("example-robot-data is not installed (pip install example-robot-data)")


def hector_urdf_path() -> pathlib.Path:
    """Return the path of the hector quadrotor URDF shipped by example-robot-data."""
    path = example_robot_data_share() / "example-robot-data" / "robots" / HECTOR_URDF
    if not path.is_file():
        raise FileNotFoundError(path)
    return path


def _node(name: str) -> str:
    parts = [p for p in str(name).split("/") if p]
    if not parts:
        raise ValueError(f"empty node name {name!r}")
    return ROOT + "/" + "/".join(parts)


def _translation(p: ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float).reshape(3)
    return T


def _as_transform(T: ArrayLike) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"expected a 4x4 homogeneous transform, got shape {T.shape}")
    return T


def _matrix_list(T: np.ndarray) -> list[float]:
    """Column-major (three.js) flattening of a 4x4 matrix."""
    return [float(x) for x in np.asarray(T, dtype=float).T.reshape(-1)]


def _phong(color: int, opacity: float = 1.0) -> mg.MeshPhongMaterial:
    """Phong material of colour 0xRRGGBB; translucent when ``opacity`` < 1."""
    return mg.MeshPhongMaterial(color=int(color), opacity=float(opacity),
                                transparent=bool(opacity < 1.0), depthWrite=bool(opacity >= 1.0))


def _rot_y_to(direction: ArrayLike) -> np.ndarray:
    """4x4 rotation taking the +y axis (three.js cylinder axis) onto ``direction``."""
    d = np.asarray(direction, dtype=float).reshape(3)
    d = d / np.linalg.norm(d)
    y = np.array([0.0, 1.0, 0.0])
    c, axis = float(y @ d), np.cross(y, d)
    s = float(np.linalg.norm(axis))
    T = np.eye(4)
    if s < 1e-12:
        T[:3, :3] = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        return T
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    T[:3, :3] = np.eye(3) + s * K + (1 - c) * K @ K
    return T


def _add_axes(scene: "Scene", name: str, scale: float) -> None:
    """Three solid cylinders, red/green/blue along the x/y/z axes of node ``name``."""
    for axis, color in zip(np.eye(3), (0xE02020, 0x20B020, 0x2040E0)):
        label = "xyz"[int(np.argmax(axis))]
        intrinsic = _translation(0.5 * scale * axis) @ _rot_y_to(axis)
        scene.set_object(f"{name}/{label}", mg.Cylinder(float(scale), 0.05 * scale),
                         _phong(color), intrinsic=intrinsic)


def _add_arrow(scene: "Scene", name: str, d: np.ndarray, length: float, color: int,
               opacity: float) -> None:
    """Arrow from the node origin along unit ``d``: a shaft and a conical head."""
    head, R = 0.2 * length, _rot_y_to(d)
    shaft = mg.Cylinder(length - head, 0.02 * length)
    tip = mg.Cylinder(head, radiusTop=0.0, radiusBottom=0.06 * length)
    scene.set_object(f"{name}/shaft", shaft, _phong(color, opacity),
                     intrinsic=R @ _translation((0, (length - head) / 2, 0)))
    scene.set_object(f"{name}/head", tip, _phong(color, opacity),
                     intrinsic=R @ _translation((0, length - head / 2, 0)))


def _box_corners(T: np.ndarray, size: ArrayLike) -> list[np.ndarray]:
    """World corners of a box of edges ``size`` centred at the 4x4 pose ``T``."""
    c = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
    return list((c * np.asarray(size, dtype=float)) @ T[:3, :3].T + T[:3, 3])


def _rgba_to_int(rgba: Sequence[float]) -> int:
    r, g, b = (int(round(255 * min(max(float(x), 0.0), 1.0))) for x in rgba[:3])
    return (r << 16) | (g << 8) | b


def _stl_geometry(path: pathlib.Path) -> mg.MeshGeometry:
    """meshcat STL geometry; zero facet normals of a binary STL are recomputed.

    Some exporters (e.g. the hector STL) write zero normals, which three.js
    would render black.
    """
    raw = path.read_bytes()
    n = int.from_bytes(raw[80:84], "little") if len(raw) >= 84 else -1
    if n >= 0 and len(raw) == 84 + 50 * n:  # binary STL
        dt = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        facets = np.frombuffer(raw, dtype=dt, count=n, offset=84).copy()
        bad = ~np.any(facets["n"], axis=1)
        if bad.any():
            v = facets["v"][bad].astype(float)
            nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
            facets["n"][bad] = nrm
            raw = raw[:84] + facets.tobytes()
    return mg.MeshGeometry(umsgpack.Ext(0x12, raw), "stl")  # 0x12: Uint8Array


def _dae_object(path: pathlib.Path, intrinsic: np.ndarray, uid: str) -> dict[str, Any]:
    """Lowered ``_meshfile_object`` for a Collada file keeping its own materials.

    Textures are inlined as data URIs so the page needs no file access.
    """
    import base64
    import xml.etree.ElementTree as ET

    resources: dict[str, str] = {}
    ns = "{http://www.collada.org/2005/11/COLLADASchema}"
    images = ET.parse(path).getroot().find(f"{ns}library_images")
    for e in images.iter() if images is not None else ():
        if e.tag.endswith("init_from") and e.text:
            img = (path.parent / e.text.strip()).resolve()
            if img.is_file():
                mime = "image/jpeg" if img.suffix.lower() in (".jpg", ".jpeg") else "image/png"
                resources[e.text.strip()] = (f"data:{mime};base64,"
                                             + base64.b64encode(img.read_bytes()).decode())
    data: dict[str, Any] = {
        "metadata": {"version": 4.5, "type": "Object"}, "geometries": [], "materials": [],
        "object": {"uuid": uid, "type": "_meshfile_object", "format": "dae",
                   "data": path.read_text(), "resources": resources,
                   "matrix": _matrix_list(intrinsic)}}
    return data


def _coal_primitives() -> dict:
    """coal.NODE_TYPE of the primitive shapes drawn as meshcat primitives -> their name."""
    import coal

    T = coal.NODE_TYPE
    return {T.GEOM_BOX: "Box", T.GEOM_SPHERE: "Sphere", T.GEOM_CYLINDER: "Cylinder",
            T.GEOM_CAPSULE: "Capsule", T.GEOM_CONE: "Cone"}


def _add_pinocchio_geometry(scene: "Scene", name: str, gobj: Any, color: int | None,
                            opacity: float) -> bool:
    """Draw one ``pinocchio.GeometryObject`` (mesh file or primitive) at node ``name``.

    Returns:
        False (with a warning) if the geometry type is not supported.
    """
    import warnings

    geom = gobj.geometry
    node = geom.getNodeType()  # coal's own tag of the shape (GEOM_BOX, ..., BV_* for meshes)
    kind = _coal_primitives().get(node, str(node))
    rgba = list(gobj.meshColor)
    mat = _phong(color if color is not None else _rgba_to_int(rgba),
                 opacity if color is not None else float(rgba[3]))
    scale = np.diag([*np.asarray(gobj.meshScale, dtype=float).reshape(3), 1.0])
    up = _rot_y_to((0, 0, 1))  # coal cylinders/cones are along z, three.js along y
    mesh_path = pathlib.Path(gobj.meshPath) if gobj.meshPath else None
    if kind == "Box":
        scene.set_object(name, mg.Box([float(x) for x in 2 * geom.halfSide]), mat)
    elif kind == "Sphere":
        scene.set_object(name, mg.Sphere(float(geom.radius)), mat)
    elif kind in ("Cylinder", "Capsule"):
        length = 2 * geom.halfLength + (2 * geom.radius if kind == "Capsule" else 0.0)
        scene.set_object(name, mg.Cylinder(float(length), float(geom.radius)), mat, intrinsic=up)
    elif kind == "Cone":
        scene.set_object(name, mg.Cylinder(float(2 * geom.halfLength), radiusTop=0.0,
                                           radiusBottom=float(geom.radius)), mat, intrinsic=up)
    elif mesh_path is not None and mesh_path.suffix.lower() == ".dae" and color is None:
        path = _node(name)
        scene.add_raw_object(path, _dae_object(mesh_path, scale, scene._uuid(path)))
    elif mesh_path is not None and mesh_path.suffix.lower() == ".dae":  # recoloured: geometry only
        scene.set_object(name, mg.MeshGeometry(mesh_path.read_text(), "dae"), mat, intrinsic=scale)
    elif mesh_path is not None and mesh_path.suffix.lower() == ".stl":
        scene.set_object(name, _stl_geometry(mesh_path), mat, intrinsic=scale)
    elif mesh_path is not None and mesh_path.suffix.lower() == ".obj":
        scene.set_object(name, mg.ObjMeshGeometry.from_file(str(mesh_path)), mat, intrinsic=scale)
    else:
        warnings.warn(f"cannot draw geometry {gobj.name!r} ({kind}, {gobj.meshPath!r})",
                      stacklevel=3)
        return False
    return True


class Scene:
    """An ordered, replayable meshcat scene built from plain arrays.

    Args:
        title: Page/window title.
        show_grid: Keep meshcat's default 20 m ground grid on z = 0.
        show_world_axes: Keep meshcat's default world axes helper (0.5 m).
    """

    def __init__(self, title: str = "planner", show_grid: bool = True,
                 show_world_axes: bool = True) -> None:
        self.title = title
        self._items: list[tuple[str, Any]] = []  # (kind, payload) in call order
        self._clips: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self._repetitions = 1
        self._camera: tuple[np.ndarray, np.ndarray] | None = None
        self._points: list[np.ndarray] = []  # for automatic camera framing [m]
        self._counter = 0
        if not show_grid:
            self._items.append(("prop", ("/Grid", "visible", False)))
        if not show_world_axes:
            self._items.append(("prop", ("/Axes", "visible", False)))

    # ----------------------------------------------------------------- low level
    def _uuid(self, path: str) -> str:
        self._counter += 1
        return str(uuid.uuid5(_UUID_NS, f"{path}#{self._counter}"))

    def set_object(self, name: str, geometry: mg.Geometry, material: mg.Material | None = None,
                   intrinsic: np.ndarray | None = None, obj_cls: type = mg.Mesh) -> str:
        """Put a meshcat geometry at node ``name`` (replacing what was there).

        Args:
            name: Node path relative to the meshcat root.
            geometry: A ``meshcat.geometry.Geometry``.
            material: Material; a grey ``MeshPhongMaterial`` by default.
            intrinsic: Optional 4x4 transform of the geometry inside its node.
            obj_cls: ``mg.Mesh``, ``mg.Line``, ``mg.LineSegments`` or ``mg.Points``.

        Returns:
            The absolute meshcat path of the node.
        """
        path = _node(name)
        material = material if material is not None else mg.MeshPhongMaterial(color=0xaaaaaa)
        geometry.uuid, material.uuid = self._uuid(path), self._uuid(path)
        obj = obj_cls(geometry, material)
        obj.uuid = self._uuid(path)
        data = obj.lower()
        if intrinsic is not None:
            data["object"]["matrix"] = _matrix_list(intrinsic)
        self._items.append(("raw", {"type": "set_object", "path": path, "object": data}))
        return path

    def set_transform(self, name: str, T: ArrayLike) -> None:
        """Set the 4x4 homogeneous transform (translation in [m]) of node ``name``."""
        T = _as_transform(T)
        self._items.append(("raw", {"type": "set_transform", "path": _node(name),
                                    "matrix": _matrix_list(T)}))
        self._points.append(T[:3, 3].copy())

    def set_property(self, name: str, key: str, value: Any) -> None:
        """Set a three.js property (e.g. ``"visible"``) of node ``name``."""
        self._items.append(("prop", (_node(name), key, value)))

    def add_raw_object(self, path: str, lowered_object: dict[str, Any]) -> None:
        """Append a pre-lowered ``set_object`` payload at absolute ``path``."""
        self._items.append(("raw", {"type": "set_object", "path": path, "object": lowered_object}))

    # ------------------------------------------------------------------ bodies
    def add_body_box(self, name: str, size: ArrayLike = (0.4, 0.3, 0.1), color: int = 0x3366CC,
                     opacity: float = 1.0) -> None:
        """Draw a box centred on body ``name`` (child node ``name/box``).

        Args:
            name: Body node; its transform moves the box.
            size: Edge lengths along the body x, y, z axes [m].
            color: 0xRRGGBB colour.
            opacity: 1 is opaque.
        """
        size = [float(s) for s in size]
        self.set_object(f"{name}/box", mg.Box(size), _phong(color, opacity))

    def add_body_axes(self, name: str, scale: float = 0.3) -> None:
        """Draw a red/green/blue (x/y/z) axes triad of length ``scale`` [m] on body ``name``."""
        _add_axes(self, f"{name}/axes", scale)

    def add_body_urdf(self, name: str, urdf_path: str | pathlib.Path,
                      package_dirs: Iterable[str | pathlib.Path] | None = None,
                      color: int | None = None, opacity: float = 1.0) -> int:
        """Draw every visual geometry of a URDF under body ``name``.

        The model is loaded with a free-flyer root joint at the neutral
        configuration, so each visual is placed relative to the root body and
        setting the transform of ``name`` moves the whole robot.

        Args:
            name: Body node.
            urdf_path: URDF file; ``package://`` URIs resolve against ``package_dirs``.
            package_dirs: Folders holding the packages (default: example-robot-data's share).
            color: Optional 0xRRGGBB override of the URDF/mesh colours.
            opacity: Opacity used with ``color``.

        Returns:
            The number of visual geometries drawn.
        """
        import pinocchio as pin

        dirs = [str(d) for d in package_dirs] if package_dirs is not None else \
            [str(example_robot_data_share())]
        model, visual = pin.buildModelsFromUrdf(
            str(urdf_path), package_dirs=dirs, root_joint=pin.JointModelFreeFlyer(),
            geometry_types=pin.GeometryType.VISUAL)
        data, vdata = model.createData(), visual.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        pin.updateGeometryPlacements(model, data, visual, vdata)
        drawn = 0
        for i, gobj in enumerate(visual.geometryObjects):
            node = f"{name}/visuals/{i}_{gobj.name}"
            if _add_pinocchio_geometry(self, node, gobj, color, opacity):
                self.set_transform(node, vdata.oMg[i].homogeneous)
                drawn += 1
        return drawn

    # --------------------------------------------------------------- obstacles
    def add_sphere(self, name: str, center: ArrayLike = (0.0, 0.0, 0.0), radius: float = 1.0,
                   color: int = 0xCC3333, opacity: float = 1.0) -> None:
        """Draw a sphere of ``radius`` [m] centred at ``center`` [m]."""
        c = np.asarray(center, dtype=float).reshape(3)
        self.set_object(name, mg.Sphere(float(radius)), _phong(color, opacity))
        self.set_transform(name, _translation(c))
        self._points += [c - radius, c + radius]

    def add_cylinder(self, name: str, center: ArrayLike = (0.0, 0.0), radius: float = 1.0,
                     height: float = 0.05, color: int = 0xCC3333, opacity: float = 1.0) -> None:
        """Draw a z-axis cylinder (a disk when ``height`` is small).

        Args:
            name: Node path.
            center: Centre (x, y) on the plane z = 0, or (x, y, z) [m].
            radius: Radius [m].
            height: Extent along z [m], centred on ``center``.
            color: 0xRRGGBB colour.
            opacity: 1 is opaque.
        """
        c = np.zeros(3)
        cc = np.asarray(center, dtype=float).reshape(-1)
        c[: cc.size] = cc
        self.set_object(name, mg.Cylinder(float(height), float(radius)),
                        _phong(color, opacity), intrinsic=_rot_y_to((0, 0, 1)))
        self.set_transform(name, _translation(c))
        self._points += [c - (radius, radius, height / 2), c + (radius, radius, height / 2)]

    def add_box(self, name: str, pose: ArrayLike, size: ArrayLike, color: int = 0xCC3333,
                opacity: float = 1.0) -> None:
        """Draw a box of full edge lengths ``size`` [m] centred at the 4x4 ``pose`` (its
        axes along the pose's axes)."""
        T = _as_transform(pose)
        s = np.asarray(size, dtype=float).reshape(3)
        self.set_object(name, mg.Box([float(x) for x in s]), _phong(color, opacity))
        self.set_transform(name, T)
        self._points += _box_corners(T, s)

    def add_oriented_cylinder(self, name: str, pose: ArrayLike, radius: float, length: float,
                              color: int = 0xCC3333, opacity: float = 1.0) -> None:
        """Draw a solid cylinder centred at the 4x4 ``pose``, its axis the pose's z axis
        (coal's convention), of ``radius`` and full ``length`` [m]."""
        T = _as_transform(pose)
        self.set_object(name, mg.Cylinder(float(length), float(radius)), _phong(color, opacity),
                        intrinsic=_rot_y_to((0, 0, 1)))
        self.set_transform(name, T)
        self._points += _box_corners(T, (2 * radius, 2 * radius, length))

    def add_arrow_or_cone(self, name: str, direction: ArrayLike = (1.0, 0.0, 0.0),
                          half_angle: float | None = 0.3, length: float = 1.0,
                          origin: ArrayLike = (0.0, 0.0, 0.0), color: int = 0xCC3333,
                          opacity: float = 0.35) -> None:
        """Show a (forbidden) pointing direction.

        With ``half_angle`` a translucent cone with its apex at ``origin``
        opening along ``direction``; with ``half_angle=None`` an arrow.

        Args:
            name: Node path.
            direction: Axis direction (any non-zero 3-vector).
            half_angle: Cone half-angle [rad] in (0, pi/2), or None for an arrow.
            length: Cone height / arrow length [m].
            origin: Apex / arrow tail [m].
            color: 0xRRGGBB colour.
            opacity: 1 is opaque.
        """
        o = np.asarray(origin, dtype=float).reshape(3)
        d = np.asarray(direction, dtype=float).reshape(3)
        d = d / np.linalg.norm(d)
        if half_angle is None:
            _add_arrow(self, name, d, length, color, opacity)
        else:
            if not 0.0 < half_angle < math.pi / 2:
                raise ValueError("half_angle must be in (0, pi/2) rad")
            r = length * math.tan(half_angle)
            geom = mg.Cylinder(float(length), radiusTop=float(r), radiusBottom=0.0)
            intrinsic = _rot_y_to(d) @ _translation((0.0, length / 2, 0.0))
            self.set_object(name, geom, _phong(color, opacity), intrinsic=intrinsic)
        self.set_transform(name, _translation(o))
        self._points += [o, o + length * d]

    # ------------------------------------------------------------ annotations
    def add_frame(self, name: str, T: ArrayLike, scale: float = 0.15) -> None:
        """Draw a small axes triad (length ``scale`` [m]) at the 4x4 pose ``T``."""
        _add_axes(self, name, scale)
        self.set_transform(name, T)

    def add_line(self, name: str, points: ArrayLike, color: int = 0x222222,
                 linewidth: float = 2.0) -> None:
        """Draw a polyline through ``points`` ((P, 3) array [m], P >= 2)."""
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise ValueError(f"points must have shape (P>=2, 3), got {P.shape}")
        mat = mg.LineBasicMaterial(color=int(color), linewidth=float(linewidth))
        self.set_object(name, mg.PointsGeometry(P.T.astype(np.float32)), mat, obj_cls=mg.Line)
        self._points += [P.min(axis=0), P.max(axis=0)]

    # --------------------------------------------------------------- animation
    def set_animation(self, name: str, times: ArrayLike, transforms: ArrayLike,
                      fps: float = 30.0, loop: bool = True) -> None:
        """Animate node ``name`` through keyframes, played back in real time.

        three.js interpolates linearly (positions) and by slerp (rotations)
        between keyframes. Several bodies may be animated; they share one
        meshcat timeline. The node is also placed at ``transforms[0]``.

        Args:
            name: Node to move (e.g. the body).
            times: (M,) non-decreasing keyframe times [s], starting at >= 0.
            transforms: (M, 4, 4) homogeneous poses at ``times`` [m].
            fps: Frame rate of the meshcat clip; keys are stored in frames
                (``time * fps``) so playback speed is independent of it.
            loop: Repeat the animation; otherwise it plays once.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        Ts = np.asarray(transforms, dtype=float)
        if Ts.shape != (t.size, 4, 4) or t.size < 1:
            raise ValueError(f"transforms must have shape ({t.size}, 4, 4), got {Ts.shape}")
        if t[0] < 0 or np.any(np.diff(t) < 0) or fps <= 0:
            raise ValueError("times must be >= 0 and non-decreasing, fps > 0")
        self._clips[_node(name)] = (t, Ts, float(fps))
        self._repetitions = LOOP_REPETITIONS if loop else 1
        self.set_transform(name, Ts[0])
        self._points += list(Ts[:, :3, 3])

    @property
    def animation_duration(self) -> float:
        """Length [s] of the animation timeline (0 without animation)."""
        return max((float(c[0][-1]) for c in self._clips.values()), default=0.0)

    def _animation_command(self) -> dict[str, Any]:
        animations = []
        for path, (t, Ts, fps) in self._clips.items():
            q_prev = None
            pos_keys, quat_keys = [], []
            for ti, T in zip(t, Ts):
                q = mtf.quaternion_from_matrix(T)  # (w, x, y, z)
                if q_prev is not None and np.dot(q, q_prev) < 0:
                    q = -q  # keep the quaternion track continuous
                q_prev = q
                frame = float(ti * fps)
                pos_keys.append({"time": frame, "value": [float(v) for v in T[:3, 3]]})
                quat_keys.append({"time": frame, "value": [float(q[1]), float(q[2]),
                                                            float(q[3]), float(q[0])]})
            clip = {"fps": fps, "name": "default", "tracks": [
                {"name": ".position", "type": "vector3", "keys": pos_keys},
                {"name": ".quaternion", "type": "quaternion", "keys": quat_keys}]}
            animations.append({"path": path, "clip": clip})
        return {"type": "set_animation", "animations": animations, "path": "",
                "options": {"play": True, "repetitions": self._repetitions}}

    # ------------------------------------------------------------------ camera
    def set_camera(self, eye: ArrayLike, target: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Place the camera at ``eye`` [m] looking at (and orbiting) ``target`` [m].

        Without a call, the camera frames everything drawn. The target is
        honoured by the pages of :mod:`.static_html` and :mod:`.live`; meshcat's
        stock page always looks at the origin.
        """
        self._camera = (np.asarray(eye, dtype=float).reshape(3),
                        np.asarray(target, dtype=float).reshape(3))

    def _camera_commands(self) -> list[dict[str, Any]]:
        if self._camera is not None:
            eye, target = self._camera
        else:  # frame everything that was drawn, seen from (+x, -y, +z)
            pts = np.array(self._points) if self._points else np.zeros((1, 3))
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            target = 0.5 * (lo + hi)
            radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.5)
            eye = target + 1.3 * radius * np.array([0.6, -1.0, 0.7])
        # The camera sits at /Cameras/default/rotated/<object>; "rotated" is turned
        # +90 deg about x (three.js is y-up) and the whole three.js scene -90 deg, so
        # with /Cameras/default at identity the camera's local coordinates are
        # three.js world coordinates: (x, y, z)_meshcat -> (x, z, -y).
        # meshcat 0.3.2 has no command for the orbit target: it is stored as the
        # property "plannerTarget" of /Cameras/default and applied by the page
        # script of static_html (a stock meshcat page ignores it and looks at 0).
        return [
            {"type": "set_transform", "path": CAMERA, "matrix": _matrix_list(np.eye(4))},
            {"type": "set_property", "path": CAMERA, "property": "plannerTarget",
             "value": [float(x) for x in target]},
            {"type": "set_property", "path": CAMERA + "/rotated/<object>", "property": "position",
             "value": [float(eye[0]), float(eye[2]), float(-eye[1])]},
        ]

    # ---------------------------------------------------------------- outputs
    def commands(self) -> list[dict[str, Any]]:
        """Return the ordered, lowered meshcat commands that draw the scene."""
        out: list[dict[str, Any]] = []
        for kind, payload in self._items:
            if kind == "raw":
                out.append(payload)
            else:
                path, key, value = payload
                out.append({"type": "set_property", "path": path, "property": key, "value": value})
        out += self._camera_commands()
        if self._clips:
            out.append(self._animation_command())
        return out

    def packed_commands(self) -> list[bytes]:
        """Return :meth:`commands` msgpack-packed, exactly as sent on meshcat's wire."""
        return [umsgpack.packb(c) for c in self.commands()]

    def write_html(self, path: str | pathlib.Path) -> pathlib.Path:
        """Write a self-contained HTML page replaying the scene; see :mod:`.static_html`."""
        from planner.viz.static_html import write_html

        return write_html(self.packed_commands(), path, title=self.title)

    def show_live(self, open_browser: bool = False) -> Any:
        """Serve the scene from a meshcat server on 127.0.0.1; see :mod:`.live`."""
        from planner.viz.live import show_live

        return show_live(self, open_browser=open_browser)
