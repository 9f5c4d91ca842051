"""Robots: a Pinocchio model with its collision and visual geometry.

:class:`Robot` loads a URDF (and optionally an SRDF) with Pinocchio, optionally adds a root
joint (free-flyer or planar), locks joints at a reference configuration and exposes the
reduced model, its geometry, its limits and its self-collision pairs::

    robot = Robot.from_example("panda")          # fingers locked: nq = nv = 7
    robot = Robot.from_urdf("arm.urdf", srdf="arm.srdf", locked_joints=("gripper",))

Conventions (Pinocchio's): a configuration ``q`` has ``model.nq`` coordinates, joint after
joint in the order of ``model.names[1:]`` (``joint_names``), each joint ``j`` occupying
``q[model.joints[j].idx_q : idx_q + nq_j]``. Revolute coordinates are angles [rad],
prismatic ones lengths [m]. A free-flyer is ``(x, y, z [m], qx, qy, qz, qw)`` (unit
quaternion, scalar last), a planar joint ``(x, y [m], cos θ, sin θ)``, a continuous
(unbounded revolute) joint ``(cos θ, sin θ)``: such joints have ``nq > nv``. A velocity
``v`` has ``model.nv`` coordinates [rad/s] or [m/s]; free-flyer and planar velocities are
expressed in the joint's local frame.

example-robot-data 6.x is a data-only wheel: its URDFs and meshes live under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``; :func:`example_robot_data_dir`
finds that folder through the wheel's installed-files record.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import logging
import os
import pickle
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ProblemError

#: the URDF parser's messages on a model that loads are WARNING records of this logger
#: (shown on stderr unless the application configures logging)
logger = logging.getLogger(__name__)

__all__ = ["EXAMPLES", "ExampleRobot", "Robot", "example_robot_data_dir"]

#: |limit| at or above this is Pinocchio's "no limit" filler (it writes ±DBL_MAX).
_HUGE = 1e300
#: A configuration may exceed a finite position limit by this much [rad] or [m].
LIMIT_TOLERANCE = 1e-9
#: A quaternion / unit complex number shorter than this cannot be normalised.
_MIN_NORM = 1e-9

RootJoint = str | Any  # None, "freeflyer", "planar" or a pin.JointModel*


# --------------------------------------------------------------------------- data location
@functools.lru_cache(maxsize=1)
def _example_robot_data_dir() -> Path:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ProblemError(
            "example-robot-data is not installed (pip install example-robot-data)"
        ) from None
    for f in dist.files or ():
        parts = PurePath(f).parts
        for k in range(len(parts) - 2):
            if parts[k : k + 3] == ("share", "example-robot-data", "robots"):
                robots = Path(dist.locate_file(PurePath(*parts[: k + 3])))
                if robots.is_dir():
                    return robots.resolve()
    raise ProblemError(
        f"example-robot-data {dist.version} is installed but its files record lists no "
        "share/example-robot-data/robots folder (a data-only 6.x wheel is expected)"
    )


def example_robot_data_dir() -> Path:
    """The ``.../share/example-robot-data/robots`` folder of the installed wheel.

    URDFs of example-robot-data refer to meshes as
    ``package://example-robot-data/robots/...``; those resolve against
    ``example_robot_data_dir().parents[1]`` (the ``share`` folder), the value to pass in
    ``package_dirs``.

    Raises:
        ProblemError: if example-robot-data is not installed or holds no robots folder.
    """
    return _example_robot_data_dir()


# --------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ExampleRobot:
    """An example-robot-data robot known to :meth:`Robot.from_example`.

    Attributes:
        urdf: URDF path relative to :func:`example_robot_data_dir`.
        srdf: SRDF path relative to the same folder, or None.
        root_joint: None (fixed base), "freeflyer" or "planar".
        locked_joints: joints locked when ``from_example`` is given no ``locked_joints``.
        reference_state: the SRDF group state used as reference, or None for the default
            lookup ("default", then "ready", else ``pin.neutral``).
    """

    urdf: str
    srdf: str | None = None
    root_joint: str | None = None
    locked_joints: tuple[str, ...] = ()
    reference_state: str | None = None


#: Example names → robot. ``from_example(name)`` loads ``EXAMPLES[name]``.
EXAMPLES: dict[str, ExampleRobot] = {
    # Franka Panda arm, 7 revolute joints + 2 prismatic fingers (locked by default).
    "panda": ExampleRobot(
        "panda_description/urdf/panda.urdf",
        "panda_description/srdf/panda.srdf",
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
    ),
    # UR5, 6 revolute joints with ±2π limits (elbow ±π); the SRDF has no states (neutral).
    "ur5": ExampleRobot("ur_description/urdf/ur5_robot.urdf", "ur_description/srdf/ur5.srdf"),
    # UR5 with every joint limited to ±π.
    "ur5_joint_limited": ExampleRobot(
        "ur_description/urdf/ur5_joint_limited_robot.urdf",
        "ur_description/srdf/ur5_joint_limited_robot.srdf",
    ),
    # Solo-12 quadruped on a free-flyer (nq = 19, nv = 18), SRDF state "standing".
    "solo12": ExampleRobot(
        "solo_description/robots/solo12.urdf",
        "solo_description/srdf/solo.srdf",
        root_joint="freeflyer",
        reference_state="standing",
    ),
    # TIAGo mobile manipulator without hand on a planar base; the two continuous wheel
    # joints are locked (the planar root joint moves the base). nq = 14, nv = 13.
    "tiago_no_hand": ExampleRobot(
        "tiago_description/robots/tiago_no_hand.urdf",
        root_joint="planar",
        locked_joints=("wheel_left_joint", "wheel_right_joint"),
    ),
    # Same with the hand (many finger joints).
    "tiago": ExampleRobot(
        "tiago_description/robots/tiago.urdf",
        root_joint="planar",
        locked_joints=("wheel_left_joint", "wheel_right_joint"),
    ),
    # Two revolute joints, mesh geometry; the URDF's limits are 0/0 (read as unlimited).
    "double_pendulum": ExampleRobot("double_pendulum_description/urdf/double_pendulum.urdf"),
    # Same with box geometry (no meshes to load).
    "double_pendulum_simple": ExampleRobot(
        "double_pendulum_description/urdf/double_pendulum_simple.urdf"
    ),
    # Two continuous joints (nq = 4, nv = 2).
    "double_pendulum_continuous": ExampleRobot(
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf"
    ),
}


# --------------------------------------------------------------------------- helpers
_STDERR_LOCK = threading.Lock()


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ code writes on file descriptor 2 (urdfdom logs its errors there).

    The captured text is appended to the yielded list on exit. A lock serialises nested or
    concurrent captures so fd 2 is always restored to the right file; if fd 2 cannot be
    redirected, nothing is captured.
    """
    out: list[str] = []
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):
            yield out
            return
        with tempfile.TemporaryFile() as buf:
            os.dup2(buf.fileno(), 2)
            try:
                yield out
            finally:
                with contextlib.suppress(Exception):
                    sys.stderr.flush()
                os.dup2(saved, 2)
                os.close(saved)
                buf.seek(0)
                out.append(buf.read().decode(errors="replace"))


_ROOT_JOINT_EXPECTED = "root_joint: expected None, 'freeflyer', 'planar' or a pin.JointModel, got "


def _root_joint_model(root_joint: RootJoint | None) -> Any:
    """None, "freeflyer", "planar" or a pin.JointModel → a pin joint model (or None)."""
    if root_joint is None:
        return None
    if isinstance(root_joint, str):
        key = root_joint.lower().replace("_", "").replace("-", "")
        if key == "freeflyer":
            return pin.JointModelFreeFlyer()
        if key == "planar":
            return pin.JointModelPlanar()
        raise ProblemError(_ROOT_JOINT_EXPECTED + repr(root_joint))
    if hasattr(root_joint, "shortname") and hasattr(root_joint, "nq"):
        return root_joint
    raise ProblemError(_ROOT_JOINT_EXPECTED + repr(root_joint))


def _picklable_root_joint(root_joint: RootJoint | None) -> Any:
    """A picklable stand-in for a root joint: None, a string, or ("pin", JointModel type)."""
    if root_joint is None or isinstance(root_joint, str):
        return root_joint
    kind = root_joint.shortname()
    cls = getattr(pin, kind, None)
    if cls is not None:
        try:
            if cls() == root_joint:
                return ("pin", kind)
        except Exception:  # pragma: no cover - exotic joint types
            pass
    raise pickle.PicklingError(
        f"Robot: cannot pickle the root joint {kind} (only joint models equal to their "
        "default construction, e.g. JointModelFreeFlyer(), are re-created on unpickling)"
    )


def _unpickle_root_joint(spec: Any) -> RootJoint | None:
    if isinstance(spec, tuple) and len(spec) == 2 and spec[0] == "pin":
        return getattr(pin, spec[1])()
    return spec


def _coordinate_labels(model: Any) -> list[tuple[str, str]]:
    """For each q coordinate: (label naming the joint and component, unit)."""
    labels: list[tuple[str, str]] = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        name = model.names[jid]
        kind = joint.shortname()
        n = joint.nq
        if kind == "JointModelFreeFlyer":
            units = ["m"] * 3 + [""] * 4
        elif kind == "JointModelPlanar":
            units = ["m", "m", "", ""]
        elif kind == "JointModelTranslation":
            units = ["m"] * 3
        elif "Prismatic" in kind or kind in ("JointModelPX", "JointModelPY", "JointModelPZ"):
            units = ["m"] * n
        elif kind.startswith("JointModelRUB") or kind == "JointModelSpherical":
            units = [""] * n  # unit complex / quaternion
        else:
            units = ["rad"] * n
        if len(units) != n:  # pragma: no cover - composite / unusual joints
            units = ["rad"] * n
        for k in range(n):
            labels.append((name if n == 1 else f"{name}[{k}]", units[k]))
    return labels


def _unit_blocks(model: Any) -> list[tuple[str, int, int]]:
    """(joint name, start, stop) of every quaternion / unit-complex block of q."""
    blocks = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        kind = joint.shortname()
        i = joint.idx_q
        if kind == "JointModelFreeFlyer":
            blocks.append((model.names[jid], i + 3, i + 7))
        elif kind == "JointModelPlanar":
            blocks.append((model.names[jid], i + 2, i + 4))
        elif kind == "JointModelSpherical":
            blocks.append((model.names[jid], i, i + 4))
        elif kind.startswith("JointModelRUB"):
            blocks.append((model.names[jid], i, i + 2))
    return blocks


def _as_configuration(model: Any, q: Any, name: str, what: str) -> np.ndarray:
    """Validate shape and finiteness of ``q`` for ``model`` and normalise its unit blocks."""
    try:
        arr = np.array(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{name}: expected {what} of {model.nq} numbers, got {q!r}") from exc
    if arr.shape != (model.nq,):
        raise ProblemError(
            f"{name}: expected {what} of shape ({model.nq},), got shape {arr.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        label = _coordinate_labels(model)[bad[0]][0]
        raise ProblemError(f"{name}: joint {label} = {arr[bad[0]]} is not finite")
    for joint, a, b in _unit_blocks(model):
        if np.linalg.norm(arr[a:b]) < _MIN_NORM:
            raise ProblemError(
                f"{name}: joint {joint} has a zero quaternion / unit complex part "
                f"{arr[a:b].tolist()}; it cannot be normalised"
            )
    return np.asarray(pin.normalize(model, arr), dtype=float)


def _normalised_limits(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity) with Pinocchio's fillers replaced by ±inf."""
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    has_limit = np.array(list(model.hasConfigurationLimit()), dtype=bool)
    if has_limit.shape != lower.shape:  # pragma: no cover - older pin
        has_limit = np.ones_like(lower, dtype=bool)
    none = ~has_limit | (lower == upper)  # no limit in the URDF, or a degenerate 0/0 one
    lower[none | (lower <= -_HUGE)] = -np.inf
    upper[none | (upper >= _HUGE)] = np.inf
    velocity = np.array(model.velocityLimit, dtype=float)
    velocity[(velocity <= 0) | (velocity >= _HUGE)] = np.inf
    return lower, upper, velocity


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _reference_states(model: Any) -> dict[str, np.ndarray]:
    # pin 4.1's StdMap_String_VectorXd has no keys()/items(); iterating gives entries.
    return {e.key(): np.array(e.data(), dtype=float) for e in model.referenceConfigurations}


def _load_urdf(
    urdf: Path, package_dirs: list[str], root: Any
) -> tuple[Any, Any, Any]:
    with _captured_stderr() as log:
        try:
            if root is None:
                models = pin.buildModelsFromUrdf(str(urdf), package_dirs=package_dirs)
            else:
                models = pin.buildModelsFromUrdf(
                    str(urdf), package_dirs=package_dirs, root_joint=root
                )
            error = None
        except Exception as exc:  # pin raises ValueError / RuntimeError
            error = exc
    text = log[0].strip() if log else ""
    if error is not None:
        detail = f"{error}" + (f"\n{text}" if text else "")
        raise ProblemError(f"urdf: cannot load {urdf}: {detail}") from error
    if text:
        logger.warning("urdf: %s: the parser reported:\n%s", urdf, text)
    model, collision_model, visual_model = models
    return model, collision_model, visual_model


def _joint_adjacent(model: Any, a: int, b: int) -> bool:
    """True when joints a and b are the same or one is the other's parent."""
    return a == b or model.parents[a] == b or model.parents[b] == a


#: [m] a vertex this far outside a hull's face plane still counts as inside it (rounding)
_CONTAIN_TOL = 1e-9


def _contained_geometries(collision_model: Any) -> set[int]:
    """Geometries that lie inside the convex hull of another geometry on the same joint.

    The planner measures distances between convex hulls (meshes are replaced by their
    hulls, :class:`~planner.robot_collision.RobotCollision`). If G ⊂ hull(H), G and H on
    one rigid body, then every distance to G is at least the distance to H: a pair with G
    never detects a collision that the same pair with H does not, and if the SRDF
    disables the pair with H (its author judged the body never to meet that link), the
    pair with G is not meant to be tested either. Such G are flange or tool markers (the
    UR5's 1 cm ``ee_link`` box sits inside ``wrist_3_link``'s hull): the SRDF seldom
    names them, and its pairs with the links next to the body then stay enabled and
    within the influence distance in every configuration (UR5: wrist_1–ee_link at
    49.8–52.1 mm over the whole joint space), a permanent barrier force on the hull's
    facets. Boxes, convex shapes, meshes (their hulls) and spheres can be contained;
    hulls, boxes and convex shapes can contain. Of two geometries inside each other, the
    first in the model stays. The hulls are those RobotCollision uses
    (:func:`~planner.robot_collision.hull_of`, built once per mesh and shared).
    """
    import coal
    from scipy.spatial import QhullError

    from .robot_collision import _geometry_points, hull_of

    geoms = collision_model.geometryObjects
    n = len(geoms)
    if len({int(go.parentJoint) for go in geoms}) == n:  # one geometry per body
        return set()

    def local(go):
        """(points in the joint frame or None, radius about them)."""
        g = go.geometry
        sr = getattr(g, "getSweptSphereRadius", None)
        sr = float(sr()) if sr is not None else 0.0
        if isinstance(g, coal.Sphere):
            pts, r = np.zeros((1, 3)), float(g.radius) + sr
        else:
            pts, r = _geometry_points(g), sr
            if pts is None or len(pts) == 0:
                return None, 0.0
        R, t = np.array(go.placement.rotation), np.array(go.placement.translation)
        return pts @ R.T + t, r

    shapes = [local(go) for go in geoms]
    planes: dict[int, np.ndarray | None] = {}

    def hull_planes(h):
        """Facet planes (m, 4) of h's hull in its joint's frame, or None."""
        if h not in planes:
            go = geoms[h]
            pts, r = shapes[h]
            ok = pts is not None and r == 0.0 and not isinstance(go.geometry, coal.Sphere) and len(pts) >= 4
            E = None
            if ok:
                try:  # the hull of the geometry's own points, moved to the joint's frame
                    eq = hull_of(_geometry_points(go.geometry)).equations
                except QhullError:  # degenerate (flat) point sets contain nothing
                    eq = None
                if eq is not None:
                    R, t = np.array(go.placement.rotation), np.array(go.placement.translation)
                    E = np.empty_like(eq)
                    E[:, :3] = eq[:, :3] @ R.T
                    E[:, 3] = eq[:, 3] - E[:, :3] @ t
            planes[h] = E
        return planes[h]

    def inside(g, h):
        pts, r = shapes[g]
        E = hull_planes(h)
        if pts is None or E is None:
            return False
        return bool(np.all(pts @ E[:, :3].T + E[:, 3] + r <= _CONTAIN_TOL))

    dropped: set[int] = set()
    joint = [int(go.parentJoint) for go in geoms]
    for g in range(n):
        for h in range(n):
            if h == g or h in dropped or joint[h] != joint[g]:
                continue
            if inside(g, h) and not (h > g and inside(h, g)):
                dropped.add(g)
                break
    return dropped


def _hull_contacts(model: Any, collision_model: Any, pairs: list[tuple[int, int]], q: np.ndarray) -> set[tuple[int, int]]:
    """The pairs whose convex hulls (the planner's collision shapes) touch or overlap at
    q: signed distance ≤ 0 from coal, meshes replaced by their hulls (RobotCollision's,
    :func:`~planner.robot_collision.mesh_hull`: built once per mesh)."""
    import coal

    from .robot_collision import mesh_hull

    if not pairs:
        return set()
    gm = pin.GeometryModel()
    used = sorted({g for p in pairs for g in p})
    index = {}
    for g in used:
        go = collision_model.geometryObjects[g].copy()
        if isinstance(go.geometry, coal.BVHModelBase):
            go.geometry = mesh_hull(go.geometry).convex
        index[g] = gm.addGeometryObject(go)
    for a, b in pairs:
        gm.addCollisionPair(pin.CollisionPair(index[a], index[b]))
    gd = pin.GeometryData(gm)
    for req in gd.distanceRequests:
        req.enable_signed_distance = True
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, gm, gd)
    return {p for k, p in enumerate(pairs) if pin.computeDistance(gm, gd, k).min_distance <= 0}


# --------------------------------------------------------------------------- Robot
class Robot:
    """A Pinocchio model with its collision and visual geometry, possibly reduced.

    Build one with :meth:`from_example` or :meth:`from_urdf` (same as the constructor).

    Attributes:
        name: the example name, or the URDF's robot name.
        model: the (reduced) ``pin.Model``.
        collision_model, visual_model: its ``pin.GeometryModel`` s, geometries placed on
            the reduced model's joints (locked links ride on their kept ancestor).
        nq, nv: configuration and velocity sizes of ``model``.
        joint_names: the kept joints, in q order (no "universe").
        lower, upper: position limits, shape (nq,) [rad] or [m] (read-only). Coordinates
            without a real URDF limit are ±inf: quaternion and unit-complex parts,
            free-flyer and planar translations, continuous joints, and revolute/prismatic
            joints whose URDF limits are equal (e.g. the 0/0 written by CAD exporters).
            Pinocchio fills such entries with ±DBL_MAX or ±1.01; ``model`` keeps them.
        bounded: (nq,) bool, True where both limits are finite.
        velocity_limit: (nv,) [rad/s] or [m/s], inf where the URDF gives none or 0.
        q_reference: the reference configuration restricted to the kept joints (nq,):
            an explicit ``reference``, else the SRDF state, else ``pin.neutral``.
            ``reference`` is the same array.
        full_reference: the reference of the unreduced model (locked joints sit there).
        self_collision_pairs: sorted (i, j) indices into ``collision_model`` of the
            geometry pairs to test for self-collision; also set as the collision model's
            pairs. Built only from an SRDF: every pair of geometries, minus the SRDF's
            ``disable_collisions``, minus pairs on the same rigid body or on two
            bodies joined by one joint, and minus the pairs of a geometry that lies
            inside the convex hull of another geometry on its body (a flange marker
            such as the UR5's ``ee_link``: its distances are never below that
            geometry's, ``contained_geometries``). Without an SRDF there are no self
            pairs.
            Pairs whose hulls meet at the reference configuration are left out too
            (``reference_contacts``).
        contained_geometries: sorted indices of those contained geometries.
        reference_contacts: sorted self pairs left out because the geometries' convex
            hulls touch or overlap at the reference configuration (solo12's base and
            upper legs).
        urdf, srdf: the files loaded.
    """

    def __init__(
        self,
        urdf: str | os.PathLike[str],
        *,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        srdf: str | os.PathLike[str] | None = None,
        locked_joints: Sequence[str] = (),
        reference: Any = None,
        root_joint: RootJoint | None = None,
        reference_state: str | None = None,
        name: str | None = None,
        _example: str | None = None,
    ) -> None:
        urdf_path = Path(urdf)
        if not urdf_path.is_file():
            raise ProblemError(f"urdf: no such file {str(urdf_path)!r}")
        srdf_path = None if srdf is None else Path(srdf)
        if srdf_path is not None and not srdf_path.is_file():
            raise ProblemError(f"srdf: no such file {str(srdf_path)!r}")
        if isinstance(locked_joints, str):
            locked_joints = (locked_joints,)
        locked = tuple(dict.fromkeys(locked_joints))
        dirs = [str(d) for d in package_dirs]
        with contextlib.suppress(ProblemError):  # fallback for package://example-robot-data
            share = str(example_robot_data_dir().parents[1])
            if share not in dirs:
                dirs.append(share)

        # Arguments as given (for pickling).
        self._example = _example
        self._args: dict[str, Any] = {
            "package_dirs": tuple(str(d) for d in package_dirs),
            "srdf": None if srdf is None else str(srdf),
            "locked_joints": locked,
            "reference": None if reference is None else np.array(reference, dtype=float),
            "root_joint": root_joint,
            "reference_state": reference_state,
            "name": name,
        }
        self.urdf = urdf_path
        self.srdf = srdf_path

        model, collision_model, visual_model = _load_urdf(
            urdf_path, dirs, _root_joint_model(root_joint)
        )
        self.name = name or model.name or urdf_path.stem
        model.name = self.name

        # Reference states and disabled collision pairs from the SRDF.
        states: dict[str, np.ndarray] = {}
        collision_model.removeAllCollisionPairs()
        if srdf_path is not None:
            try:
                pin.loadReferenceConfigurations(model, str(srdf_path))
                collision_model.addAllCollisionPairs()
                pin.removeCollisionPairs(model, collision_model, str(srdf_path))
            except Exception as exc:
                raise ProblemError(f"srdf: cannot load {srdf_path}: {exc}") from exc
            states = _reference_states(model)
        elif reference_state is not None:
            raise ProblemError(f"reference_state: {reference_state!r} given but no srdf")

        if reference is not None:
            full_ref = _as_configuration(
                model, reference, "reference",
                f"a configuration of the unreduced model {self.name!r}",
            )
        elif reference_state is not None:
            if reference_state not in states:
                raise ProblemError(
                    f"reference_state: no state {reference_state!r} in {srdf_path}; "
                    f"states: {', '.join(states) or '(none)'}"
                )
            full_ref = np.array(states[reference_state])
        else:
            full_ref = next(
                (states[k] for k in ("default", "ready") if k in states),
                np.array(pin.neutral(model), dtype=float),
            )
        self.full_reference = _readonly(np.array(full_ref, dtype=float))

        # Lock joints.
        names = list(model.names)[1:]
        ids = []
        for j in locked:
            if j not in names:
                raise ProblemError(
                    f"locked_joints: unknown joint {j!r}; joints of {self.name}: {', '.join(names)}"
                )
            ids.append(model.getJointId(j))
        if ids:
            model_r, geoms = pin.buildReducedModel(
                model, [collision_model, visual_model], ids, self.full_reference
            )
            collision_r, visual_r = geoms[0], geoms[1]
        else:
            model_r, collision_r, visual_r = model, collision_model, visual_model
        model_r.name = self.name
        self.model = model_r
        self.collision_model = collision_r
        self.visual_model = visual_r

        # Self-collision pairs on the reduced geometry (pin keeps the pairs and indices),
        # without the geometries inside another's hull on their body (see
        # _contained_geometries).
        contained = _contained_geometries(collision_r) if collision_r.collisionPairs else set()
        self.contained_geometries: list[int] = sorted(contained)
        pairs = sorted(
            (min(p.first, p.second), max(p.first, p.second))
            for p in collision_r.collisionPairs
            if not _joint_adjacent(
                model_r,
                collision_r.geometryObjects[p.first].parentJoint,
                collision_r.geometryObjects[p.second].parentJoint,
            )
            and p.first not in contained and p.second not in contained
        )
        # ... and without the pairs whose hulls meet at the reference configuration (the
        # SRDF's valid pose: the hulls of links joined through a short link, e.g. solo12's
        # base and upper legs, overlap there and in every other configuration; MoveIt's
        # setup assistant disables such "default" pairs too).
        q_ref_r = np.array(pin.neutral(model_r), dtype=float)
        for jid in range(1, model_r.njoints):
            jr = model_r.joints[jid]
            jf = model.joints[model.getJointId(model_r.names[jid])]
            q_ref_r[jr.idx_q : jr.idx_q + jr.nq] = self.full_reference[jf.idx_q : jf.idx_q + jf.nq]
        touching = _hull_contacts(model_r, collision_r, pairs, q_ref_r)
        if touching:
            geo = collision_r.geometryObjects
            logger.info("%s: self pairs whose hulls meet at the reference configuration left out: %s",
                        self.name, ", ".join(f"{geo[a].name}–{geo[b].name}" for a, b in sorted(touching)))
        self.reference_contacts: list[tuple[int, int]] = sorted(touching)
        pairs = [p for p in pairs if p not in touching]
        collision_r.removeAllCollisionPairs()
        for i, j in pairs:
            collision_r.addCollisionPair(pin.CollisionPair(i, j))
        self.self_collision_pairs: list[tuple[int, int]] = pairs

        # Sizes, names, limits, reduced reference.
        self.nq = int(model_r.nq)
        self.nv = int(model_r.nv)
        self.joint_names: list[str] = list(model_r.names)[1:]
        lower, upper, velocity = _normalised_limits(model_r)
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            label = _coordinate_labels(model_r)[bad[0]][0]
            raise ProblemError(
                f"urdf: joint {label} of {self.name} has lower limit {lower[bad[0]]} above "
                f"its upper limit {upper[bad[0]]}"
            )
        self.lower = _readonly(lower)
        self.upper = _readonly(upper)
        self.velocity_limit = _readonly(velocity)
        self.bounded = _readonly(np.isfinite(lower) & np.isfinite(upper))
        self.q_reference = _readonly(q_ref_r)
        self.reference = self.q_reference

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_urdf(
        cls,
        urdf_path: str | os.PathLike[str],
        package_dirs: Sequence[str | os.PathLike[str]] = (),
        srdf: str | os.PathLike[str] | None = None,
        locked_joints: Sequence[str] = (),
        reference: Any = None,
        root_joint: RootJoint | None = None,
        *,
        reference_state: str | None = None,
        name: str | None = None,
    ) -> Robot:
        """Load a URDF (and optionally an SRDF).

        Args:
            urdf_path: the URDF file.
            package_dirs: folders that ``package://`` mesh URIs resolve against; the
                example-robot-data ``share`` folder is appended when installed.
            srdf: an SRDF giving reference states and disabled collision pairs. Without
                it the robot has no self-collision pairs.
            locked_joints: joint names fixed at ``reference`` and removed from the model.
            reference: configuration of the unreduced model (after adding ``root_joint``),
                shape (nq_full,) [rad]/[m], Pinocchio's q layout. Default: the SRDF state
                ``reference_state``, else "default", else "ready", else ``pin.neutral``.
            root_joint: None (fixed base), "freeflyer", "planar" or a ``pin.JointModel``
                (named "root_joint").
            reference_state: name of the SRDF group state to use as reference.
            name: the robot's name (default: the URDF's).

        Raises:
            ProblemError: missing file, URDF/SRDF that does not load, unknown locked joint,
                bad reference.
        """
        return cls(
            urdf_path,
            package_dirs=package_dirs,
            srdf=srdf,
            locked_joints=locked_joints,
            reference=reference,
            root_joint=root_joint,
            reference_state=reference_state,
            name=name,
        )

    @classmethod
    def from_example(
        cls,
        name: str,
        locked_joints: Sequence[str] | None = None,
        reference: Any = None,
        *,
        reference_state: str | None = None,
    ) -> Robot:
        """Load an example-robot-data robot by name (see :data:`EXAMPLES`).

        Args:
            name: one of ``EXAMPLES``: panda, ur5, ur5_joint_limited, solo12,
                tiago_no_hand, tiago, double_pendulum, double_pendulum_simple,
                double_pendulum_continuous.
            locked_joints: joints to lock; None means the example's default (the Panda's
                fingers, TIAGo's wheels), ``()`` locks none.
            reference: as in :meth:`from_urdf`.
            reference_state: SRDF state to use (default: the example's, e.g. solo12's
                "standing", else "default"/"ready").

        Raises:
            ProblemError: unknown name (the message lists the valid ones), or as
                :meth:`from_urdf`.
        """
        spec = EXAMPLES.get(name)
        if spec is None:
            raise ProblemError(
                f"robot: unknown example {name!r}; examples: {', '.join(sorted(EXAMPLES))}"
            )
        robots = example_robot_data_dir()
        return cls(
            robots / spec.urdf,
            package_dirs=(robots.parents[1],),
            srdf=None if spec.srdf is None else robots / spec.srdf,
            locked_joints=spec.locked_joints if locked_joints is None else tuple(locked_joints),
            reference=reference,
            root_joint=spec.root_joint,
            reference_state=reference_state or spec.reference_state,
            name=name,
            _example=name,
        )

    # ----------------------------------------------------------------- helpers
    def data(self) -> Any:
        """A fresh ``pin.Data`` for ``model``."""
        return pin.Data(self.model)

    def collision_data(self) -> Any:
        """A fresh ``pin.GeometryData`` for ``collision_model`` (with its pairs)."""
        return pin.GeometryData(self.collision_model)

    def neutral(self) -> np.ndarray:
        """``pin.neutral(model)`` clipped into ``[lower, upper]`` (nq,)."""
        q = np.array(pin.neutral(self.model), dtype=float)
        return np.clip(q, self.lower, self.upper)

    def check_configuration(self, q: Any, name: str = "q") -> np.ndarray:
        """Validate a configuration and return it as a new float array.

        Checks the shape (nq,) and finiteness, normalises quaternions and the unit complex
        numbers of planar/continuous joints (``pin.normalize``) and checks the position
        limits (with a tolerance of ``LIMIT_TOLERANCE``).

        Args:
            q: configuration in Pinocchio's layout [rad]/[m].
            name: what to call it in error messages, e.g. "waypoints[1]".

        Raises:
            ProblemError: naming ``name``, the joint and the value, e.g.
                "waypoints[1]: joint panda_joint4 = 0.3 rad above its upper limit -0.0698 rad".
        """
        arr = _as_configuration(self.model, q, name, f"a configuration of {self.name}")
        over = arr > self.upper + LIMIT_TOLERANCE
        under = arr < self.lower - LIMIT_TOLERANCE
        bad = np.flatnonzero(over | under)
        if bad.size:
            i = int(bad[0])
            label, unit = _coordinate_labels(self.model)[i]
            u = f" {unit}" if unit else ""
            side, limit = ("above its upper", self.upper[i]) if over[i] else (
                "below its lower", self.lower[i])
            raise ProblemError(
                f"{name}: joint {label} = {arr[i]:.4g}{u} {side} limit {limit:.4g}{u}"
            )
        return arr

    # ----------------------------------------------------------------- protocol
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        args = dict(self._args)
        args["root_joint"] = _picklable_root_joint(args["root_joint"])
        if self._example is not None:
            return _rebuild_robot, ("example", self._example, args)
        return _rebuild_robot, ("urdf", str(self.urdf), args)

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, "
            f"collision_geometries={self.collision_model.ngeoms}, "
            f"self_collision_pairs={len(self.self_collision_pairs)})"
        )


def _rebuild_robot(kind: str, source: str, args: dict[str, Any]) -> Robot:
    """Unpickling: re-create a Robot from its constructor arguments."""
    args = dict(args)
    args["root_joint"] = _unpickle_root_joint(args["root_joint"])
    if kind == "example":
        return Robot.from_example(
            source,
            locked_joints=args["locked_joints"],
            reference=args["reference"],
            reference_state=args["reference_state"],
        )
    return Robot(source, **args)
